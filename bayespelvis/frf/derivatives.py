"""Analytic FRF derivatives with respect to every model parameter.

``dH/dp = -T Z^-1 (dZ/dp) Z^-1 b``. Every assembled matrix is linear in its
parameters, so for a matrix parameter ``p`` of matrix ``A``,
``dZ/dp = c_A(omega) dA/dp`` (``c_A`` the summed coefficient of the terms on
``A``); for a law parameter ``q`` (``f_k``, ``f_c``), ``dZ/dq = sum_t dc_t/dq A_t``.
A parameter may enter several matrices and laws: its ``dZ/dp`` is the sum.

Two routes, both ending in the chain rule through the output laws
(:func:`bayespelvis.frf.outputs.output_law_jacobian`):

* the modal route (:class:`ModalJacobian`, the default when it applies): the
  Woodbury factors of :meth:`bayespelvis.frf.modal_route.ModalEvaluator.factorize`
  (undamped modal basis, one 8 x 8 inverse per line) and forward sensitivities
  in modal coordinates,

      dH/dp = -T Phi Z'^-1 (c_p G_p x'),   G_p = Phi^T (dA/dp) Phi,   x' = Z'^-1 Phi^T b,

  with ``Z'^-1 v = D^-1 v - D^-1 U^T Wt (I + U D^-1 U^T Wt)^-1 U D^-1 v``; the
  work is a handful of large real products on the ``float64`` views of the
  complex arrays (no real matrix is promoted to complex);
* the direct route (the reference): ``Z`` is complex symmetric, so
  ``T Z^-1 = (Z^-1 T^T)^T`` and one solve with ``1 + n_out`` right-hand sides per
  line gives all derivatives.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.frf.modal_damping import damping_ratios, damping_sensitivity, ratio_derivatives, undamped_modes
from bayespelvis.frf.modal_route import ModalEvaluator, ModalFactors, _cv, _rv, modal_applicable, modal_evaluator
from bayespelvis.frf.outputs import apply_output_laws, output_law_jacobian
from bayespelvis.frf.stiffness import check_omega, dynamic_stiffness, term_coefficients
from bayespelvis.frf.synthesis import frf_direct
from bayespelvis.model.assembly import PelvisModel

__all__ = ["ModalJacobian", "frf_jacobian", "modal_jacobian"]

# Jacobian engines kept per model (one per grid and parameter list).
_CACHE_SIZE = 8
_MODAL_MATRICES = ("K", "M", "C")  # the order of ModalFactors.coef


class ModalJacobian:
    """FRFs and their derivatives on one grid by the modal route, for many parameter vectors.

    One column per way a parameter enters ``Z``: a basis matrix ``dA/dp`` of ``M``,
    ``K`` or ``C`` (coefficient ``c_A(omega)``), or a frequency law on a matrix
    (coefficient ``dc_A/dp``, matrix ``A(theta)``); the columns of one parameter are
    summed. Affine laws (checked by the evaluator) have constant derivatives,
    precomputed; other laws are differentiated at every call. An engine reuses its
    work arrays and the factors of the last vector: one engine per thread.

    Parameters
    ----------
    model : PelvisModel
        A model on the modal route (:func:`~bayespelvis.frf.modal_route.modal_applicable`).
    omega : (n_freq,) array_like, rad/s
    names : sequence of str, optional
        Parameters to differentiate by, in Jacobian order (default all).

    Raises
    ------
    ModelError
        If the modal route does not apply.
    DataError
        If ``omega`` is bad.
    ParameterError
        If a name is unknown.
    """

    def __init__(self, model: PelvisModel, omega: ArrayLike, names: Sequence[str] | None = None) -> None:
        if not modal_applicable(model):
            raise ModelError("the modal Jacobian needs a model with only M, K and a factored C; use method='direct'")
        self.evaluator: ModalEvaluator = modal_evaluator(model, omega)
        self.model = model
        self.omega = self.evaluator.omega
        self.names = tuple(model.parameters.names if names is None else names)
        model.parameters.indices(self.names)
        self._columns()
        self._last: tuple[NDArray[np.float64], ModalFactors | None] | None = None
        self._work: dict[str, NDArray[np.complex128]] = {}
        self._kernel_work: NDArray[np.float64] | None = None

    def _columns(self) -> None:
        """The columns of ``dZ``: basis matrices (constant), law columns (matrix filled per call)."""
        model, w, n = self.model, self.omega, self.model.n_dof
        mats: list[NDArray[np.float64]] = []
        law_cols: list[tuple[int, str, str]] = []
        owner: list[int] = []
        basis_cols: dict[str, list[int]] = {x: [] for x in _MODAL_MATRICES}
        for j, name in enumerate(self.names):
            for x in _MODAL_MATRICES:
                spec = model.matrix_spec(x)
                if name in spec.parameters:
                    basis_cols[x].append(len(owner))
                    mats.append(spec.basis[spec.parameters.index(name)])
                    owner.append(j)
            for x in dict.fromkeys(t.matrix for t in model.terms if name in t.parameters):
                law_cols.append((len(owner), x, name))
                mats.append(np.zeros((n, n)))
                owner.append(j)
        self._basis = np.array(mats).reshape(len(owner), n, n)
        self._basis_cols = {x: np.array(c, dtype=np.intp) for x, c in basis_cols.items() if c}
        self._law_cols = law_cols
        self._owner = np.array(owner, dtype=np.intp)
        identity = self._owner.size == len(self.names) and np.array_equal(self._owner, np.arange(len(self.names)))
        self._sum = None if identity else np.eye(len(self.names))[self._owner]  # (n_col, n_p): columns -> parameters
        # -dc_A/dq per law column: constant when every law is affine (the evaluator's fast plan checked it)
        self._coef0 = np.zeros((w.size, len(owner)), dtype=complex)
        self._affine = self.evaluator.fast
        if self._affine:
            self._coef0[:, [c for c, _, _ in law_cols]] = self._law_coefficients(model.parameters.nominal).T

    def _law_coefficients(self, t: NDArray[np.float64]) -> NDArray[np.complex128]:
        """``-dc_A/dq`` of the law columns, (n_law_col, F)."""
        law = self.model.law_values(t)
        out = np.zeros((len(self._law_cols), self.omega.size), dtype=complex)
        for i, (_, x, name) in enumerate(self._law_cols):
            for term in self.model.terms:
                if term.matrix == x and name in term.parameters:
                    out[i] -= term.coefficient_derivative(self.omega, law, name)
        return out

    # ------------------------------------------------------------------ public
    def factors(self, theta: NDArray[np.float64]) -> ModalFactors | None:
        """:meth:`ModalEvaluator.factorize` of a validated vector, reused when the same vector comes again.

        ``least_squares`` evaluates the residuals at a trial point and, if the step is
        accepted, the Jacobian at the same point: the second call reuses the first's work.
        """
        last = self._last
        if last is not None and np.array_equal(last[0], theta):
            return last[1]
        f = self.evaluator.factorize(theta)
        self._last = (theta.copy(), f)
        return f

    def frf(self, theta: NDArray[np.float64]) -> NDArray[np.complex128]:
        """Receptances (n_out, n_freq), m/N, of one validated full vector (output laws applied)."""
        f = self.factors(theta)
        if f is None:  # a line on an undamped natural frequency: the reference route
            return frf_direct(self.model, theta, self.omega)
        return apply_output_laws(self.model, theta, self.omega, _cv(f.tq @ _rv(f.xq)))

    def frf_jacobian_ofp(
        self, theta: NDArray[np.float64], out: NDArray[np.complex128] | None = None
    ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """FRFs and derivatives of one validated full vector, ``dH`` in the layout (n_out, n_freq, n_p).

        Parameters
        ----------
        theta : (n_param,) ndarray
            Validated full parameter vector, SI units.
        out : (n_out, n_freq, n_p) complex ndarray, optional
            Where to write ``dH`` (a caller that evaluates many Jacobians reuses one array).

        Returns
        -------
        H : (n_out, n_freq) complex ndarray, m/N
        dH : (n_out, n_freq, n_p) complex ndarray, m/N per SI unit of each parameter (``out`` when given)
        """
        n_out, nf, npar = self.model.n_out, self.omega.size, len(self.names)
        if out is not None and (out.shape != (n_out, nf, npar) or out.dtype != np.complex128):
            raise ParameterError(f"out must be a complex array of shape {(n_out, nf, npar)}, got {out.shape}")
        dh = np.empty((n_out, nf, npar), dtype=complex) if out is None else out
        f = self.factors(theta)
        if f is None:  # a line on an undamped natural frequency: the reference route
            h, dh_direct = _direct_jacobian(self.model, theta, self.omega, self.names)
            dh[...] = np.transpose(dh_direct, (1, 2, 0))
            return h, dh
        h = _cv(f.tq @ _rv(f.xq))
        self._structural(theta, f, dh)
        if not self.model.output_laws:
            return h, dh
        h, dh_laws = output_law_jacobian(self.model, theta, self.omega, h, np.transpose(dh, (2, 0, 1)), self.names)
        dh[...] = np.transpose(dh_laws, (1, 2, 0))
        return h, dh

    def frf_jacobian(self, theta: NDArray[np.float64]) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """FRFs (n_out, n_freq) and derivatives (n_p, n_out, n_freq) of one validated full vector."""
        h, dh = self.frf_jacobian_ofp(theta)
        return h, np.ascontiguousarray(np.transpose(dh, (2, 0, 1)))

    # ------------------------------------------------------------------ steps
    def _coefficients(self, theta: NDArray[np.float64], f: ModalFactors) -> NDArray[np.complex128]:
        """``-c`` of every column, (F, n_col) complex."""
        coef = self._coef0.copy()
        for x, cols in self._basis_cols.items():
            coef[:, cols] = -f.coef[_MODAL_MATRICES.index(x)][:, None]
        if self._law_cols and not self._affine:
            coef[:, [c for c, _, _ in self._law_cols]] = self._law_coefficients(theta).T
        return coef

    def _structural(self, theta: NDArray[np.float64], f: ModalFactors, dh: NDArray[np.complex128]) -> None:
        """``dH`` before the output laws into ``dh`` (n_out, F, n_p).

        The same steps run compiled on the fast path when the kernel runs
        (:func:`bayespelvis.frf._kernel_numba.fast_jacobian`: the element-wise passes fused).
        Flops per call (n = 18 dofs, r = 8 dashpots, F lines, P columns): ``4 n^3 P``
        (``G_p``), ``4 n^2 F P`` (``G_p x'``), ``8 r n F P`` (``U`` and ``U^T``),
        ``8 r^2 F P`` (the inverses), ``4 n_out n F P`` (``T Phi``): ~6 Mflop for
        56 lines and 20 parameters.
        """
        n, nf, npar, ncol = self.model.n_dof, self.omega.size, len(self.names), self._owner.size
        phi = f.phi
        mats = self._basis
        if self._law_cols:
            mats = mats.copy()
            for c, x, _ in self._law_cols:
                mats[c] = self.model.matrix_spec(x).evaluate(theta[self.model.matrix_index(x)])
        plan = self.evaluator._plan()
        if plan is not None and f.e.dtype == np.float64 and dh.flags.c_contiguous:  # the fast path, compiled
            work = self._kernel_work
            if work is None:
                work = self._kernel_work = plan.jacobian_work(n, f.u.shape[0], npar)
            plan.jacobian(f, mats, self._owner, npar, self._coefficients(theta, f), dh, work)
            return
        g_mat = np.ascontiguousarray((phi.T @ mats @ phi).transpose(2, 1, 0)).reshape(n, n * ncol)  # [m, (i, c)]
        x2 = np.concatenate([f.xq.real.T, f.xq.imag.T])  # (2F, n)
        v2 = (x2 @ g_mat).reshape(2, nf, n, ncol)  # G_c x', (re | im, F, n, c)
        v = self._buffer("v", (n, nf, ncol))
        v.real = v2[0].transpose(1, 0, 2)
        v.imag = v2[1].transpose(1, 0, 2)
        v *= self._coefficients(theta, f)  # -c_c G_c x'
        if self._sum is not None:
            v = v @ self._sum  # the columns of one parameter summed, (n, F, p)
        if self.model.modal_damping is not None:  # -j omega (Phi^T dC_m/dp Phi) x'
            gc = _modal_damping_sensitivity(self.model, theta, self.names, f.lam, phi)
            gx = _cv(gc.reshape(-1, n) @ _rv(np.ascontiguousarray(f.xq))).reshape(npar, n, nf)  # real BLAS
            v -= (1j * self.omega)[None, :, None] * gx.transpose(1, 2, 0)
        v *= f.e[:, :, None]  # D^-1 V
        uev = _cv(f.u @ _rv(v.reshape(n, nf * npar))).reshape(-1, nf, npar)
        q = self._buffer("q", uev.shape)
        np.matmul(f.wainv, uev.transpose(1, 0, 2), out=q.transpose(1, 0, 2))  # Wt A^-1 U D^-1 V
        r = _cv(np.ascontiguousarray(f.u.T) @ _rv(q.reshape(-1, nf * npar))).reshape(n, nf, npar)
        r *= f.e[:, :, None]
        np.subtract(v, r, out=r)  # Z'^-1 (-c_p G_p x')
        np.matmul(f.tq, _rv(r.reshape(n, nf * npar)), out=_rv(dh.reshape(-1, nf * npar)))

    def _buffer(self, key: str, shape: tuple[int, ...]) -> NDArray[np.complex128]:
        """A complex work array allocated once (fresh arrays of this size cost more in page faults than in flops)."""
        buf = self._work.get(key)
        if buf is None or buf.shape != shape:
            buf = self._work[key] = np.empty(shape, dtype=complex)
        return buf


def modal_jacobian(model: PelvisModel, omega: ArrayLike, names: Sequence[str] | None = None) -> ModalJacobian:
    """The :class:`ModalJacobian` of a model, grid and parameter list, cached on the model."""
    w = np.asarray(omega, dtype=float)
    key = (w.shape, w.tobytes(), None if names is None else tuple(names))
    cache = model.cache.setdefault("modal_jacobians", {})
    if not isinstance(cache, dict):  # pragma: no cover - the cache slot is ours
        raise ModelError("model cache slot 'modal_jacobians' is corrupt")
    engine = cache.get(key)
    if engine is None:
        engine = ModalJacobian(model, w, names)
        if len(cache) >= _CACHE_SIZE:
            cache.pop(next(iter(cache)))
        cache[key] = engine
    return engine


def frf_jacobian(
    model: PelvisModel,
    theta: ArrayLike,
    omega: ArrayLike,
    parameters: Sequence[str] | None = None,
    method: str = "auto",
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """FRFs and their derivatives with respect to parameters.

    Parameters
    ----------
    model : PelvisModel
    theta : (n_param,) array_like
        Full parameter vector, SI units.
    omega : (n_freq,) array_like, rad/s
    parameters : sequence of str, optional
        Names to differentiate by (default: all of ``model.parameters``).
    method : {"auto", "modal", "direct"}
        ``"modal"``: :class:`ModalJacobian` (default when it applies); ``"direct"``: the reference.

    Returns
    -------
    H : (n_out, n_freq) complex ndarray, m/N
    dH : (n_p, n_out, n_freq) complex ndarray, m/N per unit of each parameter (SI)
    """
    if method not in ("auto", "modal", "direct"):
        raise ParameterError(f"method {method!r} must be one of ('auto', 'modal', 'direct')")
    t = model.parameters.check(theta)
    if t.ndim != 1:
        raise ParameterError(f"frf_jacobian takes one parameter vector, got shape {t.shape}")
    w = check_omega(omega)
    names = tuple(model.parameters.names if parameters is None else parameters)
    model.parameters.indices(names)
    if method == "modal" or (method == "auto" and modal_applicable(model)):
        return modal_jacobian(model, w, names).frf_jacobian(t)
    return _direct_jacobian(model, t, w, names)


def _direct_jacobian(
    model: PelvisModel, t: NDArray[np.float64], w: NDArray[np.float64], names: Sequence[str]
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """The reference: one direct solve per line with ``1 + n_out`` right-hand sides; layout of :func:`frf_jacobian`."""
    coef = term_coefficients(model, t, w)
    law = model.law_values(t)
    z = dynamic_stiffness(model, t, w)
    rhs0 = np.concatenate([model.input_vector[:, None], model.output_map.T], axis=1).astype(complex)
    sol = np.linalg.solve(z, np.broadcast_to(rhs0, (w.size, *rhs0.shape)))
    x, yt = sol[..., 0], sol[..., 1:]
    h: NDArray[np.complex128] = np.swapaxes(x @ model.output_map.T, 0, 1)
    # V[p] = (dZ/dp) x for every parameter, (n_p, F, n); then dH[p] = -(Z^-1 T^T)^T V[p], one batched product
    v = np.zeros((len(names), w.size, x.shape[-1]), dtype=complex)
    for spec in model.matrices:
        rows = [i for i, name in enumerate(names) if name in spec.parameters]
        if not rows or spec.name not in coef:
            continue
        dmat = spec.basis[[spec.parameters.index(names[i]) for i in rows]]
        v[rows] += coef[spec.name][None, :, None] * np.swapaxes(dmat @ x.T, 1, 2)
    for term in model.terms:
        for name in term.parameters:
            if name in names:
                dc = term.coefficient_derivative(w, law, name)
                v[list(names).index(name)] += dc[:, None] * (x @ model.matrix(term.matrix, t).T)
    if model.modal_damping is not None:  # dC_m/dp = M Phi (Phi^T dC_m/dp Phi) Phi^T M, symmetric
        lam, phi = (a[0] for a in undamped_modes(model, t[None]))
        mp = model.matrix("M", t) @ phi
        dc = mp @ _modal_damping_sensitivity(model, t, names, lam, phi) @ mp.T
        v += 1j * w[None, :, None] * (x @ dc)
    dh: NDArray[np.complex128] = -np.transpose(np.swapaxes(v, 0, 1) @ yt, (1, 2, 0))  # (n_p, n_out, F)
    return output_law_jacobian(model, t, w, h, dh, names)


def _modal_damping_sensitivity(
    model: PelvisModel,
    t: NDArray[np.float64],
    names: Sequence[str],
    lam: NDArray[np.float64],
    phi: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``Phi^T (dC_m/dp) Phi`` (n_p, n, n) of modal damping at one vector with its modes ``(lam, phi)``.

    :func:`bayespelvis.frf.modal_damping.damping_sensitivity` from ``Phi^T (dK/dp) Phi`` and
    ``Phi^T (dM/dp) Phi`` (~``4 n^3`` flops per parameter that enters ``K`` or ``M``).
    """
    n, k = model.n_dof, len(names)
    gk, gm = np.zeros((k, n, n)), np.zeros((k, n, n))
    for g, matrix in ((gk, "K"), (gm, "M")):
        for i, name in enumerate(names):
            if name in model.matrix_spec(matrix).parameters:
                g[i] = phi.T @ model.matrix_derivative(matrix, name) @ phi
    zeta = damping_ratios(model, t[None])[0]
    return damping_sensitivity(lam, zeta, gk, gm, ratio_derivatives(model, names))
