"""Mode indicator functions: where the modes are.

- **CMIF** (complex mode indicator function): the singular values of the FRF
  matrix ``H(omega)`` (n_out x n_in) at each line, largest first; peaks of the
  first curve mark modes, peaks of the next ones repeated or close modes seen
  by several references [Shih et al. 1988].
- **MMIF** (multivariate mode indicator function, for real normal modes): the
  smallest eigenvalue of ``(Re^T Re) f = mu (Re^T Re + Im^T Im) f`` with ``Re``,
  ``Im`` the parts of the receptance-phase FRFs; it dips towards 0 at a normal mode
  (the response is in quadrature with the force). Mobility and accelerance are
  turned to receptance phase by dividing by ``j^p``, which leaves the ratio unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import find_peaks

from bayespelvis.errors import ParameterError
from bayespelvis.identify._input import BandData

__all__ = ["ModeIndicators", "cmif", "cmif_peaks", "indicators", "mmif"]


@dataclass(frozen=True)
class ModeIndicators:
    """Mode indicator functions on a band.

    Attributes
    ----------
    frequency_hz : (n_freq,) ndarray, Hz
    cmif : (n_in, n_freq) ndarray
        Singular values of ``H`` (FRF units), largest first.
    mmif : (n_in, n_freq) ndarray
        MMIF eigenvalues in [0, 1], smallest first.
    """

    frequency_hz: NDArray[np.float64]
    cmif: NDArray[np.float64]
    mmif: NDArray[np.float64]


def cmif(band: BandData) -> NDArray[np.float64]:
    """Singular values (n_in, n_freq) of ``H(omega)`` (n_out x n_in), largest first."""
    h = np.moveaxis(band.H, 2, 0)  # (F, n_out, n_in)
    return np.linalg.svd(h, compute_uv=False).T


def mmif(band: BandData) -> NDArray[np.float64]:
    """MMIF eigenvalues (n_in, n_freq), smallest first (Re/Im of the receptance-phase FRFs)."""
    h = np.moveaxis(band.H, 2, 0) / (1j**band.power)
    re, im = h.real, h.imag
    a = np.einsum("fki,fkj->fij", re, re)
    b = a + np.einsum("fki,fkj->fij", im, im)
    if band.n_in == 1:
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(b[:, 0, 0] > 0, a[:, 0, 0] / b[:, 0, 0], 1.0)
        return out[None, :]
    vals = np.empty((h.shape[0], band.n_in))
    for k in range(h.shape[0]):
        lb = np.linalg.cholesky(b[k])
        li = np.linalg.inv(lb)
        vals[k] = np.sort(np.linalg.eigvalsh(li @ a[k] @ li.T))
    return vals.T


def indicators(band: BandData) -> ModeIndicators:
    """CMIF and MMIF of the band's FRFs."""
    return ModeIndicators(frequency_hz=band.frequency_hz, cmif=cmif(band), mmif=mmif(band))


def cmif_peaks(band: BandData, prominence: float = 0.5, noise_floor: float | None = None) -> NDArray[np.float64]:
    """Frequencies (Hz) of the peaks of the first CMIF.

    Parameters
    ----------
    band : BandData
    prominence : float
        Required prominence of a peak in natural-log units of the CMIF (0.5: a
        factor 1.65 above the valleys around it).
    noise_floor : float, optional
        CMIF level (FRF units) below which peaks are ignored (e.g. a few times
        the noise's ``g sqrt(n_out)``).
    """
    if not prominence > 0:
        raise ParameterError(f"prominence {prominence}: must be positive")
    c = cmif(band)[0]
    logc = np.log(np.maximum(c, np.finfo(float).tiny))
    idx, _ = find_peaks(logc, prominence=prominence)
    if noise_floor is not None:
        idx = idx[c[idx] > noise_floor]
    return np.asarray(band.frequency_hz[idx], dtype=float)
