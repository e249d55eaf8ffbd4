"""FRFs of Eq. 1: ``H(omega) = T Z(omega)^-1 b``, 28 receptances for a unit drive force.

Every route applies the model's output laws after ``T Z^-1 b``
(:func:`bayespelvis.frf.outputs.apply_output_laws`; none in the paper's model).

Three exact routes, all taking a full parameter vector (n_param,) or a batch
(n_batch, n_param) and angular frequencies ``omega`` (n_freq,) in rad/s:

* :func:`frf_direct` -- the reference: build ``Z(omega)`` from the model's terms
  and solve at every frequency (18 x 18 complex LU per line);
* :func:`frf_modal` -- the fast path for few lines: in the undamped modal basis
  of ``(K, M)`` the terms on ``K`` and ``M`` are diagonal and ``C`` has rank 8
  (8 dashpots), so Woodbury's identity leaves one 8 x 8 complex solve per line;
  valid for any frequency laws on ``M``, ``K``, ``C`` (``bayespelvis.frf.modal_route``,
  whose :class:`~bayespelvis.frf.modal_route.ModalEvaluator` precomputes a grid);
* :func:`frf_poles` -- the fast path for many lines: the 36 exact poles and
  residues of the constant complex quadratic (``bayespelvis.modal.exact``),
  ``H = sum_k R_k / (j omega - lambda_k)``; valid when every term is polynomial in ``s``.

:func:`frf` picks the fastest applicable route.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ParameterError
from bayespelvis.frf.modal_route import (
    ModalBasis,
    damping_rank,
    frf_modal,
    modal_applicable,
    modal_basis,
    modal_resolvent,
)
from bayespelvis.frf.outputs import apply_output_laws
from bayespelvis.frf.stiffness import check_omega, dynamic_stiffness, term_coefficients
from bayespelvis.modal.exact import exact_poles
from bayespelvis.model.assembly import PelvisModel

__all__ = [
    "FRF_METHODS",
    "ModalBasis",
    "auto_method",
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
# Most entries of Z held at once by the direct solve (2^23 complex: 128 MiB).
_DIRECT_BLOCK = 2**23
# Lines per block of the pole-residue sum (fits the cache; measured fastest on 11001 lines).
_POLE_CHUNK = 1024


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
    w = check_omega(omega)
    tb = np.atleast_2d(t)
    out = np.empty((tb.shape[0], model.n_out, w.size), dtype=complex)
    b = model.input_vector.astype(complex)
    # blocks of vectors x lines whose Z stack stays within _DIRECT_BLOCK entries (a 122-dof beam: 116 vectors x 600
    # lines would be 15 GiB at once)
    per_line = model.n_dof**2
    nb = max(1, min(tb.shape[0], _DIRECT_BLOCK // (per_line * min(w.size, _CHUNK))))
    nl = max(1, min(_CHUNK, _DIRECT_BLOCK // (per_line * nb)))
    for j0 in range(0, tb.shape[0], nb):
        tj = tb[j0 : j0 + nb]
        for i0 in range(0, w.size, nl):
            sl = slice(i0, i0 + nl)
            z = dynamic_stiffness(model, tj, w[sl])
            rhs = np.broadcast_to(b[:, None], (*z.shape[:-1], 1))
            x = np.linalg.solve(z, rhs)[..., 0]
            if refine:
                zl = z.astype(np.clongdouble)
                r = b.astype(np.clongdouble) - np.einsum("...ij,...j->...i", zl, x.astype(np.clongdouble))
                x = x + np.linalg.solve(z, r.astype(complex)[..., None])[..., 0]
            out[j0 : j0 + nb, :, sl] = np.einsum("oj,bfj->bof", model.output_map, x)
    out = apply_output_laws(model, tb, w, out)
    return out if t.ndim == 2 else out[0]


def frf_poles(model: PelvisModel, theta: ArrayLike, omega: ArrayLike) -> NDArray[np.complex128]:
    """Receptances from the 36 exact poles and residues (fast for many lines).

    ``H(j omega) = sum_k R_k / (j omega - lambda_k)``, exact because Eq. 1 is a
    constant complex quadratic in ``s`` (``bayespelvis.modal.exact``).
    Parameters and returns as :func:`frf_direct`.
    """
    t = model.parameters.check(theta)
    w = check_omega(omega)
    tb = np.atleast_2d(t)
    out = np.empty((tb.shape[0], w.size, model.n_out), dtype=complex)
    jw = 1j * w
    for i, ti in enumerate(tb):
        ep = exact_poles(model, ti)
        res_t = ep.residues.T.copy()  # (36, n_out)
        for i0 in range(0, w.size, _POLE_CHUNK):
            sl = slice(i0, i0 + _POLE_CHUNK)
            np.matmul(1.0 / (jw[sl, None] - ep.poles), res_t, out=out[i, sl])
    out = apply_output_laws(model, tb, w, np.swapaxes(out, -1, -2))
    return out if t.ndim == 2 else out[0]


def auto_method(model: PelvisModel, n_freq: int) -> str:
    """The route :func:`frf` takes with ``method="auto"`` for ``n_freq`` lines.

    ``"poles"`` above 600 lines when every term is polynomial in ``s`` and the
    modal route would solve a low-rank damping part per line (what the poles save;
    a model without one, e.g. a finite-element beam with a loss factor, costs the
    modal route ``n_dof`` per line but the poles a ``2 n_dof`` eigenproblem and its
    refinement per vector: 0.1 s for an 82-dof beam), else ``"modal"`` when it
    applies (:func:`modal_applicable`), else ``"direct"``.
    """
    if n_freq > _POLES_ABOVE and model.polynomial and damping_rank(model) > 0:
        return "poles"
    if modal_applicable(model):
        return "modal"
    return "direct"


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
        method = auto_method(model, int(np.size(omega)))
    if method == "modal":
        return frf_modal(model, theta, omega)
    if method == "poles":
        return frf_poles(model, theta, omega)
    return frf_direct(model, theta, omega)
