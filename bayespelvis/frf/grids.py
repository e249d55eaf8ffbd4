"""The paper's frequency grids (Section 4.1) as named objects.

* ``MODAL_GRID``: 0-550 Hz every 0.05 Hz (11001 lines) for the modal-analysis
  tools. The 0 Hz line is kept in synthesis: the grounded model (Section 4.1)
  has a finite static receptance ``(K + jD)^-1`` there. Estimators that carry a
  lower residual ``F / s^2`` (Eq. 5) or work in ``log`` frequency cannot use it
  and drop it themselves (they say so).
* ``SCREENING_GRID``: every 50 Hz, 0-550 Hz (12 points), for the cheap screening fit.
* ``UPDATING_GRID``: every 10 Hz, 0-550 Hz (56 points), for the full updating fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import DataError, ParameterError

__all__ = ["GRIDS", "MODAL_GRID", "SCREENING_GRID", "UPDATING_GRID", "FrequencyGrid", "get_grid"]


@dataclass(frozen=True)
class FrequencyGrid:
    """A named, strictly increasing, non-negative frequency grid.

    Attributes
    ----------
    name : str
    frequency_hz : (n_freq,) ndarray, Hz
    """

    name: str
    frequency_hz: NDArray[np.float64]

    def __post_init__(self) -> None:
        f = np.array(self.frequency_hz, dtype=float)
        if f.ndim != 1 or f.size == 0:
            raise DataError(f"grid {self.name!r}: frequencies must be a non-empty 1-d array, got shape {f.shape}")
        if not np.all(np.isfinite(f)):
            raise DataError(f"grid {self.name!r}: frequencies must be finite")
        if f[0] < 0:
            raise DataError(f"grid {self.name!r}: frequencies must be >= 0 Hz, got {f[0]}")
        if np.any(np.diff(f) <= 0):
            i = int(np.argmax(np.diff(f) <= 0))
            raise DataError(f"grid {self.name!r}: frequencies must increase strictly, {f[i]} then {f[i + 1]} Hz")
        f.setflags(write=False)
        object.__setattr__(self, "frequency_hz", f)

    @property
    def omega(self) -> NDArray[np.float64]:
        """Angular frequencies (n_freq,), rad/s."""
        return 2.0 * np.pi * self.frequency_hz

    @property
    def size(self) -> int:
        """Number of lines."""
        return int(self.frequency_hz.size)

    @classmethod
    def from_array(cls, frequency_hz: ArrayLike, name: str = "custom") -> FrequencyGrid:
        """A grid from any increasing array of frequencies in Hz."""
        return cls(name, np.asarray(frequency_hz, dtype=float))


MODAL_GRID = FrequencyGrid("modal", np.round(np.arange(11001) * 0.05, 10).astype(np.float64))
SCREENING_GRID = FrequencyGrid("screening", (np.arange(12) * 50.0).astype(np.float64))
UPDATING_GRID = FrequencyGrid("updating", (np.arange(56) * 10.0).astype(np.float64))

#: Grids by name.
GRIDS: dict[str, FrequencyGrid] = {g.name: g for g in (MODAL_GRID, SCREENING_GRID, UPDATING_GRID)}


def get_grid(grid: str | FrequencyGrid) -> FrequencyGrid:
    """A grid by name (``"modal"``, ``"screening"``, ``"updating"``) or itself."""
    if isinstance(grid, FrequencyGrid):
        return grid
    if grid not in GRIDS:
        raise ParameterError(f"grid {grid!r} must be one of {list(GRIDS)}")
    return GRIDS[grid]
