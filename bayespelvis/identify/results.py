"""Frozen result objects of the modal estimators.

Poles are in rad/s, ``lambda = -sigma + j omega_d`` in the upper half-plane;
frequencies are damped frequencies ``Im lambda / 2 pi`` (Hz, as Table 3 and
:class:`~bayespelvis.modal.exact.ExactPoles`), damping ratios Eq. 15
``-Re lambda / |lambda|`` as fractions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["STATUS_CODES", "IdentifiedModes", "StabilizationDiagram", "damping_of", "frequency_of"]

#: Stabilization status of a pole relative to the previous order.
STATUS_CODES = {
    "o": "new (no match at the previous order)",
    "f": "frequency stable",
    "d": "frequency and damping stable",
    "v": "frequency and vector stable",
    "s": "stable in frequency, damping and vector",
}


def frequency_of(poles: NDArray[np.complex128]) -> NDArray[np.float64]:
    """Damped frequency ``Im lambda / 2 pi`` (Hz)."""
    return np.asarray(np.imag(poles) / (2 * np.pi), dtype=float)


def damping_of(poles: NDArray[np.complex128]) -> NDArray[np.float64]:
    """Damping ratio ``-Re lambda / |lambda|`` (Eq. 15, fraction)."""
    p = np.asarray(poles)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(-p.real / np.abs(p), dtype=float)


@dataclass(frozen=True)
class StabilizationDiagram:
    """All poles of an estimator over model orders, with their stabilization status.

    Attributes
    ----------
    order : (n_poles,) ndarray of int
        Model order at which each pole was found.
    poles : (n_poles,) complex ndarray, rad/s
        Upper-half-plane poles inside the band (unstable ones included).
    shapes : (n_out, n_poles) complex ndarray
        Mode shape estimate of each pole (unit norm) for the vector criterion.
    status : (n_poles,) ndarray of str
        One of :data:`STATUS_CODES` (``"o"`` at the lowest order).
    cluster : (n_poles,) ndarray of int
        Cluster of stable poles each pole belongs to (-1: none).
    selected : (n_poles,) ndarray of bool
        The pole that represents a selected physical mode.
    orders : (n_orders,) ndarray of int
        Orders computed.
    band_hz : (2,) ndarray, Hz
    criteria : dict
        Stability tolerances used (``frequency``, ``damping``, ``mac``).
    subband : (n_poles,) ndarray of int
        Sub-band each pole was found in (index into ``subbands_hz``).
    subbands_hz : (n_subbands, 2) ndarray, Hz
        Sub-bands analysed (one row, the band, unless the band was split).
    """

    order: NDArray[np.int_]
    poles: NDArray[np.complex128]
    shapes: NDArray[np.complex128]
    status: NDArray[np.str_]
    cluster: NDArray[np.int_]
    selected: NDArray[np.bool_]
    orders: NDArray[np.int_]
    band_hz: NDArray[np.float64]
    criteria: dict[str, float] = field(default_factory=dict)
    subband: NDArray[np.int_] = field(default_factory=lambda: np.zeros(0, dtype=int))
    subbands_hz: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def frequency_hz(self) -> NDArray[np.float64]:
        """Damped frequency of every pole (Hz)."""
        return frequency_of(self.poles)

    @property
    def damping_ratio(self) -> NDArray[np.float64]:
        """Damping ratio of every pole (fraction)."""
        return damping_of(self.poles)


@dataclass(frozen=True)
class IdentifiedModes:
    """Modal parameters identified from a set of FRFs.

    Attributes
    ----------
    method : str
        ``"polymax"``, ``"rfp"`` or ``"poleres"``.
    poles : (n_modes,) complex ndarray, rad/s
        Upper-half-plane poles, sorted by frequency.
    shapes : (n_out, n_modes) complex ndarray
        Mode shapes: the residues of the (first) reference, ``psi_k L_k``;
        for several references the dominant left singular vector of the residue
        matrix scaled by its singular value.
    participation : (n_in, n_modes) complex ndarray
        Modal participation factors (1 for one reference).
    residues : (n_out, n_in, n_modes) complex ndarray
        Residues ``R_k`` of ``R_k / (s - lambda_k)`` in the FRF units times rad/s.
    lower_residual, upper_residual : (n_out, n_in) complex ndarray
        Residual terms ``F s^(p-2)`` and ``E s^p`` (zero when not fitted).
    kind : str
        FRF type of the data.
    band_hz : (2,) ndarray, Hz
    order : int
        Model order the poles come from (highest order of their clusters for PolyMAX).
    std_frequency_hz, std_damping_ratio : (n_modes,) ndarray
        Linearized output-error (Cramer-Rao-type) standard deviations; NaN when not computed.
    warnings : tuple of str
        Everything the estimator could not vouch for (missing, duplicated or
        unstable poles), each with the band and the orders.
    diagram : StabilizationDiagram or None
    labels : tuple of str
        FRF labels (rows of ``shapes``).
    info : dict
        Estimator details (noise level used, iterations, timings).
    """

    method: str
    poles: NDArray[np.complex128]
    shapes: NDArray[np.complex128]
    participation: NDArray[np.complex128]
    residues: NDArray[np.complex128]
    lower_residual: NDArray[np.complex128]
    upper_residual: NDArray[np.complex128]
    kind: str
    band_hz: NDArray[np.float64]
    order: int
    std_frequency_hz: NDArray[np.float64]
    std_damping_ratio: NDArray[np.float64]
    warnings: tuple[str, ...] = ()
    diagram: StabilizationDiagram | None = None
    labels: tuple[str, ...] = ()
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def n_modes(self) -> int:
        """Number of modes."""
        return int(self.poles.size)

    @property
    def frequency_hz(self) -> NDArray[np.float64]:
        """Damped frequencies (n_modes,), Hz."""
        return frequency_of(self.poles)

    @property
    def damping_ratio(self) -> NDArray[np.float64]:
        """Damping ratios (n_modes,), fractions (Eq. 15)."""
        return damping_of(self.poles)
