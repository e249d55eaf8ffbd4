"""Equation-error (force-balance) estimate of the physical parameters: a start without multistart.

The 28 receptances observe every one of the 18 rigid-body dofs (three
non-collinear points per bone, ``rank T = 18``), so the dof response to the unit
drive force can be reconstructed at every line, ``q_k = T^+ H_k``. Eq. 1 then
reads ``Z(omega_k; theta) q_k = b`` and is *linear* in the matrix parameters
for fixed ``f_k, f_c``:

    sum_p theta_p c_p(omega_k) (dA/dtheta_p) q_k = b,

    c_p = -omega^2 (masses) | 1 + f_k omega / (4 omega_max) (springs) | j (omega + f_c omega_max / 4) (dashpots).

Its least-squares solution is unique: there are no walls between basins
because no resonance of the model is ever evaluated (the output error Eq. 6
has them, see :mod:`bayespelvis.update.landscape`). The two factors are found
by a profile: a grid over ``[f_k, f_c]`` with the linear problem solved at each
node, then a Nelder-Mead refinement of the best node (variable projection).

Noise: ``q = T^+ H`` carries the measurement noise into the regressors, which
biases least squares towards zero (errors in variables). With the Eq. 8 noise
amplitude known (the data's ``noise_g``), the expected noise part of the normal
matrix is subtracted (bias-compensated least squares).

Weighting: pass 1 divides each line by ``||Z(omega_k; theta_nominal)||_2``
(no resonances in the weight) and, with known noise, multiplies it by
``snr^2 / (1 + snr^2)`` (``snr`` of ``q_k``: lines buried in noise bring bias, not
information); pass 2 whitens each line's force residual by
its noise covariance ``Z_k (T^T T)^-1 Z_k^H`` with ``Z_k`` from pass 1, which
turns the residual into the linearised output error ``R (q_k - q_model,k)``
(``T^T T = R^T R``). The estimate is a start for the Eq. 6 fit, biased by
noise in the regressors (errors in variables) and by model error.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import lsq_linear, minimize

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import FRFData
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.update.cost import DEFAULT_RELATIVE_BOUNDS, version_parameters
from bayespelvis.update.kernel import kernel_applicable

__all__ = ["EquationErrorEstimate", "equation_error_applicable", "equation_error_estimate"]


@dataclass(frozen=True)
class EquationErrorEstimate:
    """Result of :func:`equation_error_estimate`.

    Attributes
    ----------
    theta : (n_param,) ndarray
        Full parameter vector, SI units (non-free parameters from ``fixed``).
    names : tuple of str
        Free parameters.
    residual : float
        Weighted force-balance residual norm of the last pass (dimensionless).
    f_k_grid, f_c_grid : (n,) ndarray
        Nodes of the factor profile (empty for a factor that is not free).
    profile : (n_k, n_c) ndarray
        Squared residual of pass 1 at each node (the variable-projection profile; empty with ``reference``).
    passes : int
        Weighted solves made (1 or 2).
    """

    theta: NDArray[np.float64]
    names: tuple[str, ...]
    residual: float
    f_k_grid: NDArray[np.float64]
    f_c_grid: NDArray[np.float64]
    profile: NDArray[np.float64]
    passes: int


def equation_error_applicable(model: PelvisModel, tol: float = 1e-10) -> bool:
    """Whether the outputs observe every dof (``rank T = n_dof``) and the model is the paper's.

    Parameters
    ----------
    model : PelvisModel
    tol : float
        Relative singular-value threshold of the rank.
    """
    s = np.linalg.svd(model.output_map, compute_uv=False)
    return bool(kernel_applicable(model) and s.size >= model.n_dof and s[model.n_dof - 1] > tol * s[0])


class _Gram:
    """Normal equations of the force balance in the 33 products ``(m, k, f_k k, c, f_c c)``.

    The stacked real residual is ``P u - r`` with ``u = S(f_k, f_c) theta`` (18 matrix
    parameters); ``G = P^T P``, ``h = P^T r`` and ``r^T r`` are formed once per weighting,
    so that each profile node costs one 18 x 18 solve. With noisy data the regressors
    ``P`` carry the noise of ``q = T^+ H``, which biases ``G`` by its expectation ``N``
    (errors in variables); ``G - N`` is the bias-compensated normal matrix.
    """

    def __init__(
        self, p: NDArray[np.complex128], r: NDArray[np.complex128], noise: NDArray[np.float64] | None = None
    ) -> None:
        pr = np.concatenate([p.real.reshape(-1, p.shape[-1]), p.imag.reshape(-1, p.shape[-1])])
        rr = np.concatenate([r.real.ravel(), r.imag.ravel()])
        self.norm = np.linalg.norm(pr, axis=0)
        self.norm[self.norm == 0] = 1.0
        pr = pr / self.norm
        self.g = pr.T @ pr
        #: expected contribution of the regressors' noise to g (errors in variables), same units
        self.noise = None if noise is None else noise / np.outer(self.norm, self.norm)
        if self.noise is not None:
            corrected = self.g - self.noise
            if np.min(np.linalg.eigvalsh(corrected)) <= 1e-12 * np.max(np.abs(self.g)):
                self.noise = None  # the noise would dominate: keep the uncorrected (biased) normal equations
            else:
                self.g = corrected
        self.h = pr.T @ rr
        self.rr = float(rr @ rr)
        self.pr = pr
        self.r = rr


def _regressor_noise(
    model: PelvisModel,
    omega: NDArray[np.float64],
    g: float,
    line_w: NDArray[np.float64] | None = None,
    whiten: NDArray[np.complex128] | None = None,
) -> NDArray[np.float64]:
    """Expected ``Re(dP^H dP)`` (33, 33) of the regressor noise for Eq. 8 noise of amplitude ``g``.

    ``dq = T^+ n`` with ``E[n n^H] = g^2 I`` (Eq. 8 is circular in its second moments), so
    ``E[dcol_j^H W^H W dcol_l] = g^2 conj(c_j) c_l tr(B_j W^H W B_l S)``, ``S = T^+ T^+T``, summed over the lines.
    """
    mats = {m.name: m for m in model.matrices}
    basis = np.concatenate([mats[n].basis for n in "MKC"])  # (18, n, n)
    n_m, n_k, n_c = (mats[n].basis.shape[0] for n in "MKC")
    which = np.r_[
        np.arange(n_m),
        n_m + np.arange(n_k),
        n_m + np.arange(n_k),
        n_m + n_k + np.arange(n_c),
        n_m + n_k + np.arange(n_c),
    ]
    wmax = model.omega_max
    f = omega.size
    coef = np.concatenate(
        [
            np.repeat(-(omega**2)[:, None], n_m, axis=1),
            np.ones((f, n_k)),
            np.repeat((omega / (4.0 * wmax))[:, None], n_k, axis=1),
            np.repeat(1j * omega[:, None], n_c, axis=1),
            np.full((f, n_c), 1j * wmax / 4.0),
        ],
        axis=1,
    )  # (F, 33)
    t_pinv = np.linalg.pinv(model.output_map)
    s_mat = t_pinv @ t_pinv.T
    bs = basis @ s_mat  # B_l S
    if whiten is None:
        lw2 = np.ones(f) if line_w is None else line_w**2
        tr = np.einsum("jab,lba->jl", basis, bs)  # tr(B_j B_l S), real (18, 18)
        cc = np.einsum("k,kj,kl->jl", lw2, coef.conj(), coef)  # (33, 33) complex
        out = np.real(cc * tr[np.ix_(which, which)])
    else:
        q = np.swapaxes(whiten.conj(), -1, -2) @ whiten  # (F, n, n) = W^H W
        qb = np.einsum("kab,lbc->klac", q, bs)  # W^H W B_l S
        tr = np.einsum("jca,klac->kjl", basis, qb)  # tr(B_j W^H W B_l S), (F, 18, 18)
        out = np.real(np.einsum("kj,kl,kjl->jl", coef.conj(), coef, tr[:, which][:, :, which]))
    return np.asarray(g * g * out, dtype=float)


def _regressors(model: PelvisModel, q: NDArray[np.complex128], omega: NDArray[np.float64]) -> NDArray[np.complex128]:
    """Force-balance columns ``(F, n, 33)``.

    ``-omega^2 B_m q | B_k q | omega / (4 omega_max) B_k q | j omega B_c q | j omega_max / 4 B_c q``.
    """
    mats = {m.name: m for m in model.matrices}
    wmax = model.omega_max
    bq = {n: np.einsum("pij,jf->fip", mats[n].basis, q) for n in "MKC"}  # (F, n, n_p)
    return np.concatenate(
        [
            -(omega**2)[:, None, None] * bq["M"],
            bq["K"].astype(complex),
            (omega / (4.0 * wmax))[:, None, None] * bq["K"],
            1j * omega[:, None, None] * bq["C"],
            1j * (wmax / 4.0) * bq["C"],
        ],
        axis=-1,
    )


def equation_error_estimate(
    model: PelvisModel,
    data: FRFData,
    version: str | Sequence[str] = "B",
    fixed: ArrayLike | None = None,
    factor_range: tuple[float, float] = (0.0, 2.0),
    grid_points: int = 21,
    passes: int = 2,
    relative_bounds: tuple[float, float] = DEFAULT_RELATIVE_BOUNDS,
    noise_g: float | str | None = "data",
    reference: ArrayLike | None = None,
) -> EquationErrorEstimate:
    """Physical parameters from the linear force balance ``Z(omega; theta) T^+ H = b``.

    Parameters
    ----------
    model : PelvisModel
        The paper's model, whose outputs observe every dof (:func:`equation_error_applicable`).
    data : FRFData
        Receptances, one per model output, in the model's output order.
    version : {"A", "B"} or sequence of str
        Free parameters (matrix parameters and, for the profile, ``f_k``/``f_c``).
    fixed : (n_param,) array_like, optional
        Values of the parameters that are not free (default: nominal, ``f_k = f_c = 0``).
    factor_range : (float, float)
        Range of the factor profile grid.
    grid_points : int
        Nodes per free factor in the profile.
    passes : int
        1 (scalar line weights) or 2 (plus noise whitening with the pass-1 model).
    relative_bounds : (float, float)
        Bounds of the matrix parameters as multiples of nominal (a bounded linear
        least squares is solved when the unbounded solution leaves them).
    noise_g : float, "data" or None, m/N
        Eq. 8 noise amplitude for the bias compensation of the normal equations
        (``"data"``: the data's ``noise_g``; None: no compensation).
    reference : (n_param,) array_like, optional
        Whiten with this model instead of the pass-1 estimate (pass 1 is skipped):
        repeated with the latest optimum, this is the iterative equation error.

    Returns
    -------
    EquationErrorEstimate

    Raises
    ------
    DataError
        If the data are not receptances with one FRF per output, or the outputs do not observe every dof.
    """
    if not equation_error_applicable(model):
        raise DataError("the equation-error estimate needs the paper's model with outputs that observe every dof")
    if data.kind != "receptance" or data.n_out != model.n_out:
        raise DataError(f"need {model.n_out} receptances, got {data.n_out} FRFs of kind {data.kind!r}")
    if noise_g == "data":
        g_noise = data.noise_g
    elif noise_g is None or isinstance(noise_g, (int, float)):
        g_noise = None if noise_g is None else float(noise_g)
    else:
        raise ParameterError(f"noise_g {noise_g!r} must be a number, 'data' or None")
    if g_noise is not None and not (np.isfinite(g_noise) and g_noise >= 0):
        raise ParameterError(f"noise_g must be a finite number >= 0, got {g_noise}")
    compensate = bool(g_noise)
    g_value = float(g_noise) if g_noise else 0.0
    if passes not in (1, 2):
        raise ParameterError(f"passes must be 1 or 2, got {passes!r}")
    if reference is not None and passes != 2:
        raise ParameterError("a reference model is used by pass 2: give passes=2")
    if not (isinstance(grid_points, int) and grid_points >= 2):
        raise ParameterError(f"grid_points must be an integer >= 2, got {grid_points!r}")
    lo_f, hi_f = factor_range
    if not 0 <= lo_f < hi_f:
        raise ParameterError(f"factor_range must satisfy 0 <= lower < upper, got {factor_range}")
    space = model.parameters
    names = version_parameters(version)
    space.indices(names)
    base = space.nominal.copy() if fixed is None else space.check(fixed).astype(float).copy()
    t_map = model.output_map
    w = data.omega
    q = np.linalg.pinv(t_map) @ data.H  # (n, F): the dof response at every line
    mats = {m.name: m for m in model.matrices}
    n_m, n_k, n_c = (len(mats[x].parameters) for x in "MKC")
    cols_names = (*mats["M"].parameters, *mats["K"].parameters, *mats["C"].parameters)
    col_idx = space.indices(cols_names)
    free_cols = np.array([n in names for n in cols_names])
    nominal = space.nominal[col_idx]
    regs = _regressors(model, q, w)  # (F, n, 33)
    rhs: NDArray[np.complex128] = np.broadcast_to(model.input_vector.astype(complex), (w.size, model.n_dof))
    theta_fixed = base[col_idx]
    lo, hi = relative_bounds

    def products(f_k: float, f_c: float) -> NDArray[np.float64]:
        """S(f): (33, 18) map from the matrix parameters to the products ``u``."""
        s_mat = np.zeros((n_m + 2 * n_k + 2 * n_c, n_m + n_k + n_c))
        s_mat[:n_m, :n_m] = np.eye(n_m)
        s_mat[n_m : n_m + n_k, n_m : n_m + n_k] = np.eye(n_k)
        s_mat[n_m + n_k : n_m + 2 * n_k, n_m : n_m + n_k] = f_k * np.eye(n_k)
        o = n_m + 2 * n_k
        s_mat[o : o + n_c, n_m + n_k :] = np.eye(n_c)
        s_mat[o + n_c :, n_m + n_k :] = f_c * np.eye(n_c)
        return s_mat

    def solve(f_k: float, f_c: float, gram: _Gram, exact: bool = True) -> tuple[NDArray[np.float64], float]:
        """Linear least squares for given factors: normal equations (fast, for the grid) or QR (exact)."""
        s_mat = products(f_k, f_c) * gram.norm[:, None]  # the normalised columns carry norm * u
        s_free = s_mat[:, free_cols] * nominal[free_cols]
        u_fixed = s_mat[:, ~free_cols] @ theta_fixed[~free_cols]
        exact = exact and gram.noise is None  # the compensation lives in the normal equations
        if exact:
            a_mat, b_vec = gram.pr @ s_free, gram.r - gram.pr @ u_fixed
            x = np.linalg.lstsq(a_mat, b_vec, rcond=None)[0]
        else:
            x = np.linalg.solve(s_free.T @ gram.g @ s_free, s_free.T @ (gram.h - gram.g @ u_fixed))
        if np.any(x < lo) or np.any(x > hi):
            x = lsq_linear(gram.pr @ s_free, gram.r - gram.pr @ u_fixed, bounds=(lo, hi), method="bvls").x
        u = s_free @ x + u_fixed
        if exact:
            res_vec = gram.pr @ u - gram.r
            res = float(res_vec @ res_vec)
        else:
            res = max(float(u @ gram.g @ u - 2.0 * u @ gram.h + gram.rr), 0.0)
        theta_c = theta_fixed.copy()
        theta_c[free_cols] = x * nominal[free_cols]
        return theta_c, res

    # pass-1 weights: one scalar per line, ||Z(omega_k)|| of the nominal constant model
    z_nom = _dynamic_stiffness(model, space.nominal, w)
    line_w = 1.0 / np.linalg.norm(z_nom, ord=2, axis=(1, 2))
    if compensate:
        # lines whose dof response is buried in noise carry bias more than information: Wiener-like weights
        t_pinv = np.linalg.pinv(t_map)
        snr = np.linalg.norm(q, axis=0) / (g_value * np.sqrt(np.trace(t_pinv @ t_pinv.T)))
        line_w = line_w * snr**2 / (1.0 + snr**2)
    noise1 = _regressor_noise(model, w, g_value, line_w=line_w) if compensate else None
    gram1 = _Gram(regs * line_w[:, None, None], (rhs * line_w[:, None]).astype(complex), noise1)

    free_k, free_c = "f_k" in names, "f_c" in names
    gk = np.linspace(lo_f, hi_f, grid_points) if free_k else np.array([base[space.index("f_k")]])
    gc = np.linspace(lo_f, hi_f, grid_points) if free_c else np.array([base[space.index("f_c")]])

    def factors_of(v: NDArray[np.float64]) -> tuple[float, float]:
        it = iter(v)
        return (float(next(it)) if free_k else float(gk[0]), float(next(it)) if free_c else float(gc[0]))

    def best_factors(gram: _Gram, start: tuple[float, float]) -> tuple[float, float]:
        if not (free_k or free_c):
            return start
        v0 = [s for s, free in zip(start, (free_k, free_c), strict=True) if free]

        def objective(v: NDArray[np.float64]) -> float:
            inside = np.clip(v, lo_f, hi_f)
            out = float(np.sum((v - inside) ** 2))  # a finite penalty outside the range
            value = solve(*factors_of(inside), gram)[1]
            return value * (1.0 + 1e6 * out) + 1e6 * out

        res = minimize(objective, v0, method="Nelder-Mead", options={"xatol": 1e-9, "fatol": 0.0, "maxiter": 400})
        return factors_of(np.clip(res.x, lo_f, hi_f))

    if reference is None:
        profile = np.array([[solve(fk, fc, gram1, exact=False)[1] for fc in gc] for fk in gk])
        i, j = np.unravel_index(int(np.argmin(profile)), profile.shape)
        f_k, f_c = best_factors(gram1, (float(gk[i]), float(gc[j])))
        theta_c, res2 = solve(f_k, f_c, gram1)
        est = base.copy()
        est[col_idx] = theta_c
        est[space.index("f_k")], est[space.index("f_c")] = f_k, f_c
        done = 1
    else:
        est = space.check(reference).astype(float)
        if est.ndim != 1:
            raise ParameterError(f"reference must be one full parameter vector, got shape {est.shape}")
        f_k, f_c = float(est[space.index("f_k")]), float(est[space.index("f_c")])
        theta_c, res2 = est[col_idx], np.inf
        profile = np.zeros((0, 0))
        done = 0
    if passes == 2:
        z = _dynamic_stiffness(model, est, w)
        r_chol = np.linalg.cholesky(t_map.T @ t_map).T  # T^T T = R^T R
        whiten = r_chol @ np.linalg.inv(z)  # (F, n, n): R Z_k^-1
        noise2 = _regressor_noise(model, w, g_value, whiten=whiten) if compensate else None
        gram2 = _Gram(whiten @ regs, np.einsum("fij,fj->fi", whiten, rhs), noise2)
        f_k, f_c = best_factors(gram2, (f_k, f_c))
        theta_c, res2 = solve(f_k, f_c, gram2)
        done += 1
    theta = base.copy()
    theta[col_idx] = theta_c
    if free_k:
        theta[space.index("f_k")] = f_k
    if free_c:
        theta[space.index("f_c")] = f_c
    return EquationErrorEstimate(
        theta=theta,
        names=names,
        residual=float(np.sqrt(res2)),
        f_k_grid=gk if free_k else np.zeros(0),
        f_c_grid=gc if free_c else np.zeros(0),
        profile=profile,
        passes=done,
    )


def _dynamic_stiffness(
    model: PelvisModel, theta: NDArray[np.float64], omega: NDArray[np.float64]
) -> NDArray[np.complex128]:
    from bayespelvis.frf.stiffness import dynamic_stiffness

    return dynamic_stiffness(model, theta, omega)
