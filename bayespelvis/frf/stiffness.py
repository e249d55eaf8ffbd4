"""The dynamic stiffness of Eq. 1 from the model's named terms, and the frequency-axis check.

``Z(omega) = sum_t c_t(omega) A_t``: each term scales one assembled matrix by its
frequency law (``bayespelvis.model.terms``). Shared by the three FRF routes
(``bayespelvis.frf.synthesis``, ``bayespelvis.frf.modal_route``) and the derivatives.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import DataError
from bayespelvis.frf.modal_damping import damping_matrix
from bayespelvis.model.assembly import PelvisModel

__all__ = ["check_omega", "dynamic_stiffness", "term_coefficients"]


def check_omega(omega: ArrayLike) -> NDArray[np.float64]:
    """Validate angular frequencies: a non-empty 1-d array of finite values >= 0 rad/s.

    Raises
    ------
    DataError
        Naming the shape, or the first bad value.
    """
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

    Parameters
    ----------
    model : PelvisModel
    theta : (n_param,) or (n_batch, n_param) ndarray
        Validated full parameter vector(s).
    omega : (n_freq,) ndarray, rad/s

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
    """``Z(omega)`` of Eq. 1, (n_freq, 18, 18) or (n_batch, n_freq, 18, 18), N/m.

    With modal damping, ``j omega C_m`` is added (:mod:`bayespelvis.frf.modal_damping`).
    """
    t = model.parameters.check(theta)
    w = check_omega(omega)
    coef = term_coefficients(model, t, w)
    z: NDArray[np.complex128] | None = None
    for name, c in coef.items():
        a = model.matrix(name, t)
        part = c[..., None, None] * a[..., None, :, :]
        z = part if z is None else z + part
    if z is None:  # pragma: no cover - PelvisModel always has the inertia term
        raise DataError("the model has no terms")
    if model.modal_damping is not None:
        z = z + (1j * w)[:, None, None] * damping_matrix(model, t)[..., None, :, :]
    return z
