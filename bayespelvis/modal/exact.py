"""Exact poles and residues of Eq. 1 as a constant-coefficient complex quadratic.

With ``K' = f_k K / (4 omega_max)`` and ``D = f_c omega_max C / 4``, Eq. 1 at
``s = j omega`` is ``Q(s) = M s^2 + (C - j K') s + (K + j D)``: a quadratic
eigenproblem with constant complex coefficients (each term's
:meth:`~bayespelvis.model.terms.Term.polynomial`). Its 36 poles and residues
give the FRF exactly, ``H(j omega) = sum_k R_k / (j omega - lambda_k)``. The
coefficients are complex, so the poles do not come in conjugate pairs: 18 lie
in the upper half-plane (the physical modes, ``omega = Im lambda``) and 18 in
the lower one, some with a positive real part -- the well-known non-causality
of hysteretic damping ``j D`` at negative frequencies.

``Q`` is complex symmetric, so left and right eigenvectors coincide (transpose,
no conjugate) and ``R_k = T phi_k phi_k^T b / (phi_k^T (2 lambda_k M + Q1) phi_k)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ModelError, SpectrumError
from bayespelvis.frf.modal_damping import damping_matrix
from bayespelvis.model.assembly import PelvisModel

__all__ = ["ExactPoles", "exact_poles", "quadratic_coefficients"]


@dataclass(frozen=True)
class ExactPoles:
    """Poles and residues of the constant complex quadratic of Eq. 1.

    Attributes
    ----------
    poles : (2 n_dof,) complex ndarray, rad/s
        All 36 poles; the first ``n_dof`` are the upper-half-plane poles sorted by
        ``Im``, then the lower-half-plane ones sorted by ``-Im`` (mode r's partner).
    shapes : (n_dof, 2 n_dof) complex ndarray
        Right eigenvectors ``phi_k`` (displacement part), normalised so that
        ``phi_k^T (2 lambda_k M + Q1) phi_k = 1``.
    residues : (n_out, 2 n_dof) complex ndarray, m/N/s
        ``R_k = T phi_k (phi_k^T b)``.
    """

    poles: NDArray[np.complex128]
    shapes: NDArray[np.complex128]
    residues: NDArray[np.complex128]

    @property
    def n_modes(self) -> int:
        """Number of physical modes (upper-half-plane poles)."""
        return self.poles.size // 2

    @property
    def upper(self) -> NDArray[np.complex128]:
        """Upper-half-plane poles (n_modes,), sorted by frequency."""
        return self.poles[: self.n_modes]

    @property
    def lower(self) -> NDArray[np.complex128]:
        """Lower-half-plane poles (n_modes,), sorted by ``-Im``."""
        return self.poles[self.n_modes :]

    @property
    def frequency_hz(self) -> NDArray[np.float64]:
        """``Im lambda / 2 pi`` of the upper poles (n_modes,), Hz."""
        return self.upper.imag / (2 * np.pi)

    @property
    def damping_ratio(self) -> NDArray[np.float64]:
        """``-Re lambda / |lambda|`` of the upper poles (n_modes,), Eq. 15."""
        return -self.upper.real / np.abs(self.upper)


def quadratic_coefficients(
    model: PelvisModel, theta: ArrayLike
) -> tuple[NDArray[np.complex128], NDArray[np.complex128], NDArray[np.complex128]]:
    """``(Q0, Q1, Q2)`` with ``Z(omega) = Q0 + Q1 s + Q2 s^2`` at ``s = j omega``.

    Raises
    ------
    ModelError
        If a term is not polynomial in ``s`` (then Eq. 1 has no exact poles).

    Modal damping (:mod:`bayespelvis.frf.modal_damping`) adds its ``C_m`` to ``Q1``.
    """
    t = model.parameters.check(theta)
    law = model.law_scalars(t)
    n = model.n_dof
    q = [np.zeros((n, n), complex) for _ in range(3)]
    cache: dict[str, NDArray[np.float64]] = {}
    for term in model.terms:
        poly = term.polynomial(law)
        if poly is None:
            raise ModelError(f"term {term.name!r} is not polynomial in s; Eq. 1 has no exact poles")
        if term.matrix not in cache:
            cache[term.matrix] = model.matrix(term.matrix, t)
        for k in range(3):
            if poly[k] != 0:
                q[k] += poly[k] * cache[term.matrix]
    if model.modal_damping is not None:  # j omega C_m = s C_m
        q[1] += damping_matrix(model, t)
    return q[0], q[1], q[2]


def _refine(
    q0: NDArray[np.complex128],
    q1: NDArray[np.complex128],
    q2: NDArray[np.complex128],
    lam: NDArray[np.complex128],
    phi: NDArray[np.complex128],
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """One Newton step on ``[Q(lambda) v = 0, c^H v = 1]`` per pole, residual in extended precision.

    The companion eigen-solver's poles carry errors of ~1e-14 |lambda|, which
    near a resonance with damping ratio ~1e-4 (case 1) are 1e-10 of the FRF's
    peak; the step, with ``Q(lambda) v`` accumulated in ``longdouble``, brings
    the pole-residue FRF to the direct solve's accuracy.
    """
    n, k = phi.shape
    c = (phi / np.sum(np.abs(phi) ** 2, axis=0)).conj().T  # (k, n): c_k^H v_k = 1
    lam_l = lam.astype(np.clongdouble)
    ql = (
        q2.astype(np.clongdouble)[None] * (lam_l**2)[:, None, None]
        + q1.astype(np.clongdouble)[None] * lam_l[:, None, None]
        + q0.astype(np.clongdouble)[None]
    )
    res = -np.einsum("kij,jk->ki", ql, phi.astype(np.clongdouble)).astype(complex)
    jac = np.zeros((k, n + 1, n + 1), dtype=complex)
    jac[:, :n, :n] = ql.astype(complex)
    jac[:, :n, n] = ((2 * q2[None] * lam[:, None, None] + q1[None]) @ phi.T[:, :, None])[..., 0]
    jac[:, n, :n] = c
    rhs = np.concatenate([res, np.zeros((k, 1), dtype=complex)], axis=1)
    step = np.linalg.solve(jac, rhs[..., None])[..., 0]
    return lam + step[:, n], phi + step[:, :n].T


def exact_poles(model: PelvisModel, theta: ArrayLike, refine: bool = True) -> ExactPoles:
    """Exact poles and residues of Eq. 1 for one parameter vector.

    Parameters
    ----------
    model : PelvisModel
    theta : (n_param,) array_like
        Full parameter vector, SI units.
    refine : bool
        One Newton step per eigenpair with an extended-precision residual
        (default; about 0.3 ms), see :func:`_refine`.

    Returns
    -------
    ExactPoles
    """
    t = model.parameters.check(theta)
    q0, q1, q2 = quadratic_coefficients(model, t)
    n = model.n_dof
    q2_inv = np.linalg.inv(q2)
    a = np.zeros((2 * n, 2 * n), dtype=complex)
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -q2_inv @ q0
    a[n:, n:] = -q2_inv @ q1
    lam, vec = np.linalg.eig(a)
    phi = vec[:n]
    if refine:
        lam, phi = _refine(q0, q1, q2, lam, phi)
    norm = np.einsum("ik,ik->k", phi, 2.0 * lam * (q2 @ phi) + q1 @ phi)
    phi = phi / np.sqrt(norm)
    up = np.flatnonzero(lam.imag > 0)
    low = np.flatnonzero(lam.imag <= 0)
    if up.size != n:
        raise SpectrumError(f"expected {n} poles in the upper half-plane, found {up.size} (overdamped modes?)")
    order = np.r_[up[np.argsort(lam[up].imag)], low[np.argsort(-lam[low].imag)]]
    lam, phi = lam[order], phi[:, order]
    residues = (model.output_map @ phi) * (model.input_vector @ phi)[None, :]
    return ExactPoles(poles=lam, shapes=phi, residues=residues)
