"""The modal (Woodbury) route of Eq. 1: few lines, many parameter vectors.

With ``K Phi = M Phi Lambda``, ``Phi^T M Phi = I`` and ``C = F^T W F`` (8
dashpots), ``Phi^T Z Phi = c_K Lambda + c_M I + c_C U^T W U`` with ``U = F Phi``:
a diagonal plus a rank-8 term. Woodbury's identity

    Z'^-1 = D^-1 - D^-1 U^T Wt (I + U D^-1 U^T Wt)^-1 U D^-1,   D = c_K Lambda + c_M I,  Wt = c_C W,

leaves one 8 x 8 complex solve per line after one 18 x 18 ``eigh`` per
parameter vector (no inverse of ``W``, so zero dashpots are allowed).

:class:`ModalEvaluator` fixes the frequency grid (and the outputs) and
precomputes everything that does not depend on the parameters: the matrix
bases, and the coefficients ``c_A(omega)`` of the terms that are affine in their
parameters (:attr:`~bayespelvis.model.terms.Term.affine`). When ``M`` is diagonal,
the coefficients of ``K`` and ``M`` are real and that of ``C`` imaginary (the
paper's Eq. 1: ``c_K = 1 + f_k omega / (4 omega_max)``, ``c_M = -omega^2``,
``c_C = j (omega + f_c omega_max / 4)``), ``D`` is real and every product with a
real matrix runs in real arithmetic on the ``float64`` view of the complex
arrays, frequency last. Other models take the general complex path.

Woodbury's identity cancels large ``D^-1`` terms when a line falls close to an
undamped natural frequency: when ``|D|`` on some line is below ``1e-9`` of the
scale of its rounding error, ``max|c_K| max|lambda| + max|c_M|`` (the eigenvalues
are exact to ``eps lambda_max``, not to ``eps lambda_i``), the evaluator solves
that parameter vector directly.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.frf.stiffness import check_omega, dynamic_stiffness, term_coefficients
from bayespelvis.model.assembly import PelvisModel

__all__ = [
    "ModalBasis",
    "ModalEvaluator",
    "frf_modal",
    "modal_applicable",
    "modal_basis",
    "modal_evaluator",
    "modal_resolvent",
]

# Woodbury is trusted when every |c_K lambda_i + c_M| exceeds this fraction of max|c_K| max|lambda| + max|c_M|.
WOODBURY_MARGIN = 1e-9
# Evaluators kept per model (one per grid; the sampler and the optimizers use one or two grids).
_CACHE_SIZE = 8
# Parameter vectors per block of the fast path: measured fastest (7.6 ms for 64 vectors against 9.9 ms in one block).
_BATCH_CHUNK = 8
# Relative agreement that declares a term's coefficient affine on the grid (checked at the nominal values).
_AFFINE_RTOL = 1e-12


def modal_applicable(model: PelvisModel) -> bool:
    """Whether the modal route applies: only ``M``, ``K`` and a factored ``C``."""
    ok = model.cache.get("modal_applicable")
    if ok is None:
        names = {m.name for m in model.matrices}
        ok = names == {"M", "K", "C"} and model.matrix_spec("C").factors is not None
        model.cache["modal_applicable"] = ok
    return bool(ok)


@dataclass(frozen=True)
class _ModalKernel:
    """Parameter-independent constants of the modal route for one model (cached on the model)."""

    m_index: NDArray[np.intp]
    k_index: NDArray[np.intp]
    c_index: NDArray[np.intp]
    m_diag_basis: NDArray[np.float64] | None  # (n_m, n) when M is diagonal
    m_flat: NDArray[np.float64]  # (n_m, n*n)
    k_flat: NDArray[np.float64]  # (n_k, n*n)
    c_weights: NDArray[np.float64]  # (n_c, r)
    factors: NDArray[np.float64]  # (r, n)
    rank: int


def _kernel(model: PelvisModel) -> _ModalKernel:
    kern = model.cache.get("modal")
    if isinstance(kern, _ModalKernel):
        return kern
    if not modal_applicable(model):
        raise ModelError("the modal route needs a model with only M, K and a factored C; use method='direct'")
    ms, ks, cs = model.matrix_spec("M"), model.matrix_spec("K"), model.matrix_spec("C")
    if cs.factors is None or cs.weights is None:  # pragma: no cover - modal_applicable checked the factors
        raise ModelError("matrix 'C' is not factored")
    n = model.n_dof
    kern = _ModalKernel(
        m_index=model.matrix_index("M"),
        k_index=model.matrix_index("K"),
        c_index=model.matrix_index("C"),
        m_diag_basis=np.diagonal(ms.basis, axis1=1, axis2=2).copy() if ms.diagonal else None,
        m_flat=ms.basis.reshape(len(ms.parameters), n * n),
        k_flat=ks.basis.reshape(len(ks.parameters), n * n),
        c_weights=cs.weights,
        factors=cs.factors,
        rank=cs.factors.shape[0],
    )
    model.cache["modal"] = kern
    return kern


@dataclass(frozen=True)
class ModalBasis:
    """Undamped modal basis of ``(K, M)`` for a batch of parameter vectors.

    Attributes
    ----------
    lam : (n_batch, n_dof) ndarray, rad^2/s^2
        Eigenvalues ``omega_i^2`` of ``K phi = omega^2 M phi``.
    p : (n_batch, n_dof, n_dof) ndarray
        Mass-normalised modes ``Phi`` (``Phi^T M Phi = I``).
    u : (n_batch, n_rank, n_dof) ndarray
        Dashpot vectors in modal coordinates, ``U = F Phi``.
    tq : (n_batch, n_out, n_dof) ndarray
        Output map in modal coordinates ``T Phi``.
    bq : (n_batch, n_dof) ndarray
        Input in modal coordinates ``Phi^T b``.
    w : (n_batch, n_rank) ndarray, N s/m
        Dashpot coefficients, ``C = F^T diag(w) F``.
    """

    lam: NDArray[np.float64]
    p: NDArray[np.float64]
    u: NDArray[np.float64]
    tq: NDArray[np.float64]
    bq: NDArray[np.float64]
    w: NDArray[np.float64]


@functools.cache
def _dsyev_lwork(n: int) -> int:
    return int(lapack.dsyev_lwork(n)[0])


def _eigh(k: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``numpy.linalg.eigh`` of a stack of symmetric matrices; one matrix straight through LAPACK.

    For a single 18 x 18 matrix the direct call to ``dsyev`` (implicit QL/QR,
    measured 23 us against 29 us for ``numpy.linalg.eigh``) saves the array
    handling of the gufunc; the transpose of the symmetric C-ordered matrix is
    the Fortran-ordered matrix, so nothing is copied.
    """
    if k.shape[0] != 1:
        return np.linalg.eigh(k)
    lam, q, info = lapack.dsyev(k[0].T, compute_v=1, lower=1, lwork=_dsyev_lwork(k.shape[1]), overwrite_a=1)
    if info != 0:  # pragma: no cover - dsyev fails only on NaN/inf, which numpy reports the same way
        return np.linalg.eigh(k)
    return lam[None], q[None]


def _eigenbasis(kern: _ModalKernel, theta: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eigenvalues (n_batch, n) and mass-normalised modes (n_batch, n, n) of ``(K, M)``."""
    n = kern.factors.shape[1]
    k = (theta[:, kern.k_index] @ kern.k_flat).reshape(-1, n, n)
    if kern.m_diag_basis is not None:
        s = 1.0 / np.sqrt(theta[:, kern.m_index] @ kern.m_diag_basis)
        k *= s[:, :, None]
        k *= s[:, None, :]
        lam, q = _eigh(k)
        q *= s[:, :, None]
        return lam, q
    m = (theta[:, kern.m_index] @ kern.m_flat).reshape(-1, n, n)
    li = np.linalg.inv(np.linalg.cholesky(m))
    lam, q = np.linalg.eigh(li @ k @ np.swapaxes(li, -1, -2))
    return lam, np.swapaxes(li, -1, -2) @ q


def modal_basis(model: PelvisModel, theta: NDArray[np.float64]) -> ModalBasis:
    """:class:`ModalBasis` of a (validated) batch of parameter vectors (n_batch, n_param)."""
    kern = _kernel(model)
    lam, p = _eigenbasis(kern, theta)
    r = kern.rank
    rq = np.vstack([kern.factors, model.output_map, model.input_vector[None, :]]) @ p
    return ModalBasis(lam, p, rq[:, :r], rq[:, r:-1], rq[:, -1], theta[:, kern.c_index] @ kern.c_weights)


def modal_resolvent(
    basis: ModalBasis, coef: dict[str, NDArray[np.complex128]], rhs: NDArray[np.float64]
) -> NDArray[np.complex128]:
    """``Z'(omega)^-1 rhs`` in modal coordinates by Woodbury's identity (general complex path).

    Parameters
    ----------
    basis : ModalBasis
    coef : dict
        Summed coefficients ``c_M, c_K, c_C`` (n_batch, n_freq) (:func:`~bayespelvis.frf.stiffness.term_coefficients`).
    rhs : (n_batch, n_dof, k) ndarray
        Right-hand sides in modal coordinates.

    Returns
    -------
    (n_batch, n_freq, n_dof, k) complex ndarray
    """
    dd = 1.0 / (coef["K"][:, :, None] * basis.lam[:, None, :] + coef["M"][:, :, None])  # (B, F, n)
    wt = coef["C"][:, :, None] * basis.w[:, None, :]  # (B, F, r)
    u = basis.u
    r = u.shape[1]
    uu = (u[:, :, None, :] * u[:, None, :, :]).reshape(u.shape[0], r * r, -1)  # (B, r*r, n)
    a = (dd @ np.swapaxes(uu, -1, -2)).reshape(*dd.shape[:2], r, r) * wt[:, :, None, :]
    a[..., np.arange(r), np.arange(r)] += 1.0
    dr = dd[..., None] * rhs[:, None]  # (B, F, n, k)
    z = np.linalg.solve(a, u[:, None] @ dr)  # (B, F, r, k)
    return dr - dd[..., None] * (np.swapaxes(u, -1, -2)[:, None] @ (wt[..., None] * z))


@dataclass(frozen=True)
class _Affine:
    """``c(omega; theta) = base + theta[:, index] @ slope`` on a fixed grid."""

    base: NDArray[np.complex128]  # (F,)
    index: NDArray[np.intp]  # (k,)
    slope: NDArray[np.complex128]  # (k, F)


def _affine_coefficients(model: PelvisModel, omega: NDArray[np.float64]) -> dict[str, _Affine] | None:
    """Per matrix, the affine form of its summed coefficient; None unless every term is affine.

    A term that claims :attr:`~bayespelvis.model.terms.Term.affine` is checked at the
    model's nominal values; a mismatch makes the evaluator take the general path.
    """
    space = model.parameters
    base: dict[str, NDArray[np.complex128]] = {}
    slopes: dict[str, dict[int, NDArray[np.complex128]]] = {}
    for term in model.terms:
        if term.parameters and not term.affine:
            return None
        zero = {p: 0.0 for p in term.parameters}
        c0 = np.asarray(term.coefficient(omega, zero) * np.ones(omega.size), dtype=complex)
        dcs = {
            p: np.asarray(term.coefficient_derivative(omega, zero, p) * np.ones(omega.size), dtype=complex)
            for p in term.parameters
        }
        # the claim is spot-checked at the nominal values and at two shifts (the nominal f_k = 0 alone proves
        # nothing; no finite set of points proves affinity, a term that lies deliberately can pass)
        for shift in (0.0, 1.0, 0.37):
            law = {p: float(space.nominal[space.index(p)]) + shift for p in term.parameters}
            exact = np.asarray(term.coefficient(omega, law), dtype=complex)
            affine = c0 + sum((law[p] * dcs[p] for p in term.parameters), np.zeros(omega.size, dtype=complex))
            tol = _AFFINE_RTOL * max(1.0, float(np.abs(exact).max()))
            if not np.allclose(affine, exact, rtol=_AFFINE_RTOL, atol=tol):
                return None
        for p in term.parameters:
            i = space.index(p)
            per = slopes.setdefault(term.matrix, {})
            per[i] = per[i] + dcs[p] if i in per else dcs[p]
        base[term.matrix] = base[term.matrix] + c0 if term.matrix in base else c0
    out = {}
    for name, b in base.items():
        per = slopes.get(name, {})
        idx = np.array(sorted(per), dtype=np.intp)
        slope = np.array([per[i] for i in idx]).reshape(idx.size, omega.size)
        out[name] = _Affine(b, idx, slope)
    return out


class ModalEvaluator:
    """Receptances of one model on one frequency grid for many parameter vectors.

    Everything that does not depend on the parameters is computed once (see the
    module docstring); a call costs one 18 x 18 ``eigh`` and ``n_freq`` 8 x 8
    complex solves per parameter vector.

    Parameters
    ----------
    model : PelvisModel
        A model with only ``M``, ``K`` and a factored ``C`` (:func:`modal_applicable`).
    omega : (n_freq,) array_like, rad/s
    outputs : sequence of int, optional
        Rows of the model's outputs to return, in that order (default: all).

    Raises
    ------
    ModelError
        If the modal route does not apply to the model.
    DataError
        If ``omega`` is not a non-empty 1-d array of finite values >= 0.
    ParameterError
        If an output index is out of range.

    Attributes
    ----------
    fast : bool
        Whether the real-arithmetic path applies (diagonal ``M``, affine terms,
        real ``c_K, c_M``, imaginary ``c_C``).
    """

    def __init__(self, model: PelvisModel, omega: ArrayLike, outputs: Sequence[int] | None = None) -> None:
        kern = _kernel(model)
        w = check_omega(omega).copy()
        w.setflags(write=False)
        rows = np.arange(model.n_out) if outputs is None else np.asarray(outputs, dtype=np.intp).reshape(-1)
        if rows.size == 0 or rows.min() < 0 or rows.max() >= model.n_out:
            raise ParameterError(f"outputs must be indices in [0, {model.n_out}), got {rows.tolist()}")
        self.model = model
        self.omega = w
        self.outputs = rows
        self._kern = kern
        r = kern.rank
        self._rank = r
        self._stacked = np.vstack([kern.factors, model.output_map[rows], model.input_vector[None, :]])
        plan = _affine_coefficients(model, w)
        fast = (
            plan is not None
            and kern.m_diag_basis is not None
            and set(plan) == {"M", "K", "C"}
            and all(not np.any(plan[x].base.imag) and not np.any(plan[x].slope.imag) for x in ("K", "M"))
            and not np.any(plan["C"].base.real)
            and not np.any(plan["C"].slope.real)
        )
        self.fast = bool(fast)
        if plan is not None and fast and kern.m_diag_basis is not None:
            # c_K, c_M and c_C / j stacked: (3, F) = base + theta[law] @ slope, one product per call
            parts = (plan["K"], plan["M"], plan["C"])
            law = np.array(sorted({int(i) for a in parts for i in a.index}), dtype=np.intp)
            slope = np.zeros((law.size, 3, w.size))
            for row, (a, take) in enumerate(zip(parts, (np.real, np.real, np.imag), strict=True)):
                for i, sl in zip(a.index, a.slope, strict=True):
                    slope[int(np.searchsorted(law, i)), row] = take(sl)
            self._coef_base = np.stack([parts[0].base.real, parts[1].base.real, parts[2].base.imag])
            self._coef_law = law
            self._coef_slope = slope.reshape(law.size, 3 * w.size)
            # |c_M| bound of the guard, constant when no law parameter enters M (the paper: c_M = -omega^2)
            self._cm_absmax = None if np.any(slope[:, 1]) else float(np.abs(self._coef_base[1]).max())
            self._eye = np.eye(r)
            # one gather of the parameters the call needs: stiffnesses, masses, dashpots, laws
            parts_idx = (kern.k_index, kern.m_index, kern.c_index, law)
            self._gather = np.concatenate(parts_idx).astype(np.intp)
            ends = np.cumsum([0, *(x.size for x in parts_idx)])
            self._slices = tuple(slice(int(a), int(b)) for a, b in itertools.pairwise(ends))
            self._m_diag = kern.m_diag_basis  # M is diagonal on the fast path

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self.omega.setflags(write=False)  # a pickled copy stays read-only

    def __repr__(self) -> str:
        return (
            f"ModalEvaluator(model={self.model.spec.name!r}, n_freq={self.omega.size}, "
            f"n_outputs={self.outputs.size}, fast={self.fast})"
        )

    def __call__(self, theta: NDArray[np.float64]) -> NDArray[np.complex128]:
        """Receptances for validated full parameter vector(s).

        Parameters
        ----------
        theta : (n_param,) or (n_batch, n_param) ndarray
            Full parameter vector(s), SI units, already validated
            (``model.parameters.check``); the caller's array is not modified.

        Returns
        -------
        (n_outputs, n_freq) or (n_batch, n_outputs, n_freq) complex ndarray, m/N
        """
        t = theta if theta.ndim == 2 else theta[None, :]
        h = self._fast_chunked(t) if self.fast else self._general(t)
        return h if theta.ndim == 2 else h[0]

    # ------------------------------------------------------------------ paths
    def _fast_chunked(self, t: NDArray[np.float64]) -> NDArray[np.complex128]:
        """:meth:`_fast` over blocks of ``_BATCH_CHUNK`` vectors (the work arrays then stay in cache)."""
        nb = t.shape[0]
        if nb <= _BATCH_CHUNK:
            return self._fast(t)
        out = np.empty((nb, self.outputs.size, self.omega.size), dtype=complex)
        for i0 in range(0, nb, _BATCH_CHUNK):
            out[i0 : i0 + _BATCH_CHUNK] = self._fast(t[i0 : i0 + _BATCH_CHUNK])
        return out

    def _fast(self, t: NDArray[np.float64], guard: bool = True) -> NDArray[np.complex128]:
        """Real-arithmetic path, (B, n_sel, F) complex.

        Complex arrays keep frequency last, so every product with a real matrix runs
        on their ``float64`` view (real and imaginary parts interleaved) in real BLAS.
        """
        kern, r = self._kern, self._rank
        nb, nf = t.shape[0], self.omega.size
        tt = t[:, self._gather]
        tk, tm, tc, tl = (tt[:, sl] for sl in self._slices)
        n = kern.factors.shape[1]
        k = (tk @ kern.k_flat).reshape(nb, n, n)
        s = np.power(tm @ self._m_diag, -0.5)  # M^-1/2, M diagonal
        k *= s[:, :, None]
        k *= s[:, None, :]
        lam, phi = _eigh(k)
        phi *= s[:, :, None]  # Phi, Phi^T M Phi = I
        rq = self._stacked @ phi  # (B, r + n_sel + 1, n)
        u, tq, bq = rq[:, :r], rq[:, r:-1], rq[:, -1]
        coef = (
            (self._coef_base.reshape(-1) + tl @ self._coef_slope).reshape(nb, 3, nf)
            if tl.size
            else self._coef_base[None]
        )
        ck, cm, cc = coef[:, 0], coef[:, 1], coef[:, 2]  # c_K, c_M (real), c_C = j cc
        wti = (tc @ kern.c_weights)[:, :, None] * cc[:, None, :]  # Wt = j wti, (B, r, F)
        d = lam[:, :, None] * ck[:, None, :]
        d += cm[:, None, :]  # D, (B, n, F)
        dd = np.reciprocal(d, out=d)
        if guard:
            # a line with |D| <= margin (max|c_K| max|lambda| + max|c_M|) somewhere in the block? (the absolute
            # error of D, from the eigenvalues and the sum, scales with lambda_max, not with the mode's own lambda)
            cm_max = self._cm_absmax if self._cm_absmax is not None else float(np.abs(cm).max())
            lam_max = max(float(lam[:, -1].max()), -float(lam[:, 0].min()))
            scale = float(np.abs(ck).max()) * lam_max + cm_max
            if max(float(dd.max()), -float(dd.min())) * WOODBURY_MARGIN * scale >= 1.0:
                return self._guarded(t, lam, ck, cm, dd)
        uu = (u[:, :, None, :] * u[:, None, :, :]).reshape(nb, r * r, n)
        g = np.swapaxes(dd, 1, 2) @ np.swapaxes(uu, 1, 2)  # U D^-1 U^T per line, (B, F, r*r), real
        a = np.empty((nb, nf, r, r), dtype=complex)  # I + U D^-1 U^T Wt
        np.multiply(g.reshape(nb, nf, r, r), np.swapaxes(wti, 1, 2)[:, :, None, :], out=a.imag)
        a.real[...] = self._eye
        y = (u * bq[:, None, :]) @ dd  # U D^-1 Phi^T b, (B, r, F), real
        z = np.linalg.solve(a, np.swapaxes(y, 1, 2)[..., None])[..., 0]  # (B, F, r)
        v = np.multiply(np.swapaxes(z, 1, 2), -1j * wti, out=np.empty((nb, r, nf), dtype=complex))  # -Wt z
        x = (np.swapaxes(u, 1, 2) @ v.view(np.float64)).view(np.complex128)  # -U^T Wt z, (B, n, F)
        x.real += bq[:, :, None]
        x *= dd  # x' = D^-1 (Phi^T b - U^T Wt z)
        return (tq @ x.view(np.float64)).view(np.complex128)  # (B, n_sel, F)

    def _guarded(
        self,
        t: NDArray[np.float64],
        lam: NDArray[np.float64],
        ck: NDArray[np.float64],
        cm: NDArray[np.float64],
        dd: NDArray[np.float64],
    ) -> NDArray[np.complex128]:
        """The fast path per vector, with a direct solve for the vectors whose lines hit a natural frequency.

        A vector is solved directly when ``|D| <= WOODBURY_MARGIN (max|c_K| max|lambda| + max|c_M|)``
        on one of its lines: ``D`` then has fewer than ~7 correct digits.
        """
        scale = np.abs(ck).max(axis=-1) * np.abs(lam).max(axis=-1) + np.abs(cm).max(axis=-1)  # (B,)
        bad = np.abs(dd).max(axis=(1, 2)) * WOODBURY_MARGIN * scale >= 1.0
        out = np.empty((t.shape[0], self.outputs.size, self.omega.size), dtype=complex)
        if np.any(~bad):
            out[~bad] = self._fast(t[~bad], guard=False)
        for i in np.flatnonzero(bad):
            z = dynamic_stiffness(self.model, t[i], self.omega)
            x = np.linalg.solve(z, np.broadcast_to(self.model.input_vector.astype(complex), z.shape[:-1])[..., None])
            out[i] = self.model.output_map[self.outputs] @ x[..., 0].T
        return out

    def _general(self, t: NDArray[np.float64]) -> NDArray[np.complex128]:
        """Any frequency laws: complex coefficients from the terms at every call."""
        basis = modal_basis(self.model, t)
        coef = term_coefficients(self.model, t, self.omega)
        x = modal_resolvent(basis, coef, basis.bq[:, :, None])[..., 0]  # (B, F, n)
        return basis.tq[:, self.outputs] @ np.swapaxes(x, -1, -2)  # (B, n_sel, F)


def modal_evaluator(model: PelvisModel, omega: ArrayLike) -> ModalEvaluator:
    """The :class:`ModalEvaluator` of a model and grid (all outputs), cached on the model.

    A grid seen before (same values) skips the validation and the precomputation.
    """
    w = np.asarray(omega, dtype=float)
    key = (w.shape, w.tobytes())
    cache = model.cache.setdefault("modal_evaluators", {})
    if not isinstance(cache, dict):  # pragma: no cover - the cache slot is ours
        raise ModelError("model cache slot 'modal_evaluators' is corrupt")
    ev = cache.get(key)
    if ev is None:
        ev = ModalEvaluator(model, w)
        if len(cache) >= _CACHE_SIZE:
            cache.pop(next(iter(cache)))
        cache[key] = ev
    return ev


def frf_modal(model: PelvisModel, theta: ArrayLike, omega: ArrayLike) -> NDArray[np.complex128]:
    """Receptances by Woodbury's identity in the undamped modal basis (fast for few lines).

    Through the cached :class:`ModalEvaluator` of the grid (:func:`modal_evaluator`).
    Parameters and returns as :func:`~bayespelvis.frf.synthesis.frf_direct`.

    Raises
    ------
    ModelError
        If the model has matrices other than ``M``, ``K``, ``C`` (:func:`modal_applicable`).
    """
    if not modal_applicable(model):
        raise ModelError("frf_modal needs a model with only M, K and a factored C; use method='direct'")
    t = model.parameters.check(theta)
    return modal_evaluator(model, omega)(t)
