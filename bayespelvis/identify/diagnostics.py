"""Is anything left in the fit error? A test for missing modes.

If the model explains the FRFs, the fit error is the noise: on each line
``sum_o |e_o|^2 / (sigma^2)`` (``sigma^2`` per real part) is chi-square with
``2 n_rhs`` degrees of freedom, and summed over a window of ``L`` lines with
``2 n_rhs L``. Windows whose sum exceeds the chi-square quantile ``1 - p``, with
``p`` divided by the number of windows (Bonferroni), hold structure the model
misses: a mode not in the pole set, or a model error (e.g. conjugate partner
poles imposed on a system that has none, near strong modes).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import uniform_filter1d
from scipy.signal import find_peaks
from scipy.stats import chi2

from bayespelvis.errors import ParameterError

__all__ = ["residual_peaks", "unexplained_regions"]


def residual_peaks(
    frequency_hz: NDArray[np.float64],
    resid: NDArray[np.complex128],
    sigma: float | None = None,
    window: int = 9,
    p_value: float = 1e-6,
    dof_per_term: int = 2,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Frequencies where the fit error is larger than noise.

    Parameters
    ----------
    frequency_hz : (n_freq,) ndarray, Hz
    resid : (n_rhs, n_freq) complex ndarray
        Fit error of every FRF.
    sigma : float, optional
        Noise standard deviation per real part; default: robust estimate from
        the median line power (``median / (ln 2 ...)``, chi-square median).
    window : int
        Lines per window ``L`` (odd).
    p_value : float
        Family-wise false-alarm probability over the band.
    dof_per_term : {2, 1}
        Degrees of freedom of ``|e|^2 / sigma^2`` per complex term: 2 for noise with variance ``sigma^2`` in each
        part (the module docstring); 1 for Eq. 8 noise of amplitude ``sigma = g`` (``|e|^2 / g^2 = n_n^2``, the
        modulus half-normal), whose tail is heavier. ``sigma`` must then be given.

    Returns
    -------
    frequency_hz : (n_peaks,) ndarray, Hz
        Centre of each significant window cluster (its maximum).
    excess : (n_peaks,) ndarray
        Window statistic over its threshold (> 1).
    sigma : float
        Noise level used.
    """
    if window < 1 or window % 2 == 0:
        raise ParameterError(f"window {window}: must be an odd number of lines >= 1")
    if not 0 < p_value < 1:
        raise ParameterError(f"p_value {p_value}: must lie in (0, 1)")
    if dof_per_term not in (1, 2) or (dof_per_term == 1 and sigma is None):
        raise ParameterError(f"dof_per_term {dof_per_term!r}: must be 2, or 1 with the Eq. 8 amplitude as sigma")
    n_rhs, n_f = resid.shape
    power = np.sum(np.abs(resid) ** 2, axis=0)  # (n_freq,)
    dof_line = dof_per_term * n_rhs
    if sigma is None:
        med = float(np.median(power))
        sigma = float(np.sqrt(med / chi2.median(dof_line))) if med > 0 else 0.0
    if sigma <= 0:
        return np.zeros(0), np.zeros(0), 0.0
    stat = uniform_filter1d(power / sigma**2, size=window, mode="nearest") * window
    n_windows = max(n_f // window, 1)
    thr = chi2.isf(p_value / n_windows, dof_line * window)
    ratio = stat / thr
    idx, _ = find_peaks(np.r_[0.0, ratio, 0.0], height=1.0, distance=window)
    idx = idx - 1
    return np.asarray(frequency_hz[idx], dtype=float), np.asarray(ratio[idx], dtype=float), float(sigma)


def unexplained_regions(
    frequency_hz: NDArray[np.float64],
    resid: NDArray[np.complex128],
    sigma: float | None = None,
    window: int = 9,
    p_value: float = 1e-6,
) -> list[tuple[float, float, float, float]]:
    """Frequency regions where the fit error exceeds the noise.

    Consecutive significant windows (gaps of at most 2.5 windows) form one region.

    Returns
    -------
    list of (f_low, f_high, f_peak, excess)
        Hz; ``excess`` is the largest window statistic over its threshold.
    """
    f, x, _s = residual_peaks(frequency_hz, resid, sigma=sigma, window=window, p_value=p_value)
    if f.size == 0:
        return []
    df = float(np.median(np.diff(frequency_hz))) if frequency_hz.size > 1 else 1.0
    out: list[tuple[float, float, float, float]] = []
    start = 0
    for i in range(1, f.size + 1):
        if i == f.size or f[i] - f[i - 1] > 2.5 * window * df:
            seg = slice(start, i)
            j = start + int(np.argmax(x[seg]))
            out.append((float(f[start]), float(f[i - 1]), float(f[j]), float(x[j])))
            start = i
    return out
