"""Input checks shared by the estimators: one place for FRF arrays, bands and orders.

Every estimator takes either an :class:`~bayespelvis.frf.data.FRFData` or a
frequency axis with FRFs, of shape ``(n_out, n_freq)`` (one reference) or
``(n_out, n_in, n_freq)`` (multi-reference), and a band. The FRF type
(``receptance``, ``mobility``, ``accelerance``) is declared by the data: it sets
the powers of ``s`` of the residual terms (upper ``E s^p``, lower ``F s^(p-2)``,
``p`` = 0, 1, 2) and the phase convention of the mode indicator functions.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import BayespelvisError, DataError, ParameterError, first_line
from bayespelvis.frf.data import KIND_POWER, FRFData, check_frequency_axis

__all__ = ["KIND_POWER", "BandData", "check_orders", "numerical_guard", "prepare"]


@dataclass(frozen=True)
class BandData:
    """FRFs restricted to the band an estimator works on.

    Attributes
    ----------
    frequency_hz : (n_freq,) ndarray, Hz
    H : (n_out, n_in, n_freq) complex ndarray
    kind : str
        FRF type; ``"unknown"`` is treated as receptance.
    band_hz : (2,) ndarray, Hz
        The band asked for (the lines used lie inside it).
    labels : tuple of str
    noise_g : float or None
        Eq. 8 noise amplitude, when the data declare it.
    """

    frequency_hz: NDArray[np.float64]
    H: NDArray[np.complex128]
    kind: str
    band_hz: NDArray[np.float64]
    labels: tuple[str, ...]
    noise_g: float | None

    @property
    def omega(self) -> NDArray[np.float64]:
        """Angular frequencies (n_freq,), rad/s."""
        return 2.0 * np.pi * self.frequency_hz

    @property
    def power(self) -> int:
        """Power ``p`` of ``s`` of the FRF type (0 receptance, 1 mobility, 2 accelerance)."""
        return KIND_POWER.get(self.kind, 0)

    @property
    def n_out(self) -> int:
        return int(self.H.shape[0])

    @property
    def n_in(self) -> int:
        return int(self.H.shape[1])


def prepare(
    data: FRFData | tuple[ArrayLike, ArrayLike],
    band: tuple[float, float] | None = None,
    kind: str | None = None,
    min_lines: int = 8,
) -> BandData:
    """Validate FRFs and cut them to a band.

    Parameters
    ----------
    data : FRFData or (frequency_hz, H)
        ``frequency_hz`` (n_freq,) Hz, strictly increasing; ``H`` (n_out, n_freq)
        or (n_out, n_in, n_freq) complex.
    band : (f_min, f_max), Hz, optional
        Default: the whole axis.
    kind : str, optional
        FRF type of a ``(frequency_hz, H)`` pair (default receptance); an
        ``FRFData`` declares its own.
    min_lines : int
        Fewest lines the band must hold.

    Raises
    ------
    DataError
        Empty, non-finite or non-monotonic axis, NaN FRFs, wrong shapes, a band
        outside the data or with fewer than ``min_lines`` lines.
    """
    if isinstance(data, FRFData):
        f = data.frequency_hz
        h = data.H[:, None, :]
        kind_used = data.kind
        labels = data.labels
        g = data.noise_g
    else:
        if not isinstance(data, tuple) or len(data) != 2:
            raise DataError("data must be an FRFData or a (frequency_hz, H) pair")
        f = check_frequency_axis(data[0])
        h = np.asarray(data[1])
        shape = h.shape
        if h.ndim == 2:
            h = h[:, None, :]
        if h.ndim != 3 or h.shape[-1] != f.size:
            raise DataError(f"FRFs have shape {shape}, expected (n_out, {f.size}) or (n_out, n_in, {f.size})")
        if not np.all(np.isfinite(h)):
            bad = np.argwhere(~np.isfinite(h))[0]
            raise DataError(f"FRF {int(bad[0])} has a NaN or infinite value at {f[bad[-1]]} Hz")
        kind_used = kind or "receptance"
        labels = tuple(f"frf{i + 1}" for i in range(h.shape[0]))
        g = None
    if kind_used not in (*KIND_POWER, "unknown"):
        raise DataError(f"FRF kind {kind_used!r} must be one of {(*KIND_POWER, 'unknown')}")
    if band is None:
        lo, hi = float(f[0]), float(f[-1])
    else:
        lo, hi = (float(b) for b in band)
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise DataError(f"band [{lo}, {hi}] Hz must be finite")
        if not lo < hi:
            raise DataError(f"band [{lo}, {hi}] Hz: lower edge must be below upper edge")
        if hi < f[0] or lo > f[-1]:
            raise DataError(f"band [{lo}, {hi}] Hz is outside the data ({f[0]}-{f[-1]} Hz)")
    sel = (f >= lo) & (f <= hi)
    if np.sum(sel) < min_lines:
        raise DataError(f"band [{lo}, {hi}] Hz holds {int(np.sum(sel))} lines of the data, at least {min_lines} needed")
    return BandData(
        frequency_hz=f[sel].copy(),
        H=np.ascontiguousarray(h[:, :, sel], dtype=complex),
        kind=kind_used,
        band_hz=np.array([lo, hi]),
        labels=tuple(labels),
        noise_g=g,
    )


def check_orders(order_min: int, order_max: int, step: int = 1) -> NDArray[np.int_]:
    """The model orders of a stabilization diagram, ``order_min..order_max`` by ``step``.

    Raises
    ------
    ParameterError
        If ``order_min < 1``, ``order_max < order_min`` or ``step < 1``.
    """
    if int(order_min) != order_min or int(order_max) != order_max or int(step) != step:
        raise ParameterError(f"orders must be integers, got {order_min}, {order_max}, step {step}")
    if order_min < 1:
        raise ParameterError(f"order_min {order_min}: must be >= 1")
    if order_max < order_min:
        raise ParameterError(f"order_max {order_max}: must be >= order_min {order_min}")
    if step < 1:
        raise ParameterError(f"order step {step}: must be >= 1")
    return np.arange(int(order_min), int(order_max) + 1, int(step))


@contextmanager
def numerical_guard(band: BandData, method: str) -> Iterator[None]:
    """Turn a numerical breakdown of an estimator on a band into a one-line :class:`DataError`.

    FRFs that no structure produces (one value 1e13 times the others, values of
    1e90) make the normal equations singular or overflow; the message names the
    largest value, where it is and how far it stands above the median line.

    Raises
    ------
    DataError
        In place of ``LinAlgError``, ``FloatingPointError``, ``OverflowError`` or
        a ``ValueError`` of NumPy/SciPy (non-finite intermediate values).
    """
    breakdown: DataError | None = None
    passed: BayespelvisError | None = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        except BayespelvisError as exc:
            passed = exc
        except (np.linalg.LinAlgError, FloatingPointError, OverflowError, ZeroDivisionError, ValueError) as exc:
            breakdown = DataError(_breakdown(band, method, exc))
    if breakdown is not None:  # the overflow warnings that preceded it are part of the breakdown: not shown
        raise breakdown from None
    for w in caught:  # the run's warnings, under the caller's filters
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if passed is not None:
        raise passed


def _breakdown(band: BandData, method: str, exc: BaseException) -> str:
    line = np.max(np.abs(band.H), axis=(0, 1))  # largest |H| of each line
    k = int(np.argmax(line))
    med = float(np.median(line))
    ratio = f"{line[k] / med:.2g} times the median line's {med:.3g}" if med > 0 else "the median line being 0"
    return (
        f"{method}: the fit breaks down on these FRFs ({first_line(exc)}): |H| reaches {line[k]:.3g} at "
        f"{band.frequency_hz[k]:g} Hz, {ratio}; an outlier or a unit error? (remove it, or give a band without it)"
    )
