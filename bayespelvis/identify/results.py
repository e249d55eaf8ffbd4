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

from bayespelvis.errors import ParameterError

__all__ = [
    "STATUS_CODES",
    "WARNING_KINDS",
    "IdentifiedModes",
    "ModeWarning",
    "RejectedPole",
    "StabilizationDiagram",
    "damping_of",
    "frequency_of",
]

#: Stabilization status of a pole relative to the previous order.
STATUS_CODES = {
    "o": "new (no match at the previous order)",
    "f": "frequency stable",
    "d": "frequency and damping stable",
    "v": "frequency and vector stable",
    "s": "stable in frequency, damping and vector",
}


#: What a :class:`ModeWarning` is about.
WARNING_KINDS = {
    "merged": "two modes had merged into one stable pole; split by the fit-error test",
    "added": "a mode not in the stabilization diagram, added where the fit error exceeded the noise",
    "fit_error": "the fit error exceeds the noise around a mode: a missing mode or a biased pole",
    "missing": "a CMIF peak with no mode near it",
    "unstable": "a pole stable at too few orders, not selected",
    "duplicated": "two poles of one mode, one kept",
    "close": "two modes within one half bandwidth",
    "moved": "a pole that moved out of the band or became unstable",
    "unchecked": "poles returned without a stabilization check (a single order)",
    "numerics": "an optimizer or basis that did not behave (no convergence, rank deficiency, skipped orders)",
    "other": "a warning passed on from elsewhere (e.g. a start given as text)",
}


class ModeWarning(str):
    """A warning of an estimator: its text, plus what it is about in structured fields.

    A ``ModeWarning`` is the message itself (a ``str``: ``"missing mode" in w``, ``print(w)`` and JSON
    work as for text), with attributes a program can test instead of parsing numbers from the text.

    Attributes
    ----------
    kind : str
        One of :data:`WARNING_KINDS`.
    frequencies_hz : tuple of float, Hz
        The frequencies the warning is about (for ``"merged"``: the two modes' frequencies).
    band_hz : (float, float), Hz
        The frequency region concerned (a fit-error region, a sub-band, the band).
    modes : tuple of int
        1-based numbers of the result's modes concerned (empty when none, e.g. a CMIF peak with no mode).
    """

    kind: str
    frequencies_hz: tuple[float, ...]
    band_hz: tuple[float, float]
    modes: tuple[int, ...]

    def __new__(
        cls,
        message: str,
        kind: str,
        frequencies_hz: tuple[float, ...] = (),
        band_hz: tuple[float, float] = (float("nan"), float("nan")),
        modes: tuple[int, ...] = (),
    ) -> ModeWarning:
        if kind not in WARNING_KINDS:
            raise ParameterError(f"warning kind {kind!r} must be one of {tuple(WARNING_KINDS)}")
        obj = super().__new__(cls, message)
        obj.kind = kind
        obj.frequencies_hz = tuple(float(f) for f in frequencies_hz)
        obj.band_hz = (float(band_hz[0]), float(band_hz[1]))
        obj.modes = tuple(int(m) for m in modes)
        return obj

    def __reduce__(self) -> tuple[Any, ...]:
        return (ModeWarning, (str(self), self.kind, self.frequencies_hz, self.band_hz, self.modes))

    @classmethod
    def of(cls, warning: str) -> ModeWarning:
        """``warning`` itself if it is a ModeWarning, else the text as a warning of kind ``"other"``."""
        return warning if isinstance(warning, ModeWarning) else cls(str(warning), "other")

    def with_modes(self, poles: NDArray[np.complex128]) -> ModeWarning:
        """The same warning with ``modes``: the 1-based modes of ``poles`` at its frequencies (within 0.5 %)."""
        if not self.frequencies_hz or self.kind == "missing":
            return self
        f = frequency_of(np.asarray(poles))
        found = []
        for fw in self.frequencies_hz:
            j = int(np.argmin(np.abs(f - fw))) if f.size else -1
            if j >= 0 and abs(f[j] - fw) <= 5e-3 * fw:
                found.append(j + 1)
        return ModeWarning(str(self), self.kind, self.frequencies_hz, self.band_hz, tuple(sorted(set(found))))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields (``message``, ``kind``, ``frequencies_hz``, ``band_hz``, ``modes``)."""
        return {
            "message": str(self),
            "kind": self.kind,
            "frequencies_hz": list(self.frequencies_hz),
            "band_hz": list(self.band_hz),
            "modes": list(self.modes),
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
class RejectedPole:
    """A pole an estimator found and left out of its modes, and why.

    Attributes
    ----------
    pole : complex, rad/s
    reason : str
        ``"unstable"`` (negative damping), ``"negative frequency"``, ``"outside the band"`` or ``"duplicated"``.
    """

    pole: complex
    reason: str

    @property
    def frequency_hz(self) -> float:
        """Damped frequency ``Im lambda / 2 pi``, Hz."""
        return float(self.pole.imag / (2 * np.pi))

    @property
    def damping_ratio(self) -> float:
        """Damping ratio (Eq. 15, fraction; negative for an unstable pole)."""
        return float(damping_of(np.array([self.pole]))[0])

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields (SI units, damping as a fraction)."""
        return {"frequency_hz": self.frequency_hz, "damping_ratio": self.damping_ratio, "reason": self.reason}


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
    warnings : tuple of ModeWarning (str)
        Everything the estimator could not vouch for (merged, missing, duplicated or
        unstable poles), each with the band and the orders in its text and its kind,
        frequencies, region and mode numbers as fields (:class:`ModeWarning`).
    diagram : StabilizationDiagram or None
    labels : tuple of str
        FRF labels (rows of ``shapes``).
    info : dict
        Estimator details (noise level used, iterations, timings).
    rejected : tuple of RejectedPole
        Poles fitted but not modes of the result (poleres: unstable, at a negative
        frequency, outside the band, or the second of a duplicated pair).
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
    warnings: tuple[ModeWarning, ...] = ()
    diagram: StabilizationDiagram | None = None
    labels: tuple[str, ...] = ()
    info: dict[str, Any] = field(default_factory=dict)
    rejected: tuple[RejectedPole, ...] = ()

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
