"""Mode correlation: the Modal Assurance Criterion and mode pairing.

``MAC(a, b) = |a^H b|^2 / ((a^H a)(b^H b))`` for complex shapes (1 for
collinear, 0 for orthogonal). Pairing two mode sets minimises, by the Hungarian
algorithm, the sum of ``(1 - MAC) + |lambda_a - lambda_b| / |lambda_a|`` so
that neither a close frequency (modes 9/10, 15/16 of the pelvis lie a few Hz
apart) nor a similar shape alone decides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from bayespelvis.errors import DataError

__all__ = ["ModePairing", "mac", "mac_matrix", "normalize_shapes", "pair_modes"]


def mac_matrix(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """MAC between the columns of two shape matrices.

    Parameters
    ----------
    a : (n_dof, n_a) array_like
    b : (n_dof, n_b) array_like

    Returns
    -------
    (n_a, n_b) ndarray
    """
    x = np.asarray(a)
    y = np.asarray(b)
    if x.ndim == 1:
        x = x[:, None]
    if y.ndim == 1:
        y = y[:, None]
    if x.shape[0] != y.shape[0]:
        raise DataError(f"shapes have {x.shape[0]} and {y.shape[0]} dofs")
    num = np.abs(x.conj().T @ y) ** 2
    den = np.outer(np.sum(np.abs(x) ** 2, axis=0), np.sum(np.abs(y) ** 2, axis=0))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(den > 0, num / den, 0.0)
    return np.asarray(out, dtype=float)


def mac(a: ArrayLike, b: ArrayLike) -> float:
    """MAC of two shape vectors."""
    return float(mac_matrix(a, b)[0, 0])


def normalize_shapes(shapes: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """Scale each column so that its largest-modulus entry is exactly 1 (real)."""
    idx = np.argmax(np.abs(shapes), axis=0)
    pivot = shapes[idx, np.arange(shapes.shape[1])]
    return shapes / pivot[None, :]


@dataclass(frozen=True)
class ModePairing:
    """Pairing of mode set A to mode set B.

    Attributes
    ----------
    index_b : (n_a,) ndarray of int
        Mode of B paired with each mode of A.
    mac : (n_a,) ndarray
        MAC of each pair.
    frequency_difference_hz : (n_a,) ndarray, Hz
        ``f_b - f_a`` with ``f = Im lambda / 2 pi``.
    damping_difference : (n_a,) ndarray
        ``zeta_b - zeta_a`` (fractions, Eq. 15).
    """

    index_b: NDArray[np.intp]
    mac: NDArray[np.float64]
    frequency_difference_hz: NDArray[np.float64]
    damping_difference: NDArray[np.float64]


def pair_modes(poles_a: ArrayLike, shapes_a: ArrayLike, poles_b: ArrayLike, shapes_b: ArrayLike) -> ModePairing:
    """Pair two mode sets by MAC and pole distance (Hungarian algorithm).

    Parameters
    ----------
    poles_a : (n_a,) array_like, complex, rad/s
    shapes_a : (n_dof, n_a) array_like
    poles_b : (n_b,) array_like, complex, rad/s
        ``n_b >= n_a``.
    shapes_b : (n_dof, n_b) array_like
    """
    la = np.asarray(poles_a, dtype=complex)
    lb = np.asarray(poles_b, dtype=complex)
    if lb.size < la.size:
        raise DataError(f"cannot pair {la.size} modes with only {lb.size}")
    m = mac_matrix(shapes_a, shapes_b)
    dist = np.abs(la[:, None] - lb[None, :]) / np.abs(la)[:, None]
    rows, cols = linear_sum_assignment((1.0 - m) + dist)
    idx = cols[np.argsort(rows)]
    zeta = lambda lam: -lam.real / np.abs(lam)  # noqa: E731
    return ModePairing(
        index_b=idx,
        mac=m[np.arange(la.size), idx],
        frequency_difference_hz=(np.abs(lb[idx].imag) - np.abs(la.imag)) / (2 * np.pi),
        damping_difference=zeta(lb[idx]) - zeta(la),
    )
