"""FRF figures: the drive-point receptance (Fig. 4 analog) and overviews of all FRFs.

Plot functions take :class:`~bayespelvis.frf.data.FRFData` objects and return
the figure; they never call ``show()``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from bayespelvis.errors import DataError
from bayespelvis.frf.data import FRFData

__all__ = ["plot_drive_point", "plot_frf_overview"]

_UNIT = {"receptance": "m/N", "mobility": "m/(s N)", "accelerance": "m/(s$^2$ N)", "unknown": ""}


def _index(data: FRFData, label: str) -> int:
    if label not in data.labels:
        raise DataError(f"no FRF labelled {label!r}; have {list(data.labels)}")
    return data.labels.index(label)


def plot_drive_point(
    data: FRFData,
    reference: FRFData | None = None,
    label: str = "drive",
    modes_hz: ArrayLike = (),
    title: str | None = None,
) -> Figure:
    """Magnitude of one FRF (default the drive point) against frequency, log scale.

    Parameters
    ----------
    data : FRFData
        Typically noisy (Eq. 8) data on the 0.05 Hz grid.
    reference : FRFData, optional
        Noise-free FRFs drawn underneath.
    label : str
        Which FRF.
    modes_hz : sequence of float, Hz
        Frequencies marked with vertical lines (e.g. the fixed-point modes).
    title : str, optional
    """
    i = _index(data, label)
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.add_subplot()
    ax.semilogy(
        data.frequency_hz, np.abs(data.H[i]), lw=0.7, color="C0", label="with Eq. 8 noise" if data.noise_g else "FRF"
    )
    if reference is not None:
        j = _index(reference, label)
        ax.semilogy(
            reference.frequency_hz, np.abs(reference.H[j]), lw=1.0, ls="--", color="k", alpha=0.6, label="noise-free"
        )
    for f in np.atleast_1d(np.asarray(modes_hz, dtype=float)):
        ax.axvline(f, color="0.8", lw=0.6, zorder=0)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(f"|{data.kind}| ({_UNIT[data.kind]})")
    ax.set_xlim(data.frequency_hz[0], data.frequency_hz[-1])
    ax.set_title(title or f"{label} {data.kind}")
    ax.legend(loc="upper right", fontsize="small")
    return fig


def plot_frf_overview(datasets: Sequence[FRFData], names: Sequence[str], title: str | None = None) -> Figure:
    """All FRFs of several data sets, one panel per body group (ilium L, ilium R, sacrum, drive).

    Parameters
    ----------
    datasets : sequence of FRFData
        Same channels (e.g. case 1 and case 7).
    names : sequence of str
        Legend name of each data set.
    """
    if len(datasets) != len(names) or not datasets:
        raise DataError(f"need one name per data set, got {len(datasets)} data sets and {len(names)} names")
    groups = [("ilium_L", "left ilium"), ("ilium_R", "right ilium"), ("sacrum", "sacrum"), ("drive", "drive point")]
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    for ax, (prefix, gname) in zip(axes.ravel(), groups, strict=True):
        for k, (data, name) in enumerate(zip(datasets, names, strict=True)):
            rows = [i for i, lab in enumerate(data.labels) if lab.startswith(prefix)]
            for n, i in enumerate(rows):
                ax.semilogy(
                    data.frequency_hz,
                    np.abs(data.H[i]),
                    color=f"C{k}",
                    lw=0.6,
                    alpha=0.7,
                    label=name if n == 0 else None,
                )
        ax.set_title(f"{gname} ({len(rows)} FRFs)")
        ax.set_ylabel(f"|{datasets[0].kind}| ({_UNIT[datasets[0].kind]})")
        ax.legend(fontsize="small", loc="upper right")
    for ax in axes[1]:
        ax.set_xlabel("frequency (Hz)")
    if title:
        fig.suptitle(title)
    return fig
