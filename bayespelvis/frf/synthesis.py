"""FRFs of Eq. 1: ``H(omega) = T Z(omega)^-1 b``, 28 receptances for a unit drive force.

Three exact routes, all taking a full parameter vector (n_param,) or a batch
(n_batch, n_param) and angular frequencies ``omega`` (n_freq,) in rad/s:

* :func:`frf_direct` -- the reference: build ``Z(omega)`` from the model's terms
  and solve at every frequency (18 x 18 complex LU per line);
* :func:`frf_modal` -- the fast path for few lines: in the undamped modal basis
  of ``(K, M)`` the terms on ``K`` and ``M`` are diagonal and ``C`` has rank 8
  (8 dashpots), so Woodbury's identity leaves one 8 x 8 complex solve per line;
  valid for any frequency laws on ``M``, ``K``, ``C``;
* :func:`frf_poles` -- the fast path for many lines: the 36 exact poles and
  residues of the constant complex quadratic (``bayespelvis.modal.exact``),
  ``H = sum_k R_k / (j omega - lambda_k)``; valid when every term is polynomial in ``s``.

:func:`frf` picks the fastest applicable route.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import DataError, ModelError, ParameterError
from bayespelvis.modal.exact import exact_poles
from bayespelvis.model.assembly import PelvisModel

__all__ = [
    "FRF_METHODS",
    "ModalBasis",
    "dynamic_stiffness",
    "frf",
    "frf_direct",
    "frf_modal",
    "frf_poles",
    "modal_applicable",
    "modal_basis",
    "modal_resolvent",
    "term_coefficients",
]

#: Names accepted by ``method``.
FRF_METHODS = ("auto", "direct", "modal", "poles")
# Above this many lines the pole-residue route is faster than the modal one (measured, see benchmarks).
_POLES_ABOVE = 600
_CHUNK = 2048
# Lines per block of the pole-residue sum (fits the cache; measured fastest on 11001 lines).
_POLE_CHUNK = 1024


def _check_omega(omega: ArrayLike) -> NDArray[np.float64]:
    w = np.asarray(omega, dtype=float)
    if w.ndim != 1 or w.size == 0:
        raise DataError(f"omega must be a non-empty 1-d array of rad/s, got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise DataError("omega must be finite")
    if np.any(w < 0):
        raise DataError(f"omega must be >= 0 rad/s, got {w.min()}")
    return w


def term_coefficients(
    model: PelvisModel, theta: NDArray[np.float64], omega: NDArray[np.float64]
) -> dict[str, NDArray[np.complex128]]:
    """Summed coefficient of each matrix: ``Z = sum_A c_A(omega) A``.

    Returns
    -------
    dict of str to (n_freq,) or (n_batch, n_freq) complex ndarray
    """
    law = model.law_values(theta)
    out: dict[str, NDArray[np.complex128]] = {}
    for term in model.terms:
        c = term.coefficient(omega, law)
        out[term.matrix] = out[term.matrix] + c if term.matrix in out else c
    if theta.ndim == 2:
        out = {k: np.broadcast_to(v, (theta.shape[0], omega.size)) for k, v in out.items()}
    return out


def dynamic_stiffness(model: PelvisModel, theta: ArrayLike, omega: ArrayLike) -> NDArray[np.complex128]:
    """``Z(omega)`` of Eq. 1, (n_freq, 18, 18) or (n_batch, n_freq, 18, 18), N/m."""
    t = model.parameters.check(theta)
    w = _check_omega(omega)
    coef = term_coefficients(model, t, w)
    z: NDArray[np.complex128] | None = None
    for name, c in coef.items():
        a = model.matrix(name, t)
        part = c[..., None, None] * a[..., None, :, :]
        z = part if z is None else z + part
    assert z is not None
    return z


def frf_direct(model: PelvisModel, theta: ArrayLike, omega: ArrayLike, refine: bool = False) -> NDArray[np.complex128]:
    """Receptances by a direct solve of ``Z(omega) x = b`` at every line (the reference).

    Parameters
    ----------
    model : PelvisModel
    theta : (n_param,) or (n_batch, n_param) array_like
        Full parameter vector(s), SI units.
    omega : (n_freq,) array_like, rad/s
    refine : bool
        One step of iterative refinement with the residual ``b - Z x`` accumulated
        in ``longdouble`` (twice the cost; relative accuracy ~1e-15 instead of
        ~1e-12 near sharp resonances). For finite-difference checks.

    Returns
    -------
    (n_out, n_freq) or (n_batch, n_out, n_freq) complex ndarray, m/N
    """
    t = model.parameters.check(theta)
    w = _check_omega(omega)
    tb = np.atleast_2d(t)
    out = np.empty((tb.shape[0], model.n_out, w.size), dtype=complex)
    b = model.input_vector.astype(complex)
    for i0 in range(0, w.size, _CHUNK):
        sl = slice(i0, i0 + _CHUNK)
        z = dynamic_stiffness(model, tb, w[sl])
        rhs = np.broadcast_to(b[:, None], (*z.shape[:-1], 1))
        x = np.linalg.solve(z, rhs)[..., 0]
        if refine:
            zl = z.astype(np.clongdouble)
            r = b.astype(np.clongdouble) - np.einsum("...ij,...j->...i", zl, x.astype(np.clongdouble))
            x = x + np.linalg.solve(z, r.astype(complex)[..., None])[..., 0]
        out[:, :, sl] = np.einsum("oj,bfj->bof", model.output_map, x)
    return out if t.ndim == 2 else out[0]


def modal_applicable(model: PelvisModel) -> bool:
    """Whether :func:`frf_modal` applies: only ``M``, ``K`` and a factored ``C``."""
    ok = model.cache.get("modal_applicable")
    if ok is None:
        names = {m.name for m in model.matrices}
        ok = names == {"M", "K", "C"} and model.matrix_spec("C").factors is not None
        model.cache["modal_applicable"] = ok
    return bool(ok)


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


@dataclass(frozen=True)
class _ModalKernel:
    """Constants of the modal route for one model (cached on the model)."""

    m_index: NDArray[np.intp]
    k_index: NDArray[np.intp]
    c_index: NDArray[np.intp]
    m_diag_basis: NDArray[np.float64] | None  # (n_m, n) when M is diagonal
    m_flat: NDArray[np.float64]  # (n_m, n*n)
    k_flat: NDArray[np.float64]  # (n_k, n*n)
    c_weights: NDArray[np.float64]  # (n_c, r)
    stacked: NDArray[np.float64]  # (r + n_out + 1, n): dashpots, outputs, input
    rank: int


def _kernel(model: PelvisModel) -> _ModalKernel:
    kern = model.cache.get("modal")
    if isinstance(kern, _ModalKernel):
        return kern
    ms, ks, cs = model.matrix_spec("M"), model.matrix_spec("K"), model.matrix_spec("C")
    assert cs.factors is not None and cs.weights is not None
    n = model.n_dof
    kern = _ModalKernel(
        m_index=model.matrix_index("M"),
        k_index=model.matrix_index("K"),
        c_index=model.matrix_index("C"),
        m_diag_basis=np.diagonal(ms.basis, axis1=1, axis2=2).copy() if ms.diagonal else None,
        m_flat=ms.basis.reshape(len(ms.parameters), n * n),
        k_flat=ks.basis.reshape(len(ks.parameters), n * n),
        c_weights=cs.weights,
        stacked=np.vstack([cs.factors, model.output_map, model.input_vector[None, :]]),
        rank=cs.factors.shape[0],
    )
    model.cache["modal"] = kern
    return kern


def modal_basis(model: PelvisModel, theta: NDArray[np.float64]) -> ModalBasis:
    """:class:`ModalBasis` of a (validated) batch of parameter vectors (n_batch, n_param)."""
    kern = _kernel(model)
    n = model.n_dof
    k = (theta[:, kern.k_index] @ kern.k_flat).reshape(-1, n, n)
    if kern.m_diag_basis is not None:
        s = 1.0 / np.sqrt(theta[:, kern.m_index] @ kern.m_diag_basis)
        lam, q = np.linalg.eigh(k * (s[:, :, None] * s[:, None, :]))
        p = s[:, :, None] * q
    else:
        m = (theta[:, kern.m_index] @ kern.m_flat).reshape(-1, n, n)
        li = np.linalg.inv(np.linalg.cholesky(m))
        lam, q = np.linalg.eigh(li @ k @ np.swapaxes(li, -1, -2))
        p = np.swapaxes(li, -1, -2) @ q
    r = kern.rank
    rq = kern.stacked @ p
    return ModalBasis(lam, p, rq[:, :r], rq[:, r:-1], rq[:, -1], theta[:, kern.c_index] @ kern.c_weights)


def modal_resolvent(
    basis: ModalBasis, coef: dict[str, NDArray[np.complex128]], rhs: NDArray[np.float64]
) -> NDArray[np.complex128]:
    """``Z'(omega)^-1 rhs`` in modal coordinates by Woodbury's identity.

    With ``Z' = D + U^T Wt U``, ``D = c_K Lambda + c_M I`` (diagonal) and
    ``Wt = c_C diag(w)``: ``Z'^-1 = D^-1 - D^-1 U^T Wt (I + U D^-1 U^T Wt)^-1 U D^-1``
    (no inverse of ``w``, so zero dashpots are allowed).

    Parameters
    ----------
    basis : ModalBasis
    coef : dict
        Summed coefficients ``c_M, c_K, c_C`` (n_batch, n_freq) (:func:`term_coefficients`).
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


def frf_modal(model: PelvisModel, theta: ArrayLike, omega: ArrayLike) -> NDArray[np.complex128]:
    """Receptances by Woodbury's identity in the undamped modal basis (fast for few lines).

    With ``K Phi = M Phi Lambda``, ``Phi^T M Phi = I`` and ``C = F^T W F`` (8
    dashpots), ``Phi^T Z Phi = c_K Lambda + c_M I + c_C U^T W U`` with ``U = F Phi``:
    a diagonal plus a rank-8 term, inverted with one 8 x 8 solve per line
    (:func:`modal_resolvent`). Parameters and returns as :func:`frf_direct`.

    Raises
    ------
    ModelError
        If the model has matrices other than ``M``, ``K``, ``C`` (:func:`modal_applicable`).
    """
    if not modal_applicable(model):
        raise ModelError("frf_modal needs a model with only M, K and a factored C; use method='direct'")
    t = model.parameters.check(theta)
    w = _check_omega(omega)
    tb = np.atleast_2d(t)
    basis = modal_basis(model, tb)
    coef = term_coefficients(model, tb, w)
    # one right-hand side: the Woodbury steps of modal_resolvent without its trailing axis
    dd = 1.0 / (coef["K"][:, :, None] * basis.lam[:, None, :] + coef["M"][:, :, None])  # (B, F, n)
    wt = coef["C"][:, :, None] * basis.w[:, None, :]  # (B, F, r)
    u = basis.u
    r = u.shape[1]
    uu = (u[:, :, None, :] * u[:, None, :, :]).reshape(u.shape[0], r * r, -1)
    a = (dd @ np.swapaxes(uu, -1, -2)).reshape(*dd.shape[:2], r, r) * wt[:, :, None, :]
    a[..., np.arange(r), np.arange(r)] += 1.0
    db = dd * basis.bq[:, None, :]  # (B, F, n)
    z = np.linalg.solve(a, (db @ np.swapaxes(u, -1, -2))[..., None])[..., 0]  # (B, F, r)
    x = db - dd * ((wt * z) @ u)
    h = basis.tq @ np.swapaxes(x, -1, -2)  # (B, n_out, F)
    return h if t.ndim == 2 else h[0]


def frf_poles(model: PelvisModel, theta: ArrayLike, omega: ArrayLike) -> NDArray[np.complex128]:
    """Receptances from the 36 exact poles and residues (fast for many lines).

    ``H(j omega) = sum_k R_k / (j omega - lambda_k)``, exact because Eq. 1 is a
    constant complex quadratic in ``s`` (``bayespelvis.modal.exact``).
    Parameters and returns as :func:`frf_direct`.
    """
    t = model.parameters.check(theta)
    w = _check_omega(omega)
    tb = np.atleast_2d(t)
    out = np.empty((tb.shape[0], w.size, model.n_out), dtype=complex)
    jw = 1j * w
    for i, ti in enumerate(tb):
        ep = exact_poles(model, ti)
        res_t = ep.residues.T.copy()  # (36, n_out)
        for i0 in range(0, w.size, _POLE_CHUNK):
            sl = slice(i0, i0 + _POLE_CHUNK)
            np.matmul(1.0 / (jw[sl, None] - ep.poles), res_t, out=out[i, sl])
    out = np.swapaxes(out, -1, -2)
    return out if t.ndim == 2 else out[0]


def frf(model: PelvisModel, theta: ArrayLike, omega: ArrayLike, method: str = "auto") -> NDArray[np.complex128]:
    """28 receptances of Eq. 1 for one parameter vector or a batch.

    Parameters
    ----------
    model : PelvisModel
    theta : (n_param,) or (n_batch, n_param) array_like
        Full parameter vector(s), SI units.
    omega : (n_freq,) array_like, rad/s
    method : {"auto", "direct", "modal", "poles"}
        ``"auto"``: modal (Woodbury) for up to 600 lines, poles above, direct
        when neither applies.

    Returns
    -------
    (n_out, n_freq) or (n_batch, n_out, n_freq) complex ndarray, m/N
    """
    if method not in FRF_METHODS:
        raise ParameterError(f"method {method!r} must be one of {FRF_METHODS}")
    if method == "auto":
        n = np.size(omega)
        if n > _POLES_ABOVE and model.polynomial:
            method = "poles"
        elif modal_applicable(model):
            method = "modal"
        else:
            method = "direct"
    if method == "modal":
        return frf_modal(model, theta, omega)
    if method == "poles":
        return frf_poles(model, theta, omega)
    return frf_direct(model, theta, omega)
