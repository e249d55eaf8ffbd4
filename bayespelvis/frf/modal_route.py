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
parameters (:attr:`~bayespelvis.model.terms.Term.affine`). When those laws make the
coefficients of ``K`` and ``M`` real and that of ``C`` imaginary (the paper's Eq. 1:
``c_K = 1 + f_k omega / (4 omega_max)``, ``c_M = -omega^2``, ``c_C = j (omega + f_c omega_max / 4)``;
added point masses, supports and output laws keep it), ``D`` is real and every
product with a real matrix runs in real arithmetic on the ``float64`` view of the
complex arrays, frequency last (the fast path). Other laws take the general
complex path.

``M`` may be any symmetric positive definite matrix: a diagonal one (the paper's
rigid bodies, masses at their centres of gravity) scales ``K`` by ``M^-1/2``; a
point mass off a body's centre of gravity couples its translations and rotations,
and ``K phi = lambda M phi`` then goes through the Cholesky factor ``M = L L^T``
(``L^-1 K L^-T``, ~20 kflop more for 18 dofs: measured a few us against the ~25 us of
the eigenproblem itself).

:meth:`ModalEvaluator.factorize` hands the same factors of one vector (modes,
``D^-1``, ``Wt``, the inverse capacitance matrices, the modal response) to the
analytic derivatives (:class:`bayespelvis.frf.derivatives.ModalJacobian`), which
serve ``frf_jacobian`` and the updating kernel: one implementation of the route.

Woodbury's identity cancels large ``D^-1`` terms when a line falls close to an
undamped natural frequency: when ``|D|`` on some line is below ``1e-9`` of the
scale of its rounding error, ``max|c_K| max|lambda| + max|c_M|`` (the eigenvalues
are exact to ``eps lambda_max``, not to ``eps lambda_i``), the evaluator solves
that parameter vector directly.

The fast path runs compiled (numba, :mod:`bayespelvis.frf._kernel`) when it is available and
``BAYESPELVIS_KERNEL`` is not ``numpy``: the same steps as loops over the lines, batches in threads;
the NumPy methods here stay the reference, and take every vector the kernel declines (a line within
the margin, a negative dashpot scale, a mass matrix that is not positive definite).
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.frf._eig import _cholesky_basis, _eigh
from bayespelvis.frf._kernel import FastPlan
from bayespelvis.frf._kernel import backend as kernel_backend
from bayespelvis.frf.modal_damping import damping_diagonal, damping_ratios
from bayespelvis.frf.outputs import apply_output_laws, output_factor
from bayespelvis.frf.stiffness import check_omega, dynamic_stiffness, term_coefficients
from bayespelvis.model.assembly import PelvisModel

__all__ = [
    "ModalBasis",
    "ModalEvaluator",
    "ModalFactors",
    "damping_rank",
    "frf_modal",
    "modal_applicable",
    "modal_basis",
    "modal_evaluator",
    "modal_resolvent",
]

# Woodbury is trusted when every |c_K lambda_i + c_M| exceeds this fraction of max|c_K| max|lambda| + max|c_M|.
WOODBURY_MARGIN = 1e-9
#: The same without a low-rank damping part (:func:`_unsafe`): ``D`` within 1e-13 of its scale is a line on an
#: undamped natural frequency.
DIAGONAL_MARGIN = 1e-13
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
    m_const: NDArray[np.float64] | None  # (n, n), the part of M that no parameter scales
    k_const: NDArray[np.float64] | None  # (n, n)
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
        m_diag_basis=np.diagonal(ms.basis, axis1=1, axis2=2).copy() if ms.diagonal and ms.constant is None else None,
        m_flat=ms.basis.reshape(len(ms.parameters), n * n),
        k_flat=ks.basis.reshape(len(ks.parameters), n * n),
        m_const=ms.constant,
        k_const=ks.constant,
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
    s : (n_batch, n_dof) ndarray or None, rad/s
        Modal damping ``2 zeta_i omega_i`` (:mod:`bayespelvis.frf.modal_damping`); None without.
    """

    lam: NDArray[np.float64]
    p: NDArray[np.float64]
    u: NDArray[np.float64]
    tq: NDArray[np.float64]
    bq: NDArray[np.float64]
    w: NDArray[np.float64]
    s: NDArray[np.float64] | None = None


def modal_diagonal(
    lam: NDArray[np.float64],
    ck: NDArray[Any],
    cm: NDArray[Any],
    s: NDArray[np.float64] | None,
    omega: NDArray[np.float64],
) -> NDArray[Any]:
    """``D = c_K Lambda + c_M I (+ j omega S)`` on every line, (n_batch, n_freq, n_dof).

    ``lam`` and ``s`` (modal damping, or None) are (n_batch, n_dof), ``ck`` and ``cm`` (n_batch, n_freq).
    """
    d = ck[:, :, None] * lam[:, None, :] + cm[:, :, None]
    if s is not None:
        d = d + 1j * omega[None, :, None] * s[:, None, :]
    return d


@functools.cache
def _eye(r: int) -> NDArray[np.float64]:
    e = np.eye(r)
    e.setflags(write=False)
    return e


def _eigenbasis(
    kern: _ModalKernel, tk: NDArray[np.float64], tm: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eigenvalues (n_batch, n) and mass-normalised modes (n_batch, n, n) of ``(K, M)``.

    Parameters
    ----------
    kern : _ModalKernel
    tk, tm : (n_batch, n_k), (n_batch, n_m) ndarray
        The parameters of ``K`` and ``M``.

    A diagonal ``M`` scales ``K`` by ``M^-1/2`` (``n^2`` flops); any other symmetric
    ``M`` (a point mass off a body's centre of gravity couples its translations and
    rotations) goes through its Cholesky factor (:func:`_cholesky_basis`).
    """
    n = kern.factors.shape[1]
    k = (tk @ kern.k_flat).reshape(-1, n, n)
    if kern.k_const is not None:
        k += kern.k_const
    if kern.m_diag_basis is not None:
        s = np.power(tm @ kern.m_diag_basis, -0.5)  # M^-1/2
        k *= s[:, :, None]
        k *= s[:, None, :]
        lam, q = _eigh(k)
        q *= s[:, :, None]
        return lam, q
    m = (tm @ kern.m_flat).reshape(-1, n, n)
    if kern.m_const is not None:
        m += kern.m_const
    return _cholesky_basis(k, m)


def damping_rank(model: PelvisModel) -> int:
    """Rank of the modal route's low-rank damping part: 0 when ``C`` is exactly zero (no parameter scales its
    factors, or they are zero) or the route does not apply; the guard (:func:`_unsafe`) and the route choice
    (:func:`bayespelvis.frf.synthesis.auto_method`) depend on it."""
    if not modal_applicable(model):
        return 0
    kern = _kernel(model)
    return kern.rank if np.size(kern.c_weights) and np.any(kern.factors) else 0


def modal_basis(model: PelvisModel, theta: NDArray[np.float64]) -> ModalBasis:
    """:class:`ModalBasis` of a (validated) batch of parameter vectors (n_batch, n_param)."""
    kern = _kernel(model)
    lam, p = _eigenbasis(kern, theta[:, kern.k_index], theta[:, kern.m_index])
    r = kern.rank
    rq = np.vstack([kern.factors, model.output_map, model.input_vector[None, :]]) @ p
    s = damping_diagonal(damping_ratios(model, theta), lam) if model.modal_damping is not None else None
    return ModalBasis(lam, p, rq[:, :r], rq[:, r:-1], rq[:, -1], theta[:, kern.c_index] @ kern.c_weights, s)


def modal_resolvent(
    basis: ModalBasis, coef: dict[str, NDArray[np.complex128]], rhs: NDArray[np.float64], omega: NDArray[np.float64]
) -> NDArray[np.complex128]:
    """``Z'(omega)^-1 rhs`` in modal coordinates by Woodbury's identity (general complex path).

    Parameters
    ----------
    basis : ModalBasis
    coef : dict
        Summed coefficients ``c_M, c_K, c_C`` (n_batch, n_freq) (:func:`~bayespelvis.frf.stiffness.term_coefficients`).
    rhs : (n_batch, n_dof, k) ndarray
        Right-hand sides in modal coordinates.
    omega : (n_freq,) ndarray, rad/s
        The lines (modal damping's ``j omega S`` joins ``D``).

    Returns
    -------
    (n_batch, n_freq, n_dof, k) complex ndarray
    """
    dd = 1.0 / modal_diagonal(basis.lam, coef["K"], coef["M"], basis.s, omega)  # (B, F, n)
    wt = coef["C"][:, :, None] * basis.w[:, None, :]  # (B, F, r)
    u = basis.u
    a = _capacitance(u, np.swapaxes(dd, 1, 2), np.swapaxes(wt, 1, 2))
    dr = dd[..., None] * rhs[:, None]  # (B, F, n, k)
    z = np.linalg.solve(a, u[:, None] @ dr)  # (B, F, r, k)
    return dr - dd[..., None] * (np.swapaxes(u, -1, -2)[:, None] @ (wt[..., None] * z))


def _capacitance(
    u: NDArray[np.float64],
    dd: NDArray[np.float64] | NDArray[np.complex128],
    wt: NDArray[np.generic],
    imaginary: bool = False,
) -> NDArray[np.complex128]:
    """Woodbury's capacitance matrix ``I + U D^-1 U^T Wt`` on every line.

    Parameters
    ----------
    u : (n_batch, n_rank, n_dof) ndarray
        ``U = F Phi``.
    dd : (n_batch, n_dof, n_freq) ndarray, real or complex
        ``D^-1``.
    wt : (n_batch, n_rank, n_freq) ndarray
        ``Wt = c_C W``; with ``imaginary``, the real ``Wt / j`` (and ``dd`` real: the
        product ``U D^-1 U^T`` then stays in real arithmetic, ``r^2 n`` real flops per line).
    imaginary : bool

    Returns
    -------
    (n_batch, n_freq, n_rank, n_rank) complex ndarray
    """
    nb, r, n = u.shape
    uu = (u[:, :, None, :] * u[:, None, :, :]).reshape(nb, r * r, n)  # rows (i, j): U_in U_jn
    g = (np.swapaxes(dd, 1, 2) @ np.swapaxes(uu, 1, 2)).reshape(nb, -1, r, r)  # U D^-1 U^T per line
    wl = np.swapaxes(wt, 1, 2)[:, :, None, :]
    if imaginary:
        a = np.empty(g.shape, dtype=complex)
        np.multiply(g, wl, out=a.imag)
        a.real[...] = _eye(r)
        return a
    a = g * wl
    a[..., np.arange(r), np.arange(r)] += 1.0
    return np.asarray(a, dtype=complex)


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


@dataclass(frozen=True)
class ModalFactors:
    """Woodbury factors of one parameter vector on an evaluator's grid (shared by FRFs and derivatives).

    Attributes
    ----------
    lam : (n_dof,) ndarray, rad^2/s^2
        Undamped eigenvalues ``omega_i^2``.
    phi : (n_dof, n_dof) ndarray
        Mass-normalised modes.
    u : (n_rank, n_dof) ndarray
        ``U = F Phi``.
    tq : (n_sel, n_dof) ndarray
        Selected outputs in modal coordinates ``T Phi``.
    coef : tuple of three (n_freq,) ndarrays
        ``c_K``, ``c_M`` (real on the fast path, else complex) and ``c_C`` (complex).
    e : (n_dof, n_freq) ndarray, real or complex
        ``D^-1``, ``D = c_K Lambda + c_M I``.
    wt : (n_rank, n_freq) complex ndarray
        ``Wt = c_C W``.
    wainv : (n_freq, n_rank, n_rank) complex ndarray
        ``Wt (I + U D^-1 U^T Wt)^-1`` (the inverse capacitance matrix, rows scaled by ``Wt``).
    xq : (n_dof, n_freq) complex ndarray
        Modal response ``x' = Z'^-1 Phi^T b``; the structural FRFs are ``tq @ xq``.
    """

    lam: NDArray[np.float64]
    phi: NDArray[np.float64]
    u: NDArray[np.float64]
    tq: NDArray[np.float64]
    coef: tuple[NDArray[Any], NDArray[Any], NDArray[np.complex128]]
    e: NDArray[Any]
    wt: NDArray[np.complex128]
    wainv: NDArray[np.complex128]
    xq: NDArray[np.complex128]


def _rv(a: NDArray[np.complex128]) -> NDArray[np.float64]:
    """The ``float64`` view (real and imaginary parts interleaved) of a C-contiguous complex array."""
    return a.view(np.float64)


def _cv(a: NDArray[np.float64]) -> NDArray[np.complex128]:
    """The complex view of a C-contiguous ``float64`` array of interleaved parts (the inverse of :func:`_rv`)."""
    return a.view(np.complex128)


def _unsafe_lines(
    lam: NDArray[np.float64], ck: NDArray[Any], cm: NDArray[Any], dd: NDArray[Any], rank: int
) -> NDArray[np.bool_]:
    """Per vector and line (n_batch, n_freq): whether the line has ``|D| <= margin (max|c_K| max|lambda| + max|c_M|)``.

    With a low-rank damping part (``rank`` > 0) the margin is :data:`WOODBURY_MARGIN`: ``D`` then
    has fewer than ~7 correct digits (the absolute error of ``D``, from the eigenvalues and the
    sum, scales with ``lambda_max``, not with the mode's own ``lambda``), and the Woodbury step,
    which subtracts the dashpots' correction from ``D^-1``, loses them. Without one (``rank`` 0:
    damping only in the coefficients, e.g. a loss factor) there is no cancellation and the
    route is ``Phi D^-1 Phi^T b``: the margin is :data:`DIAGONAL_MARGIN` (a line on an undamped
    natural frequency). A finite-element model's ``lambda_max`` is 1e7-1e11 times its first
    flexible ``lambda``, and the Woodbury margin would send every line of every vector to the
    direct solve (50 times slower); the modal route's error there is measured in
    ``tests/frf/test_modal_route.py`` (the free-free beam: 3.6e-7 of the peak on 20-1000 Hz,
    5.5e-6 at 1 Hz beside its 0.5 Hz suspension modes; the direct solve 2.8e-9, 4.5e-8).
    ``lam`` (B, n), ``ck, cm`` (B, F), ``dd = D^-1`` (B, n, F); :func:`_unsafe` per vector.
    """
    margin = WOODBURY_MARGIN if rank > 0 else DIAGONAL_MARGIN
    scale = np.abs(ck).max(axis=-1) * np.abs(lam).max(axis=-1) + np.abs(cm).max(axis=-1)
    worst = np.abs(dd).max(axis=1)  # a line with D exactly 0 has dd nan (0j reciprocal) or inf: unsafe as well
    return np.asarray(~np.isfinite(worst) | (worst * (margin * scale)[:, None] >= 1.0))


def _unsafe(
    lam: NDArray[np.float64], ck: NDArray[Any], cm: NDArray[Any], dd: NDArray[Any], rank: int
) -> NDArray[np.bool_]:
    """Per vector (n_batch,): whether some line is unsafe (:func:`_unsafe_lines`)."""
    return np.asarray(_unsafe_lines(lam, ck, cm, dd, rank).any(axis=1))


class ModalEvaluator:
    """Receptances of one model on one frequency grid for many parameter vectors.

    Everything that does not depend on the parameters is computed once (see the
    module docstring); a call costs one 18 x 18 ``eigh`` and ``n_freq`` 8 x 8
    complex solves per parameter vector. :meth:`factorize` exposes the Woodbury
    factors of one vector for the derivatives (:class:`~bayespelvis.frf.derivatives.ModalJacobian`).

    Parameters
    ----------
    model : PelvisModel
        A model with only ``M``, ``K`` and a factored ``C`` (:func:`modal_applicable`).
    omega : (n_freq,) array_like, rad/s
    outputs : sequence of int, optional
        Rows of the model's outputs to return, in that order (default: all).
        The model's output laws (:mod:`bayespelvis.model.outputs`) are applied.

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
        Whether the real-arithmetic path applies (affine terms, real ``c_K, c_M``,
        imaginary ``c_C``; any symmetric ``M``).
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
        self._laws = bool(model.output_laws)
        self._kern = kern
        self._rank = kern.rank
        #: the rank of the damping's low-rank part for :func:`_unsafe`: 0 when ``C`` is exactly zero (no parameter
        #: scales its factors, or they are zero: a beam's placeholder ``viscous`` term)
        self._guard_rank = kern.rank if np.size(kern.c_weights) and np.any(kern.factors) else 0
        self._margin = WOODBURY_MARGIN if self._guard_rank > 0 else DIAGONAL_MARGIN
        self._stacked = np.vstack([kern.factors, model.output_map[rows], model.input_vector[None, :]])
        plan = _affine_coefficients(model, w)
        fast = (
            plan is not None
            and model.modal_damping is None  # modal damping: D is complex, the general path
            and set(plan) == {"M", "K", "C"}
            and all(not np.any(plan[x].base.imag) and not np.any(plan[x].slope.imag) for x in ("K", "M"))
            and not np.any(plan["C"].base.real)
            and not np.any(plan["C"].slope.real)
        )
        self.fast = bool(fast)
        law = np.zeros(0, dtype=np.intp)
        if plan is not None and fast:
            # c_K, c_M and c_C / j stacked: (3, F) = base + theta[law] @ slope, one product per call
            parts = (plan["K"], plan["M"], plan["C"])
            law = np.array(sorted({int(i) for a in parts for i in a.index}), dtype=np.intp)
            slope = np.zeros((law.size, 3, w.size))
            for row, (a, take) in enumerate(zip(parts, (np.real, np.real, np.imag), strict=True)):
                for i, sl in zip(a.index, a.slope, strict=True):
                    slope[int(np.searchsorted(law, i)), row] = take(sl)
            self._coef_base = np.stack([parts[0].base.real, parts[1].base.real, parts[2].base.imag])
            self._coef_base.setflags(write=False)
            self._coef_law = law
            self._coef_slope = slope.reshape(law.size, 3 * w.size)
            # |c_M| bound of the guard, constant when no law parameter enters M (the paper: c_M = -omega^2)
            self._cm_absmax = None if np.any(slope[:, 1]) else float(np.abs(self._coef_base[1]).max())
        # one gather of the parameters a call needs: stiffnesses, masses, dashpots, laws (fast path)
        parts_idx = (kern.k_index, kern.m_index, kern.c_index, law)
        self._gather = np.concatenate(parts_idx).astype(np.intp)
        ends = np.cumsum([0, *(x.size for x in parts_idx)])
        self._slices = tuple(slice(int(a), int(b)) for a, b in itertools.pairwise(ends))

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
        plan = self._plan()
        if plan is not None:
            h = self._compiled(plan, t)
        else:
            h = self._fast_chunked(t) if self.fast else self._general(t)
        if self._laws:
            h = apply_output_laws(self.model, t, self.omega, h, cast(Sequence[int], self.outputs))
        return h if theta.ndim == 2 else h[0]

    def sum_of_squares(
        self, theta: NDArray[np.float64], observed: NDArray[np.complex128], weights: tuple[float, float]
    ) -> NDArray[np.float64] | None:
        """``sum w_re Re(r)^2 + w_im Im(r)^2`` of ``r = H(theta) - observed`` on the compiled kernel; None without it.

        The residuals are never stored (the Gaussian likelihoods' hot path).

        Parameters
        ----------
        theta : (n_param,) or (n_batch, n_param) ndarray
            Validated full parameter vector(s), SI units.
        observed : (n_outputs, n_freq) complex ndarray, m/N
            Data on the evaluator's outputs and grid.
        weights : (float, float)
            ``(w_re, w_im)``.

        Returns
        -------
        () or (n_batch,) ndarray, (m/N)^2, or None
            None when the fast path does not run compiled (the caller computes the residuals).
        """
        plan = self._plan()
        if plan is None:
            return None
        t = theta if theta.ndim == 2 else theta[None, :]
        factor = None
        if self._laws:
            f = output_factor(self.model, t, self.omega, cast(Sequence[int], self.outputs))
            if f is not None:  # (B or 1, n_sel or 1, F) in full: a gain law broadcasts along the lines
                f = f if f.ndim == 3 else f[None]
                factor = np.ascontiguousarray(np.broadcast_to(f, (*f.shape[:2], self.omega.size)))
        ss, status = plan.sums(t, observed, weights, factor)
        if status.any():  # the reference path for the vectors the kernel declined
            bad = status != 0
            r = self(t[bad]) - observed
            ss[bad] = weights[0] * np.sum(r.real**2, axis=(1, 2)) + weights[1] * np.sum(r.imag**2, axis=(1, 2))
        return ss if theta.ndim == 2 else ss[0]

    # ------------------------------------------------------------------ compiled kernel
    def _plan(self) -> FastPlan | None:
        """The compiled kernel's constants of the fast path (built on first use); None on the NumPy backend."""
        if not self.fast or kernel_backend() != "numba":
            return None
        plan = self.__dict__.get("_fast_plan")
        if plan is None:
            plan = self._fast_plan = FastPlan(self)
        return cast(FastPlan, plan)

    def _factorize_compiled(self, plan: FastPlan, theta: NDArray[np.float64]) -> ModalFactors | None:
        """:meth:`factorize` by the kernel (``Wt A^-1 = j S B^-1 S``); None where it declines the vector."""
        got = plan.factors(theta)
        if got is None:
            return None
        lam, phi, rq, coef, e, wainv, xq = got
        r = self._rank
        cc = 1j * coef[2]
        wt = (theta[self._kern.c_index] @ self._kern.c_weights)[:, None] * cc[None, :]
        return ModalFactors(lam, phi, rq[:r], rq[r:-1], (coef[0], coef[1], cc), e, wt, wainv, xq)

    def _compiled(self, plan: FastPlan, t: NDArray[np.float64]) -> NDArray[np.complex128]:
        """Structural FRFs (B, n_sel, F) by the kernel; the vectors it declines by :meth:`_fast_chunked`."""
        h, status = plan.frf(t)
        if status.any():
            bad = status != 0
            h[bad] = self._fast_chunked(t[bad])
        return h

    # ------------------------------------------------------------------ shared steps
    def _basis(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """``lam`` (B, n), ``Phi`` (B, n, n), ``U`` (B, r, n), ``T Phi`` (B, n_sel, n), ``Phi^T b`` (B, n),
        dashpot weights ``w`` (B, r) and the law parameters of the fast path (B, n_law)."""
        kern, r = self._kern, self._rank
        tt = t[:, self._gather]
        tk, tm, tc, tl = (tt[:, sl] for sl in self._slices)
        lam, phi = _eigenbasis(kern, tk, tm)
        rq = self._stacked @ phi  # (B, r + n_sel + 1, n)
        return lam, phi, rq[:, :r], rq[:, r:-1], rq[:, -1], tc @ kern.c_weights, tl

    def _fast_coefficients(self, tl: NDArray[np.float64]) -> NDArray[np.float64]:
        """``c_K``, ``c_M`` and ``c_C / j`` on the fast path, (B, 3, F) real; (1, 3, F) read-only without laws."""
        if not tl.size:
            return self._coef_base[None]  # broadcasts against the batch (np.broadcast_to costs ~3 us)
        return (self._coef_base.reshape(-1) + tl @ self._coef_slope).reshape(tl.shape[0], 3, -1)

    def factorize(self, theta: NDArray[np.float64]) -> ModalFactors | None:
        """The Woodbury factors of one validated full parameter vector (n_param,); None where they are unsafe.

        None when a line falls close to an undamped natural frequency (:func:`_unsafe`):
        the caller then solves directly. Structural FRFs (no output laws) are
        ``f.tq @ f.xq``. Cost: the basis of :meth:`__call__` plus ``n_freq`` 8 x 8
        complex inverses (``~ 8/3 r^3`` complex flops per line). Compiled on the fast path
        when the kernel runs (:meth:`_factorize_compiled`).
        """
        plan = self._plan()
        if plan is not None:
            f = self._factorize_compiled(plan, theta)
            if f is not None:
                return f
        lam, phi, u, tq, bq, wv, tl = (x[0] for x in self._basis(theta[None, :]))
        if self.fast:
            ck, cm, cci = self._fast_coefficients(tl[None])[0]
            cc: NDArray[np.complex128] = 1j * cci
        else:
            coef = term_coefficients(self.model, theta, self.omega)
            zero = np.zeros(self.omega.size, dtype=complex)
            ck, cm, cc = (np.broadcast_to(coef.get(x, zero), self.omega.shape) for x in ("K", "M", "C"))
        s_md = None
        if self.model.modal_damping is not None:
            s_md = damping_diagonal(damping_ratios(self.model, theta[None]), lam[None])
        e = np.reciprocal(modal_diagonal(lam[None], ck[None], cm[None], s_md, self.omega)[0].T)  # D^-1, (n, F)
        if _unsafe(lam[None], ck[None], cm[None], e[None], self._guard_rank)[0]:
            return None
        wt = wv[:, None] * cc[None, :]  # (r, F)
        if self.fast:
            a = _capacitance(u[None], e[None], (wv[:, None] * cci[None, :])[None], imaginary=True)[0]
        else:
            a = _capacitance(u[None], e[None], wt[None])[0]
        wainv = np.linalg.inv(a) * wt.T[:, :, None]  # Wt (I + U D^-1 U^T Wt)^-1, (F, r, r)
        eb = e * bq[:, None]  # D^-1 Phi^T b, (n, F)
        y = np.einsum("fij,jf->if", wainv, u @ eb)  # Wt (I + U D^-1 U^T Wt)^-1 U D^-1 Phi^T b, (r, F)
        xq = eb - e * _cv(np.ascontiguousarray(u.T) @ _rv(np.ascontiguousarray(y)))
        return ModalFactors(lam, phi, u, tq, (ck, cm, cc), e, wt, wainv, xq)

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
        nb, nf, r = t.shape[0], self.omega.size, self._rank
        lam, _phi, u, tq, bq, wv, tl = self._basis(t)
        coef = self._fast_coefficients(tl)
        ck, cm, cc = coef[:, 0], coef[:, 1], coef[:, 2]  # c_K, c_M (real), c_C = j cc
        wti = wv[:, :, None] * cc[:, None, :]  # Wt = j wti, (B, r, F)
        d = lam[:, :, None] * ck[:, None, :]
        d += cm[:, None, :]  # D, (B, n, F)
        with np.errstate(divide="ignore"):  # a line exactly on a natural frequency: inf, caught by the guard below
            dd = np.reciprocal(d, out=d)
        if guard:
            # one scalar test for the block (a line with |D| <= margin somewhere?), then per vector
            cm_max = self._cm_absmax if self._cm_absmax is not None else float(np.abs(cm).max())
            lam_max = max(float(lam[:, -1].max()), -float(lam[:, 0].min()))
            scale = float(np.abs(ck).max()) * lam_max + cm_max
            if max(float(dd.max()), -float(dd.min())) * self._margin * scale >= 1.0:
                return self._guarded(t, _unsafe(lam, ck, cm, dd, self._guard_rank))
        a = _capacitance(u, dd, wti, imaginary=True)  # I + U D^-1 U^T Wt, (B, F, r, r)
        y = (u * bq[:, None, :]) @ dd  # U D^-1 Phi^T b, (B, r, F), real
        z = np.linalg.solve(a, np.swapaxes(y, 1, 2)[..., None])[..., 0]  # (B, F, r)
        v = np.multiply(np.swapaxes(z, 1, 2), -1j * wti, out=np.empty((nb, r, nf), dtype=complex))  # -Wt z
        x = _cv(np.swapaxes(u, 1, 2) @ _rv(v))  # -U^T Wt z, (B, n, F)
        x.real += bq[:, :, None]
        x *= dd  # x' = D^-1 (Phi^T b - U^T Wt z)
        return _cv(tq @ _rv(x))  # (B, n_sel, F)

    def _guarded(self, t: NDArray[np.float64], bad: NDArray[np.bool_]) -> NDArray[np.complex128]:
        """The fast path for the safe vectors, a direct solve for those whose lines hit a natural frequency."""
        out = np.empty((t.shape[0], self.outputs.size, self.omega.size), dtype=complex)
        if np.any(~bad):
            out[~bad] = self._fast(t[~bad], guard=False)
        for i in np.flatnonzero(bad):
            out[i] = self._direct(t[i])
        return out

    def _direct(self, t: NDArray[np.float64], lines: NDArray[np.intp] | None = None) -> NDArray[np.complex128]:
        """Structural FRFs of one vector by a direct solve per line, (n_sel, F), or (n_sel, len(lines))."""
        z = dynamic_stiffness(self.model, t, self.omega if lines is None else self.omega[lines])
        x = np.linalg.solve(z, np.broadcast_to(self.model.input_vector.astype(complex), z.shape[:-1])[..., None])
        return np.asarray(self.model.output_map[self.outputs] @ x[..., 0].T)

    def _general(self, t: NDArray[np.float64]) -> NDArray[np.complex128]:
        """Any frequency laws: complex coefficients from the terms at every call; guarded as the fast path.

        Without low-rank damping the unsafe lines alone are solved directly (a fine grid through a finite-element
        model's suspension modes has a few); with it, a vector with an unsafe line is solved directly on every line.
        """
        basis = modal_basis(self.model, t)
        coef = term_coefficients(self.model, t, self.omega)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            dd = np.swapaxes(np.reciprocal(modal_diagonal(basis.lam, coef["K"], coef["M"], basis.s, self.omega)), 1, 2)
            bad = _unsafe_lines(basis.lam, coef["K"], coef["M"], dd, self._guard_rank)
            if self._guard_rank > 0 and bad.any():
                bad[bad.any(axis=1)] = True
            try:
                x = modal_resolvent(basis, coef, basis.bq[:, :, None], self.omega)[..., 0]  # (B, F, n)
            except np.linalg.LinAlgError:  # a singular capacitance on some line: every line of every vector
                x, bad = np.zeros((t.shape[0], self.omega.size, self.model.n_dof), dtype=complex), np.ones_like(bad)
        h = np.asarray(basis.tq[:, self.outputs] @ np.swapaxes(x, -1, -2))  # (B, n_sel, F)
        for i in np.flatnonzero(bad.any(axis=1)):
            lines = np.flatnonzero(bad[i])
            h[i][:, lines] = self._direct(t[i], lines)
        return h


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
