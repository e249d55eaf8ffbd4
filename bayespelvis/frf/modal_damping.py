"""Modal damping: a damping ratio per undamped mode (:class:`~bayespelvis.model.terms.ModalDamping`).

With the undamped modes of the current parameters, ``K phi_i = omega_i^2 M phi_i``
and ``Phi^T M Phi = I``, modal damping is the viscous matrix

    C_m = M Phi S Phi^T M,   S = diag(s_i),   s_i = 2 zeta_i omega_i,

so that ``Phi^T C_m Phi = S``: in the modal basis it is diagonal, and it enters the
dynamic stiffness as ``j omega C_m``. The modes are those of ``K`` and ``M`` as assembled
(before any frequency law or loss factor of the terms scales ``K``). Modes without a ratio,
and rigid-body modes (``omega_i^2 <= 64 eps max|omega^2|``, the rounding level of the
eigenvalues, whose sign would otherwise switch the mode's damping on and off from one
parameter vector to the next), get ``s_i = 0``.

Derivatives. For a parameter ``p`` with ``G_K = Phi^T (dK/dp) Phi`` and
``G_M = Phi^T (dM/dp) Phi``, the modes change as ``dPhi = Phi A`` with
``A_ij = (G_K - lambda_j G_M)_ij / (lambda_j - lambda_i)`` (``i != j``) and
``A_jj = -G_M,jj / 2`` (distinct eigenvalues; all modes are kept, so the expansion
is exact), and ``d omega_j = (G_K - lambda_j G_M)_jj / (2 omega_j)``. Then

    Phi^T (dC_m/dp) Phi = G_M S + S G_M + A S + S A^T + dS,

whose entries are, on the diagonal, ``G_M,jj s_j + ds_j`` and off it
``G_K,ij a_ij + G_M,ij (s_i + s_j - b_ij)`` with the divided differences
``a_ij = (s_j - s_i) / (lambda_j - lambda_i)`` and ``b_ij = (lambda_j s_j - lambda_i s_i) /
(lambda_j - lambda_i)``. With the mean ratio ``z`` and the difference ``dz = zeta_j - zeta_i``
of the pair, ``a_ij = 2 z / (omega_i + omega_j) + dz (omega_i + omega_j) / (lambda_j - lambda_i)``
and ``b_ij = 2 z (omega_i^2 + omega_i omega_j + omega_j^2) / (omega_i + omega_j) +
dz (omega_i^3 + omega_j^3) / (lambda_j - lambda_i)``: no cancellation when two modes share a
ratio, however close their frequencies; two (nearly) coincident modes with different
ratios are ill-posed physics, and their terms are large.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from bayespelvis.frf._eig import _cholesky_basis
from bayespelvis.model.assembly import PelvisModel

__all__ = [
    "damping_diagonal",
    "damping_matrix",
    "damping_ratios",
    "damping_sensitivity",
    "entry_matrices",
    "ratio_derivatives",
    "undamped_modes",
]


def damping_ratios(model: PelvisModel, theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """Damping ratio of every undamped mode, (n_batch, n_dof); zero for modes without one.

    Parameters
    ----------
    model : PelvisModel
        With :attr:`~bayespelvis.model.assembly.PelvisModel.modal_damping`.
    theta : (n_batch, n_param) ndarray
        Validated full parameter vectors.
    """
    md = model.modal_damping
    zeta = np.zeros((theta.shape[0], model.n_dof))
    if md is None:
        return zeta
    for name, (start, stop) in zip(md.parameters, md.modes, strict=True):
        zeta[:, start:stop] = theta[:, model.parameters.index(name), None]
    return zeta


def ratio_derivatives(model: PelvisModel, names: Sequence[str]) -> NDArray[np.float64]:
    """``d zeta_i / d p`` for each name, (n_names, n_dof): 1 on the modes a ratio parameter damps."""
    out = np.zeros((len(names), model.n_dof))
    md = model.modal_damping
    if md is None:
        return out
    for k, name in enumerate(names):
        for p, (start, stop) in zip(md.parameters, md.modes, strict=True):
            if p == name:
                out[k, start:stop] = 1.0
    return out


def _elastic_omega(lam: NDArray[np.float64]) -> NDArray[np.float64]:
    """``omega_i`` of the elastic modes, 0 for rigid-body modes (module docstring), same shape as ``lam``."""
    floor = 64.0 * np.finfo(float).eps * np.max(np.abs(lam), axis=-1, keepdims=True)
    return np.where(lam > floor, np.sqrt(np.maximum(lam, 0.0)), 0.0)


def damping_diagonal(zeta: NDArray[np.float64], lam: NDArray[np.float64]) -> NDArray[np.float64]:
    """``s_i = 2 zeta_i omega_i`` (rad/s) from the ratios and ``lambda_i = omega_i^2``, same shape."""
    return 2.0 * zeta * _elastic_omega(lam)


def undamped_modes(model: PelvisModel, theta: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eigenvalues (n_batch, n) and mass-normalised modes (n_batch, n, n) of ``(K, M)`` for validated vectors."""
    return _cholesky_basis(model.matrix("K", theta), model.matrix("M", theta))


def entry_matrices(model: PelvisModel, theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """``B_e = M Phi_e diag(2 omega_i) Phi_e^T M`` per modal-damping entry, (n_entries, n, n), at one vector.

    ``C_m = sum_e zeta_e B_e`` at these modes: linear in the ratios (the equation-error start's atoms).
    """
    md = model.modal_damping
    if md is None:
        return np.zeros((0, model.n_dof, model.n_dof))
    lam, phi = (a[0] for a in undamped_modes(model, theta[None]))
    mp = model.matrix("M", theta) @ phi
    out = np.zeros((len(md.parameters), model.n_dof, model.n_dof))
    for e, (start, stop) in enumerate(md.modes):
        two_omega = np.zeros(model.n_dof)
        two_omega[start:stop] = 2.0 * _elastic_omega(lam)[start:stop]
        out[e] = (mp * two_omega) @ mp.T
    return out


def damping_matrix(model: PelvisModel, theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """``C_m = M Phi S Phi^T M`` (N s/m), (n, n) for one vector or (n_batch, n, n); zeros without modal damping.

    Parameters
    ----------
    model : PelvisModel
    theta : (n_param,) or (n_batch, n_param) ndarray
        Validated full parameter vector(s).
    """
    t = np.atleast_2d(theta)
    if model.modal_damping is None:
        c = np.zeros((t.shape[0], model.n_dof, model.n_dof))
    else:
        lam, phi = undamped_modes(model, t)
        s = damping_diagonal(damping_ratios(model, t), lam)
        mp = model.matrix("M", t).reshape(t.shape[0], model.n_dof, model.n_dof) @ phi
        c = (mp * s[:, None, :]) @ np.swapaxes(mp, 1, 2)
    return c if theta.ndim == 2 else c[0]


def damping_sensitivity(
    lam: NDArray[np.float64],
    zeta: NDArray[np.float64],
    gk: NDArray[np.float64],
    gm: NDArray[np.float64],
    dzeta: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``Phi^T (dC_m/dp) Phi`` for several parameters (module docstring), (n_p, n, n).

    Parameters
    ----------
    lam : (n,) ndarray, rad^2/s^2
        Undamped eigenvalues of the vector.
    zeta : (n,) ndarray
        Damping ratio of each mode.
    gk, gm : (n_p, n, n) ndarray
        ``Phi^T (dK/dp) Phi`` and ``Phi^T (dM/dp) Phi``.
    dzeta : (n_p, n) ndarray
        ``d zeta_i / dp``.
    """
    om = _elastic_omega(lam)
    s = 2.0 * zeta * om
    osum = om[:, None] + om[None, :]
    dlam = lam[None, :] - lam[:, None]
    zbar = 0.5 * (zeta[:, None] + zeta[None, :])
    dz = zeta[None, :] - zeta[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        floor = np.finfo(float).eps * max(float(np.abs(lam).max()), 1.0)
        inv_dlam = np.where(dz != 0.0, 1.0 / np.where(np.abs(dlam) > floor, dlam, floor), 0.0)
        a = np.where(osum > 0.0, 2.0 * zbar / osum, 0.0) + dz * osum * inv_dlam
        mean3 = np.where(osum > 0.0, (om[:, None] ** 2 + om[:, None] * om[None, :] + om[None, :] ** 2) / osum, 0.0)
        b = 2.0 * zbar * mean3 + dz * (om[:, None] ** 3 + om[None, :] ** 3) * inv_dlam
        dom = np.where(om > 0.0, 0.5 / om, 0.0)
    diag_k = np.diagonal(gk, axis1=1, axis2=2)
    diag_m = np.diagonal(gm, axis1=1, axis2=2)
    ds = 2.0 * om * dzeta + 2.0 * zeta * (diag_k - lam * diag_m) * dom
    out = gk * a + gm * (s[:, None] + s[None, :] - b)
    idx = np.arange(lam.size)
    out[:, idx, idx] = diag_m * s + ds
    return out
