"""Fast FRFs and analytic Jacobian of the paper's model on a fixed frequency grid.

The updating cost (Eq. 6) is evaluated thousands of times on one 12- or 56-line
grid, so everything that does not depend on the parameters is precomputed here.
The mathematics is that of :func:`bayespelvis.frf.derivatives.frf_jacobian`
(and tested against it), specialised to the five terms of Eq. 1,

    Z(omega) = -omega^2 M + (1 + f_k omega / (4 omega_max)) K + j (omega + f_c omega_max / 4) C,

and organised so that the work is a handful of large matrix products:

* undamped modal basis ``K Phi = M Phi Lambda``, ``Phi^T M Phi = I`` (one 18 x 18
  ``eigh`` per parameter vector; ``M`` is diagonal);
* in modal coordinates ``Z' = E^-1 + j c_C U^T W U`` with the diagonal
  ``E^-1 = c_K Lambda - omega^2`` and the 8 dashpots ``C = F^T W F``, ``U = F Phi``;
  Woodbury's identity ``Z'^-1 = E - E U^T Wt (I + U E U^T Wt)^-1 U E``,
  ``Wt = j c_C W``, leaves one 8 x 8 inverse per line;
* forward sensitivities: ``x' = Z'^-1 Phi^T b``, ``dH/dp = -c_p(omega) T Phi Z'^-1 G_p x'``
  with ``G_p = Phi^T (dA/dp) Phi`` (``dA/dp`` the basis matrix of parameter ``p``
  in ``M``, ``K`` or ``C``; ``K`` itself for ``f_k``, ``C`` for ``f_c``) and
  ``c_p`` the coefficient of its matrix in Eq. 1 (``-omega^2``, ``c_K``, ``j c_C``,
  ``omega / (4 omega_max)``, ``j omega_max / 4``).

Real-by-complex products use the ``float64`` view of the complex arrays, so no
real matrix is ever promoted to complex. Woodbury's identity loses accuracy
only when a line falls within ~1e-9 (relative) of an undamped natural
frequency; there the kernel falls back to a direct solve of ``Z``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.terms import Elastic, FrequencyStiffness, Hysteretic, Inertia, Viscous

__all__ = ["FRFKernel", "kernel_applicable"]

_PAPER_TERMS = {Inertia: "M", Elastic: "K", FrequencyStiffness: "K", Viscous: "C", Hysteretic: "C"}
# Woodbury is used when every |c_K lambda_i - omega^2| exceeds this fraction of |c_K lambda_i| + omega^2.
_WOODBURY_MARGIN = 1e-9


def kernel_applicable(model: PelvisModel) -> bool:
    """Whether the model is the paper's: a diagonal ``M``, ``K``, a factored ``C`` and the five terms of Eq. 1.

    Parameters
    ----------
    model : PelvisModel
    """
    mats = {m.name: m for m in model.matrices}
    if set(mats) != {"M", "K", "C"} or not mats["M"].diagonal or mats["C"].factors is None:
        return False
    if len(model.terms) != len(_PAPER_TERMS) or {type(t) for t in model.terms} != set(_PAPER_TERMS):
        return False
    for t in model.terms:
        if t.matrix != _PAPER_TERMS[type(t)] or getattr(t, "omega_max", model.omega_max) != model.omega_max:
            return False
    return {"f_k", "f_c"} <= set(model.parameters.names)


_Modal = dict[str, NDArray[np.float64]]
_Woodbury = tuple[NDArray[np.float64], NDArray[np.complex128], NDArray[np.complex128], NDArray[np.complex128]]


def _rv(a: NDArray[np.complex128]) -> NDArray[np.float64]:
    return a.view(np.float64)


def _cv(a: NDArray[np.float64]) -> NDArray[np.complex128]:
    return a.view(np.complex128)


class FRFKernel:
    """FRFs and derivatives of the paper's model on one grid, for many parameter vectors.

    Parameters
    ----------
    model : PelvisModel
        A model with the matrices and terms of Eq. 1 (:func:`kernel_applicable`).
    omega : (n_freq,) array_like, rad/s
    parameters : sequence of str, optional
        Names to differentiate by, in Jacobian order (default: all of ``model.parameters``).

    Raises
    ------
    ModelError
        If the model is not the paper's (then use ``frf_jacobian``).
    ParameterError
        If ``omega`` is not a non-empty 1-d array of finite values >= 0, or a name is unknown.
    """

    def __init__(self, model: PelvisModel, omega: ArrayLike, parameters: Sequence[str] | None = None) -> None:
        if not kernel_applicable(model):
            raise ModelError("FRFKernel needs the paper's model (diagonal M, K, factored C, the five terms of Eq. 1)")
        w = np.array(omega, dtype=float)
        if w.ndim != 1 or w.size == 0 or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ParameterError(f"omega must be a non-empty 1-d array of finite rad/s >= 0, got shape {w.shape}")
        space = model.parameters
        names = tuple(space.names if parameters is None else parameters)
        space.indices(names)
        self.model = model
        self.omega = w
        self.names = names
        mats = {m.name: m for m in model.matrices}
        self._m, self._k, self._c = mats["M"], mats["K"], mats["C"]
        self._im, self._ik, self._ic = (space.indices(x.parameters) for x in (self._m, self._k, self._c))
        self._ifk, self._ifc = space.index("f_k"), space.index("f_c")
        self._mdiag = np.array([np.diag(b) for b in self._m.basis])  # (3, n)
        assert self._c.factors is not None and self._c.weights is not None
        self._factors, self._weights = self._c.factors, self._c.weights
        self._w2 = w**2
        self._dk = w / (4.0 * model.omega_max)  # d c_K / d f_k
        n, nf, npar = model.n_dof, w.size, len(names)
        # basis matrices in Jacobian order; rows of f_k / f_c are filled per call with K / C
        basis = np.zeros((npar, n, n))
        coef = np.zeros((nf, npar), dtype=complex)  # -c_p(omega); K and C columns filled per call
        self._col_k: list[int] = []
        self._col_c: list[int] = []
        self._row_fk: list[int] = []
        self._row_fc: list[int] = []
        for j, name in enumerate(names):
            if name == "f_k":
                self._row_fk.append(j)
                coef[:, j] = -self._dk
            elif name == "f_c":
                self._row_fc.append(j)
                coef[:, j] = -1j * model.omega_max / 4.0
            elif name in self._m.parameters:
                basis[j] = self._m.basis[self._m.parameters.index(name)]
                coef[:, j] = self._w2
            elif name in self._k.parameters:
                basis[j] = self._k.basis[self._k.parameters.index(name)]
                self._col_k.append(j)
            elif name in self._c.parameters:
                basis[j] = self._c.basis[self._c.parameters.index(name)]
                self._col_c.append(j)
            else:  # pragma: no cover - kernel_applicable guarantees every parameter enters M, K, C or a law
                raise ModelError(f"parameter {name!r} enters no matrix of the model")
        self._basis = basis
        self._coef = coef
        self._x2 = np.empty((2 * nf, n))
        self._last: tuple[NDArray[np.float64], _Modal, _Woodbury | None] | None = None
        self._work: dict[str, NDArray[np.complex128]] = {}
        self._work_r: dict[str, NDArray[np.float64]] = {}

    # ------------------------------------------------------------------ helpers
    def _check(self, theta: ArrayLike) -> NDArray[np.float64]:
        t = self.model.parameters.check(theta)
        if t.ndim != 1:
            raise ParameterError(f"the kernel takes one parameter vector, got shape {t.shape}")
        return t

    def _modal(self, t: NDArray[np.float64]) -> _Modal:
        s = 1.0 / np.sqrt(t[self._im] @ self._mdiag)
        k = self._k.evaluate(t[self._ik])
        lam, q = np.linalg.eigh(k * s[:, None] * s[None, :])
        phi = s[:, None] * q
        u = self._factors @ phi
        ut = np.ascontiguousarray(u.T)
        uu = (u[:, None, :] * u[None, :, :]).reshape(-1, u.shape[1])  # rows (i, j): U_in U_jn
        return {"k": k, "lam": lam, "phi": phi, "u": u, "ut": ut, "uu": uu, "wv": t[self._ic] @ self._weights}

    def _woodbury(self, t: NDArray[np.float64], b: _Modal) -> _Woodbury | None:
        """``E`` (n, F), ``Wt`` (8, F), ``(I + U E U^T Wt)^-1`` (F, 8, 8) and ``x'`` (n, F); None if unsafe."""
        ck = 1.0 + t[self._ifk] * self._dk
        cc = self.omega + t[self._ifc] * self.model.omega_max / 4.0
        ck_lam = b["lam"][:, None] * ck[None, :]
        d = ck_lam - self._w2[None, :]
        if np.any(np.abs(d) <= _WOODBURY_MARGIN * (np.abs(ck_lam) + self._w2[None, :])):
            return None
        e = 1.0 / d
        r = b["u"].shape[0]
        wt = 1j * (b["wv"][:, None] * cc[None, :])  # (8, F)
        a = (b["uu"] @ e).reshape(r, r, -1).transpose(2, 0, 1) * wt.T[:, None, :]  # U E U^T Wt, (F, 8, 8)
        a += np.eye(r)
        ainv = np.linalg.inv(a)
        eb = e * (b["phi"].T @ self.model.input_vector)[:, None]  # (n, F), real
        y = wt * np.sum(ainv * (b["u"] @ eb).T[:, None, :], axis=-1).T  # (8, F)
        xq = eb - e * _cv(b["ut"] @ _rv(np.ascontiguousarray(y)))
        return e, wt, ainv, xq

    # ------------------------------------------------------------------ public
    def frf(self, theta: ArrayLike) -> NDArray[np.complex128]:
        """The receptances of one full parameter vector.

        Parameters
        ----------
        theta : (n_param,) array_like
            Full parameter vector, SI units.

        Returns
        -------
        (n_out, n_freq) complex ndarray, m/N
        """
        t = self._check(theta)
        b, wb = self._prepare(t)
        if wb is None:
            return self._direct(t)[0]
        tq = self.model.output_map @ b["phi"]
        return _cv(tq @ _rv(wb[3]))

    def _prepare(self, t: NDArray[np.float64]) -> tuple[_Modal, _Woodbury | None]:
        """Modal basis and Woodbury factors of ``t``, reused when the same vector comes again.

        ``least_squares`` evaluates the residuals at a trial point and, if the step is
        accepted, the Jacobian at the same point: the second call reuses the first's work.
        """
        last = self._last
        if last is not None and np.array_equal(last[0], t):
            return last[1], last[2]
        b = self._modal(t)
        wb = self._woodbury(t, b)
        self._last = (t.copy(), b, wb)
        return b, wb

    def frf_jacobian(self, theta: ArrayLike) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """FRFs and their derivatives with respect to :attr:`names` (layout of ``frf_jacobian``).

        Parameters
        ----------
        theta : (n_param,) array_like
            Full parameter vector, SI units.

        Returns
        -------
        H : (n_out, n_freq) complex ndarray, m/N
        dH : (n_p, n_out, n_freq) complex ndarray, m/N per SI unit of each parameter
        """
        h, dh = self.frf_jacobian_ofp(theta)
        return h, np.ascontiguousarray(np.transpose(dh, (2, 0, 1)))

    def frf_jacobian_ofp(
        self, theta: ArrayLike, out: NDArray[np.complex128] | None = None
    ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """As :meth:`frf_jacobian`, with ``dH`` in the layout (n_out, n_freq, n_p) (no transpose).

        Parameters
        ----------
        theta : (n_param,) array_like
            Full parameter vector, SI units.
        out : (n_out, n_freq, n_p) complex ndarray, optional
            Where to write ``dH`` (a caller that evaluates many Jacobians reuses one array;
            fresh arrays of this size cost more in page faults than in arithmetic).

        Returns
        -------
        H : (n_out, n_freq) complex ndarray, m/N
        dH : (n_out, n_freq, n_p) complex ndarray, m/N per SI unit (``out`` when given)
        """
        t = self._check(theta)
        n_out, n, nf, npar = self.model.n_out, self.model.n_dof, self.omega.size, len(self.names)
        if out is not None and (out.shape != (n_out, nf, npar) or out.dtype != np.complex128):
            raise ParameterError(f"out must be a complex array of shape {(n_out, nf, npar)}, got {out.shape}")
        b, wb = self._prepare(t)
        if wb is None:
            h, dh_direct = self._direct(t)
            dh_t = np.transpose(dh_direct, (1, 2, 0))
            if out is None:
                return h, np.ascontiguousarray(dh_t)
            out[...] = dh_t
            return h, out
        e, wt, ainv, xq = wb
        buf_r, buf = self._buffers()
        phi = b["phi"]
        tq = self.model.output_map @ phi
        h = _cv(tq @ _rv(xq))
        basis = self._basis
        if self._row_fk or self._row_fc:
            basis = basis.copy()
            basis[self._row_fk] = b["k"]
            basis[self._row_fc] = self._c.evaluate(t[self._ic])
        g_mat = np.ascontiguousarray((phi.T @ basis @ phi).transpose(2, 1, 0)).reshape(n, n * npar)  # [m, (n, p)]
        coef = self._coef.copy()
        if self._col_k:
            coef[:, self._col_k] = -(1.0 + t[self._ifk] * self._dk)[:, None]
        if self._col_c:
            coef[:, self._col_c] = -1j * (self.omega + t[self._ifc] * self.model.omega_max / 4.0)[:, None]
        x2 = self._x2
        x2[:nf] = xq.real.T
        x2[nf:] = xq.imag.T
        v2 = np.matmul(x2, g_mat, out=buf_r["v2"]).reshape(2, nf, n, npar)  # G_p x', (re | im, F, n, p)
        v = buf["v"]
        v.real = v2[0].transpose(1, 0, 2)
        v.imag = v2[1].transpose(1, 0, 2)
        v *= coef
        v *= e[:, :, None]  # E V
        uev = buf["uev"]
        np.matmul(b["u"], _rv(v.reshape(n, nf * npar)), out=_rv(uev.reshape(-1, nf * npar)))
        q = buf["q"]
        np.matmul(ainv, uev.transpose(1, 0, 2), out=q.transpose(1, 0, 2))
        q *= wt[:, :, None]
        r = buf["r"]
        np.matmul(b["ut"], _rv(q.reshape(-1, nf * npar)), out=_rv(r.reshape(n, nf * npar)))
        r *= e[:, :, None]
        np.subtract(v, r, out=r)  # Z'^-1 (-c_p G_p x')
        dh = np.empty((n_out, nf, npar), dtype=complex) if out is None else out
        np.matmul(tq, _rv(r.reshape(n, nf * npar)), out=_rv(dh.reshape(n_out, nf * npar)))
        return h, dh

    def _buffers(self) -> tuple[dict[str, NDArray[np.float64]], dict[str, NDArray[np.complex128]]]:
        """Work arrays of :meth:`frf_jacobian_ofp` (real, complex), allocated once."""
        if not self._work:
            n, nf, npar, r = self.model.n_dof, self.omega.size, len(self.names), self._factors.shape[0]
            self._work_r = {"v2": np.empty((2 * nf, n * npar))}
            self._work = {
                "v": np.empty((n, nf, npar), dtype=complex),
                "uev": np.empty((r, nf, npar), dtype=complex),
                "q": np.empty((r, nf, npar), dtype=complex),
                "r": np.empty((n, nf, npar), dtype=complex),
            }
        return self._work_r, self._work

    def _direct(self, t: NDArray[np.float64]) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """Reference path: ``frf_jacobian(method="direct")``, used where Woodbury is unsafe."""
        from bayespelvis.frf.derivatives import frf_jacobian

        return frf_jacobian(self.model, t, self.omega, parameters=self.names, method="direct")
