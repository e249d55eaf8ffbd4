"""Where the model and the recording disagree: a map over channel x band with false-discovery control.

The bands are each mode's half-power band ``f_r (1 +- zeta_r)`` of the baseline
fit (exact poles of Eq. 1 when every term is polynomial, else the fixed point),
merged where they overlap, and the gaps between them. The statistic of a cell
(channel ``c``, band ``b``) is ``sum |H(theta_hat) - D|^2 / g^2`` over the lines
of the band: under Eq. 8 noise a sum of ``chi^2_1`` terms, less what the fit
absorbed. Its null mean and variance come from the parametric bootstrap of
:mod:`bayespelvis.diagnose.detect`; a scaled chi-square with those two moments
gives each cell's p-value, and Benjamini-Hochberg at false-discovery rate ``q``
(0.05) marks the cells that disagree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from bayespelvis.errors import ModelError
from bayespelvis.model.assembly import PelvisModel

__all__ = ["Bands", "ResidualMap", "benjamini_hochberg", "cell_index", "mode_bands", "residual_map"]


@dataclass(frozen=True)
class Bands:
    """Frequency bands of the map.

    Attributes
    ----------
    edges_hz : (n_band, 2) ndarray, Hz
    labels : tuple of str
        ``"mode 3"``, ``"modes 15-16"`` or ``"gap"``.
    line_band : (n_freq,) ndarray of int
        Band of each line of the data.
    """

    edges_hz: NDArray[np.float64]
    labels: tuple[str, ...]
    line_band: NDArray[np.intp]


def mode_bands(frequency_hz: NDArray[np.float64], modes_hz: NDArray[np.float64], zeta: NDArray[np.float64]) -> Bands:
    """Half-power bands of the modes (merged where they overlap), the gaps between, and each line's band.

    Bands that hold no line are dropped; a mode band narrower than the line spacing keeps its nearest line.
    """
    f = np.asarray(frequency_hz, dtype=float)
    spans: list[tuple[float, float, int, int]] = []  # lo, hi, first and last mode (1-based, by frequency)
    for k, r in enumerate(np.argsort(modes_hz)):
        lo, hi = float(modes_hz[r] * (1 - zeta[r])), float(modes_hz[r] * (1 + zeta[r]))
        if spans and lo <= spans[-1][1]:
            spans[-1] = (spans[-1][0], max(spans[-1][1], hi), spans[-1][2], k + 1)
        else:
            spans.append((lo, hi, k + 1, k + 1))
    edges: list[tuple[float, float]] = []
    labels: list[str] = []
    start = float(f[0])
    for lo, hi, first, last in spans:
        if lo > start:
            edges.append((start, lo))
            labels.append("gap")
        edges.append((lo, hi))
        labels.append(f"mode {first}" if first == last else f"modes {first}-{last}")
        start = hi
    if start < f[-1]:
        edges.append((start, float(f[-1]) + 1e-9))
        labels.append("gap")
    e = np.array(edges)
    line_band = np.searchsorted(e[:, 1], f, side="left")
    line_band = np.minimum(line_band, len(e) - 1)
    for b, (lo, hi) in enumerate(e):  # a mode band between two lines keeps its nearest line
        if labels[b] != "gap" and not np.any(line_band == b):
            line_band[int(np.argmin(np.abs(f - 0.5 * (lo + hi))))] = b
    used = np.unique(line_band)
    remap = -np.ones(len(e), dtype=np.intp)
    remap[used] = np.arange(used.size)
    return Bands(e[used], tuple(labels[i] for i in used), remap[line_band])


def cell_index(n_out: int, n_freq: int, bands: Bands) -> NDArray[np.intp]:
    """Cell of each whitened residual component (2 n_out n_freq,): ``channel * n_band + band``."""
    nb = len(bands.labels)
    cells = (np.arange(n_out)[:, None] * nb + bands.line_band[None, :]).ravel()
    return np.concatenate([cells, cells])


def benjamini_hochberg(p: NDArray[np.float64], q: float = 0.05) -> NDArray[np.bool_]:
    """Discoveries at false-discovery rate ``q`` (Benjamini and Hochberg 1995), same shape as ``p``."""
    flat = np.asarray(p, dtype=float).ravel()
    order = np.argsort(flat)
    m = flat.size
    ok = flat[order] <= q * np.arange(1, m + 1) / m
    out = np.zeros(m, dtype=bool)
    if np.any(ok):
        out[order[: int(np.max(np.flatnonzero(ok))) + 1]] = True
    return out.reshape(np.shape(p))


@dataclass(frozen=True)
class ResidualMap:
    """Standardised misfit per channel and band.

    Attributes
    ----------
    channels : tuple of str
    bands : Bands
    statistic : (n_out, n_band) ndarray
        ``sum |H - D|^2 / g^2`` per cell.
    z : (n_out, n_band) ndarray
        ``(statistic - null mean) / null SD``.
    p_value : (n_out, n_band) ndarray
    significant : (n_out, n_band) ndarray of bool
        Benjamini-Hochberg discoveries at ``q``.
    q : float
    """

    channels: tuple[str, ...]
    bands: Bands
    statistic: NDArray[np.float64]
    z: NDArray[np.float64]
    p_value: NDArray[np.float64]
    significant: NDArray[np.bool_]
    q: float

    def hot_channels(self) -> tuple[str, ...]:
        """Channels with at least one significant cell, most significant first."""
        score = np.where(self.significant, -np.log10(np.maximum(self.p_value, 1e-300)), 0.0).sum(axis=1)
        return tuple(self.channels[i] for i in np.argsort(-score) if score[i] > 0)

    def hot_bands_hz(self) -> list[list[float]]:
        """Bands with at least one significant cell, ``[lo, hi]`` in Hz."""
        return [list(map(float, self.bands.edges_hz[b])) for b in np.flatnonzero(self.significant.any(axis=0))]


def residual_map(
    channels: tuple[str, ...],
    bands: Bands,
    cell_stat: NDArray[np.float64],
    null_mean: NDArray[np.float64],
    null_var: NDArray[np.float64],
    q: float = 0.05,
) -> ResidualMap:
    """The map from cell statistics (n_cells,) and their bootstrap null moments (scaled chi-square p-values)."""
    n_out, nb = len(channels), len(bands.labels)
    var = np.maximum(null_var, 1e-12)
    scale = var / (2.0 * np.maximum(null_mean, 1e-12))
    dof = 2.0 * null_mean**2 / var
    p = stats.chi2.sf(cell_stat / scale, dof)
    z = (cell_stat - null_mean) / np.sqrt(var)
    shape = (n_out, nb)
    sig = benjamini_hochberg(p.reshape(shape), q)
    return ResidualMap(channels, bands, cell_stat.reshape(shape), z.reshape(shape), p.reshape(shape), sig, q)


def modal_bands(model: PelvisModel, theta: NDArray[np.float64], frequency_hz: NDArray[np.float64]) -> Bands:
    """:func:`mode_bands` of the model's modes at ``theta`` (exact poles when polynomial, else the fixed point)."""
    from bayespelvis.modal.exact import exact_poles
    from bayespelvis.modal.fixed_point import fixed_point_modes

    if model.polynomial:
        ep = exact_poles(model, theta)
        fr, z = ep.frequency_hz, ep.damping_ratio
    else:
        try:
            fp = fixed_point_modes(model, theta)
        except ModelError:  # the fixed point has no solution here (a mode overdamped): no mode bands, one gap
            return mode_bands(frequency_hz, np.zeros(0), np.zeros(0))
        fr, z = fp.frequency_hz, fp.damping_ratio
    keep = (fr > 0) & (fr < frequency_hz[-1] * 1.05)
    return mode_bands(frequency_hz, np.asarray(fr)[keep], np.maximum(np.asarray(z)[keep], 1e-4))
