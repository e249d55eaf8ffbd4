"""Variable projection for the output-error fit of Eq. 5 (poles nonlinear, residues linear).

For poles ``lambda`` the residues follow by linear least squares (LSFD) and the
fit error is ``r(lambda) = (I - Q Q^T) y`` (``Q``: orthonormal basis of the
stacked design). Kaufman's Jacobian ``dr/dtheta = -(I - Q Q^T) (dPhi/dtheta) c``
is exact for the Gauss-Newton step and for the linearized covariance: it is the
Schur complement of the full (poles + residues) Jacobian, i.e. the residues are
marginalised, not held fixed. Because ``dPhi/dtheta`` touches only the two columns
of one pole, the projected derivatives ``G`` are ``(n_poles, 2, 2 n_freq, 2)``
and every product with the Jacobian costs one matrix product with ``G`` -- the
Jacobian (n_rhs 2 n_freq x 2 n_poles) is never formed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.sparse.linalg import LinearOperator

from bayespelvis.identify._basis import Design, PoleResidueBasis, stack
from bayespelvis.identify._input import BandData
from bayespelvis.identify.results import damping_of

__all__ = ["FTOL", "XTOL", "VarPro", "fit_poles"]

#: Relative decrease of the cost below which the pole fit stops. With noise the cost is ``~ sigma^2 N / 2``
#: (``N`` ~ 6e5 real data for 28 FRFs x 11001 lines), so 1e-10 of it is ~1e-4 ``sigma^2``: a change of the
#: likelihood nobody can see, reached after a fraction of the evaluations of a fit to round-off; on
#: noise-free data the cost falls by orders of magnitude per step and the fit still ends at round-off.
FTOL = 1e-10
#: Relative step (in half bandwidths) below which the pole fit stops. At the optimum every trial step is
#: rejected by round-off and the trust region shrinks by 4 per evaluation: 1e-15 cost ~25 wasted evaluations
#: (0.25 s each on 28 x 11001 lines), 1e-9 about ten; a step of 1e-9 of the poles' distance from the start
#: (itself a fraction of a half bandwidth) is far below any standard deviation and below 1e-9 of the pole.
XTOL = 1e-9


class VarPro:
    """Output-error fit error of all FRFs of a band as a function of the poles.

    Parameters
    ----------
    band : BandData
    residuals : tuple of {"lower", "upper"}
    symmetric : bool
        Real system (conjugate partners).
    """

    def __init__(self, band: BandData, residuals: tuple[str, ...], symmetric: bool) -> None:
        keep = np.ones(band.frequency_hz.size, dtype=bool)
        if "lower" in residuals and band.power < 2:
            keep &= band.frequency_hz > 0
        self.keep = keep
        lower, upper = "lower" in residuals, "upper" in residuals
        self.basis = PoleResidueBasis(band.omega[keep], band.power, symmetric, lower, upper)
        h = band.H[:, :, keep].reshape(band.n_out * band.n_in, -1)
        self.y = stack(h)  # (2N, n_rhs)
        self.n_rhs = self.y.shape[1]
        self.n_rows = self.y.shape[0]
        self.basis_poles = 0

    def solve(self, poles: NDArray[np.complex128]) -> tuple[Design, NDArray[np.float64], NDArray[np.float64]]:
        """Design, coefficients (n_col, n_rhs) and fit error (2N, n_rhs) at ``poles``."""
        self.basis_poles = int(np.size(poles))
        design = self.basis.design(poles)
        coef = design.coefficients(self.y)
        resid = design.project_out(self.y)
        return design, coef, resid

    def projected_derivatives(
        self, poles: NDArray[np.complex128], design: Design, index: NDArray[np.intp] | None = None
    ) -> NDArray[np.float64]:
        """``G = (I - Q Q^T) dPhi/d(Re, Im lambda_k)``: (n_poles, 2, 2N, 2), for the poles ``index`` (default all)."""
        lam = np.asarray(poles)
        d = self.basis.derivatives(lam if index is None else lam[index])  # (n_p, 2, N, 2) complex
        n_p = d.shape[0]
        stacked = np.concatenate([d.real, d.imag], axis=2)  # (n_p, 2, 2N, 2)
        flat = np.moveaxis(stacked, 2, 0).reshape(self.n_rows, n_p * 4)
        proj = design.project_out(flat)
        return np.moveaxis(proj.reshape(self.n_rows, n_p, 2, 2), 0, 2)

    @staticmethod
    def normal_matrix(g: NDArray[np.float64], coef: NDArray[np.float64]) -> NDArray[np.float64]:
        """``J^T J`` (2 n_poles, 2 n_poles), parameters ordered (Re lambda_1, Im lambda_1, ...)."""
        n_p = g.shape[0]
        gf = np.moveaxis(g, 2, 0).reshape(g.shape[2], n_p * 4)
        gram = (gf.T @ gf).reshape(n_p, 2, 2, n_p, 2, 2)
        cc = coef[: 2 * n_p].reshape(n_p, 2, -1)
        jtj = np.einsum("kco,ktclud,ldo->ktlu", cc, gram, cc, optimize=True)
        return np.asarray(jtj.reshape(2 * n_p, 2 * n_p))

    def jacobian_operator(
        self,
        g: NDArray[np.float64],
        coef: NDArray[np.float64],
        scale: NDArray[np.float64],
        index: NDArray[np.intp] | None = None,
    ) -> LinearOperator:
        """Kaufman's Jacobian of the flattened fit error (rows (rhs, line)) w.r.t. scaled pole parameters.

        ``scale`` (2 n_free,) multiplies each parameter's column (chain rule of the scaling);
        ``index`` lists the free poles (default all), ``g`` is theirs.
        """
        n_p = g.shape[0]
        gf = np.moveaxis(g, 2, 0).reshape(g.shape[2], n_p * 4)  # (2N, n_p*2*2) index (k, t, c)
        n_total = self.basis_poles if index is not None else n_p
        cc = coef[: 2 * n_total].reshape(n_total, 2, -1)  # (k, c, o)
        if index is not None:
            cc = cc[index]
        n_rows, n_rhs = self.n_rows, self.n_rhs

        def matvec(x: NDArray[np.float64]) -> NDArray[np.float64]:
            xs = (np.ravel(x) * scale).reshape(n_p, 2)
            w = (xs[:, :, None, None] * cc[:, None, :, :]).reshape(n_p * 4, n_rhs)
            return np.asarray(-(gf @ w).T.ravel())

        def rmatvec(yv: NDArray[np.float64]) -> NDArray[np.float64]:
            y = np.reshape(yv, (n_rhs, n_rows)).T
            gy = (gf.T @ y).reshape(n_p, 2, 2, n_rhs)
            out = -np.einsum("ktco,kco->kt", gy, cc)
            return np.asarray(out.ravel() * scale)

        return LinearOperator((n_rhs * n_rows, 2 * n_p), matvec=matvec, rmatvec=rmatvec, dtype=float)


def fit_poles(
    vp: VarPro,
    lam0: NDArray[np.complex128],
    symmetric: bool,
    max_nfev: int,
    partners: NDArray[np.complex128] | None = None,
    free: NDArray[np.intp] | None = None,
) -> tuple[Any, NDArray[np.complex128]]:
    """Output-error least-squares fit of the poles of ``vp`` from ``lam0`` (upper half-plane).

    Each pole moves in units of its half bandwidth ``|lambda| max(zeta, 1e-4)`` (rad/s), so that
    all parameters have the same scale; :func:`scipy.optimize.least_squares` (trust region,
    LSMR inner solver) with Kaufman's Jacobian.

    Parameters
    ----------
    vp : VarPro
    lam0 : (n,) complex ndarray, rad/s
        Starting poles.
    symmetric : bool
        True: the pole list is ``lam0`` (conjugate partners are in ``vp``'s basis, or none are
        wanted). False: the partners (default ``conj(lam0)``) follow ``lam0`` in the pole list.
    max_nfev : int
        Most function evaluations.
    partners : (n,) complex ndarray, optional
        Starting partner poles (``symmetric=False``).
    free : (n_free,) ndarray of int, optional
        The poles (indices into the pole list) that move; default all.

    Returns
    -------
    opt : scipy.optimize.OptimizeResult
    poles : complex ndarray, rad/s
        The whole pole list at the optimum.
    """
    if symmetric:
        full0 = np.asarray(lam0, dtype=complex)
    else:
        full0 = np.concatenate([lam0, np.conj(lam0) if partners is None else partners])
    idx = np.arange(full0.size) if free is None else np.asarray(free, dtype=np.intp)
    h = np.abs(full0[idx]) * np.maximum(np.abs(damping_of(full0[idx])), 1e-4)  # half bandwidths, rad/s
    scale = np.repeat(h, 2)

    def poles_of(x: NDArray[np.float64]) -> NDArray[np.complex128]:
        d = x.reshape(-1, 2) * h[:, None]
        out = full0.copy()
        out[idx] = full0[idx] + d[:, 0] + 1j * d[:, 1]
        return out

    cache: dict[str, Any] = {}

    def evaluate(x: NDArray[np.float64]) -> Any:
        key = x.tobytes()
        if cache.get("key") != key:
            cache["key"] = key
            cache["value"] = vp.solve(poles_of(x))
        return cache["value"]

    def fun(x: NDArray[np.float64]) -> NDArray[np.float64]:
        _d, _c, resid = evaluate(x)
        return np.asarray(resid.T.ravel())

    def jac(x: NDArray[np.float64]) -> Any:
        design, coef, _r = evaluate(x)
        p = poles_of(x)
        vp.basis_poles = p.size
        g = vp.projected_derivatives(p, design, idx)
        return vp.jacobian_operator(g, coef, scale, idx)

    tol = {"ftol": FTOL, "xtol": XTOL, "gtol": 1e-15}
    x0 = np.zeros(2 * idx.size)
    opt = least_squares(fun, x0, jac=jac, method="trf", tr_solver="lsmr", max_nfev=max_nfev, x_scale=1.0, **tol)
    return opt, poles_of(opt.x)
