"""The baseline fit as a linear problem in whitened coordinates.

Under Eq. 8 noise the real and imaginary parts of each residual have variance
``g^2 / 2``. With ``sigma = g / sqrt(2)`` the whitened residual vector

    r = [Re(H(theta_hat) - D), Im(H(theta_hat) - D)] / sigma        (2 n_out n_freq,)

and the whitened Jacobian ``J`` of the free parameters linearise the fit about
its optimum (with the model file's ``noise_kind`` other than receptance,
``sigma`` is per line, ``g s_k / sqrt(2)``: :func:`~bayespelvis.frf.data.noise_line_scale`):
a perturbation of the data ``e`` moves the residual by ``-(I - P) e``,
``P = Q Q^T`` the projection onto the columns of ``J`` (``Q`` from a thin QR).
Every test of :mod:`bayespelvis.diagnose` works in these coordinates: the
omnibus statistic is ``||r||^2``, a candidate's score is the projection of
``r`` on its signature with the baseline parameters re-fitted
(``(I - P) s``: the projected, or efficient, information).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import find_peaks

from bayespelvis.bayes.likelihood import match_outputs
from bayespelvis.errors import DataError
from bayespelvis.frf.data import FRFData, noise_line_scale
from bayespelvis.frf.derivatives import frf_jacobian
from bayespelvis.model.assembly import PelvisModel

__all__ = ["Baseline", "baseline_state", "peak_lines", "whiten"]

#: Natural-log prominence of a resonance peak of the summed power (0.5: a factor 1.65 above the valleys about it).
PEAK_PROMINENCE = 0.5


def whiten(h: NDArray[np.complex128], sigma: float | NDArray[np.float64]) -> NDArray[np.float64]:
    """``[Re h, Im h] / sigma`` flattened, for complex arrays (..., n_out, n_freq) -> (..., 2 n_out n_freq).

    ``sigma`` is one number or one per line (n_freq,).
    """
    lead = h.shape[:-2]
    w = h / sigma
    return np.concatenate([w.real.reshape(*lead, -1), w.imag.reshape(*lead, -1)], axis=-1)


@dataclass(frozen=True)
class Baseline:
    """The baseline model at its fit on the data's lines.

    Attributes
    ----------
    model : PelvisModel
    data : FRFData
        Receptances on the lines used (the model's outputs, in the data's order).
    rows : (n_out,) ndarray of int
        Model output of each data row.
    theta : (n_param,) ndarray
        The fit, full vector (SI).
    names : tuple of str
        Free parameters of the fit.
    g : float, m/N (the units of the model file's ``noise_kind``)
        Eq. 8 noise amplitude (``sigma = g s_k / sqrt(2)`` per component).
    h_model : (n_out, n_freq) complex ndarray, m/N
        ``H(theta_hat)`` at the data's outputs and lines.
    residual : (2 n_out n_freq,) ndarray
        Whitened ``H(theta_hat) - D``.
    q : (2 n_out n_freq, n_free) ndarray
        Orthonormal basis of the whitened Jacobian's columns.
    covariance : (n_free, n_free) ndarray or None
        Gauss-Newton covariance of the free parameters at the fit, ``(J^T J)^-1`` (SI units; the
        likelihood's curvature alone, the prior left out); None when ``J`` is rank-deficient.
    line_scale : (n_freq,) ndarray or None
        ``s_k`` of the model's noise kind (None: receptance noise, all 1).
    """

    model: PelvisModel
    data: FRFData
    rows: NDArray[np.intp]
    theta: NDArray[np.float64]
    names: tuple[str, ...]
    g: float
    h_model: NDArray[np.complex128]
    residual: NDArray[np.float64]
    q: NDArray[np.float64]
    covariance: NDArray[np.float64] | None = None
    line_scale: NDArray[np.float64] | None = None

    @property
    def amplitude(self) -> float | NDArray[np.float64]:
        """Eq. 8 amplitude of the noise in the receptances, ``g s_k``: one number, or one per line (n_freq,), m/N."""
        return self.g if self.line_scale is None else self.g * self.line_scale

    @property
    def sigma(self) -> float | NDArray[np.float64]:
        """Standard deviation of each real component of the noise, ``g s_k / sqrt(2)``, m/N (see :attr:`amplitude`)."""
        return self.amplitude / np.sqrt(2.0)

    @property
    def n_residuals(self) -> int:
        """``2 n_out n_freq``."""
        return int(self.residual.size)

    @property
    def dof(self) -> int:
        """Residual degrees of freedom, ``2 n_out n_freq - n_free``."""
        return self.n_residuals - self.q.shape[1]

    def project_out(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(I - P) v`` for vectors (2 n_out n_freq,) or columns (2 n_out n_freq, k)."""
        return np.asarray(v - self.q @ (self.q.T @ v))

    def chi2_per_dof(self) -> float:
        """``||r||^2 / (2 n_out n_freq - n_free)``: 1 when the model explains the data to the noise."""
        return float(self.residual @ self.residual / self.dof)


def baseline_state(
    model: PelvisModel, data: FRFData, theta: NDArray[np.float64], names: Sequence[str], g: float
) -> Baseline:
    """The :class:`Baseline` of a fit ``theta`` of ``names`` to ``data`` (receptances) with noise ``g``.

    Raises
    ------
    DataError
        If the data are not receptances, an output is missing, or ``g`` is not positive.
    """
    if data.kind != "receptance":
        data = data.as_kind("receptance")
    if not (np.isfinite(g) and g > 0):
        raise DataError(f"the noise amplitude g must be positive, got {g}")
    rows = match_outputs(model, data, require_all=False)
    h, dh = frf_jacobian(model, theta, data.omega, parameters=tuple(names))
    h, dh = h[rows], dh[:, rows]
    scale = noise_line_scale(model.spec.noise_kind, data.omega)
    sigma = g / np.sqrt(2.0) if scale is None else g * scale / np.sqrt(2.0)
    r = whiten(h - data.H, sigma)
    jac = whiten(dh, sigma).T  # (2 n_out F, n_free)
    norms = np.linalg.norm(jac, axis=0)
    n = np.where(norms > 0, norms, 1.0)
    q, rr = np.linalg.qr(jac / n)
    theta = np.asarray(theta, dtype=float)
    return Baseline(model, data, rows, theta, tuple(names), float(g), h, r, q, _covariance(rr, n), scale)


def _covariance(rr: NDArray[np.float64], norms: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """``(J^T J)^-1`` from the R factor of ``J diag(1 / norms) = Q R``; None if R is singular."""
    d = np.abs(np.diag(rr))
    if d.size == 0 or not d.min() > 1e-12 * d.max():
        return None
    r_inv = np.linalg.solve(rr, np.eye(rr.shape[0]))
    return np.asarray((r_inv @ r_inv.T) / np.outer(norms, norms))


def peak_lines(
    data: FRFData, n_peaks: int, half_width: int, noise: float | NDArray[np.float64] | None = None
) -> NDArray[np.intp]:
    """Indices of the lines about the ``n_peaks`` most prominent resonance peaks of ``data``.

    The peaks are those of ``P_k = sum_o |H_ok|^2`` (the square of the first CMIF for one input), ranked by
    their prominence in ``log P`` (at least :data:`PEAK_PROMINENCE`); each brings the ``2 half_width + 1`` lines
    centred on it (clipped to the data).

    Parameters
    ----------
    data : FRFData
    n_peaks : int
        Peaks taken at most.
    half_width : int
        Lines on each side of a peak.
    noise : float or (n_freq,) ndarray, optional
        Eq. 8 amplitude of the noise in ``data`` (m/N): peaks below ``2 n_out noise^2`` (twice the noise's
        expected power) are left out.

    Returns
    -------
    (n,) ndarray of int
        Increasing line indices (empty when there is no peak).
    """
    power = np.sum(np.abs(data.H) ** 2, axis=0)
    idx, props = find_peaks(np.log(np.maximum(power, np.finfo(float).tiny)), prominence=PEAK_PROMINENCE)
    prom = props["prominences"]
    if noise is not None:
        keep = power[idx] > 2.0 * data.n_out * np.broadcast_to(np.asarray(noise, dtype=float) ** 2, power.shape)[idx]
        idx, prom = idx[keep], prom[keep]
    top = idx[np.argsort(-prom, kind="stable")[: max(n_peaks, 0)]]
    lines = (top[:, None] + np.arange(-half_width, half_width + 1)).ravel()
    return np.unique(np.clip(lines, 0, data.frequency_hz.size - 1)).astype(np.intp)
