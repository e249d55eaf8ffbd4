"""Figures of modal identification: stabilization diagrams, errors per case (Figs. 6, 8), MAC matrices (Figs. 7, 9).

Functions take frozen result objects (:class:`~bayespelvis.identify.results.IdentifiedModes`,
:class:`~bayespelvis.identify.evaluation.ModeComparison`) and return the figure; they never call ``show()``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from bayespelvis.errors import DataError
from bayespelvis.identify.evaluation import ModeComparison
from bayespelvis.identify.results import IdentifiedModes

__all__ = ["plot_case_errors", "plot_mac_matrices", "plot_stabilization"]

_MARKERS = {
    "o": ("o", "0.75", "new"),
    "f": ("x", "C1", "frequency stable"),
    "d": ("d", "C2", "frequency + damping"),
    "v": ("^", "C4", "frequency + vector"),
    "s": ("s", "C0", "all stable"),
    "u": (".", "C3", "unstable (Re > 0)"),
}


def plot_stabilization(
    result: IdentifiedModes,
    indicator: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    title: str | None = None,
    log_frequency: bool = False,
) -> Figure:
    """Stabilization diagram: model order against frequency, one marker per status; selected modes as lines.

    Parameters
    ----------
    result : IdentifiedModes
        With a diagram (PolyMAX, RFP, or poleres started from one of them).
    indicator : (frequency_hz (n,), values (n,)), optional
        A curve drawn on a log axis behind the poles (e.g. the first CMIF).
    title : str, optional
    log_frequency : bool
        Logarithmic frequency axis (for bands spanning decades).
    """
    d = result.diagram
    if d is None:
        raise DataError(f"result of {result.method!r} holds no stabilization diagram")
    fig = Figure(figsize=(10, 5.5), layout="constrained")
    ax = fig.add_subplot()
    if indicator is not None:
        ax2 = ax.twinx()
        ax2.semilogy(indicator[0], indicator[1], color="k", lw=0.6, alpha=0.5)
        ax2.set_ylabel("CMIF (FRF units)")
    for code, (marker, color, label) in _MARKERS.items():
        sel = d.status == code
        if np.any(sel):
            ax.scatter(
                d.frequency_hz[sel], d.order[sel], marker=marker, s=10, c=color, label=f"{code}: {label}", lw=0.6
            )
    for f in result.frequency_hz:
        ax.axvline(f, color="C0", lw=0.5, alpha=0.4, zorder=0)
    if d.subbands_hz.shape[0] > 1:
        for lo, hi in d.subbands_hz:
            ax.axvspan(lo, hi, color="0.5", alpha=0.04, lw=0)
    lowest = 0.5 * float(np.min(result.frequency_hz)) if result.n_modes else d.band_hz[1] / 1e3
    ax.set_xlim(max(d.band_hz[0], lowest) if log_frequency else d.band_hz[0], d.band_hz[1])
    if log_frequency:
        ax.set_xscale("log")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("model order")
    ax.legend(loc="upper left", fontsize="x-small", ncol=3, framealpha=0.8)
    ax.set_title(title or f"{result.method}: stabilization diagram, {result.n_modes} modes selected")
    return fig


def plot_case_errors(comparisons: Mapping[int, ModeComparison], title: str, reference: str | None = None) -> Figure:
    """Relative errors in frequency and damping per case, one line per mode (the layout of Figs. 6 and 8).

    Parameters
    ----------
    comparisons : mapping case -> ModeComparison
        All against the same truth, same number of true modes.
    title : str
    reference : str, optional
        Text under the title (e.g. the paper's range for the same tool).
    """
    if not comparisons:
        raise DataError("no comparisons to plot")
    cases = sorted(comparisons)
    fe = np.array([comparisons[c].frequency_error_pct for c in cases])  # (n_case, n_mode)
    ze = np.array([comparisons[c].damping_error_pct for c in cases])
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, data, name in ((axes[0], fe, "(a) frequency"), (axes[1], ze, "(b) damping ratio")):
        for k in range(data.shape[1]):
            ax.plot(
                cases,
                data[:, k],
                marker="o",
                ms=3,
                lw=0.8,
                label=f"{k + 1}",
                color=f"C{k % 10}",
                ls="-" if k < 10 else "--",
            )
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xticks(cases)
        ax.set_xlabel("case")
        ax.set_ylabel("relative error (%)")
        ax.set_title(f"{name} vs {comparisons[cases[0]].truth.replace('_', ' ')}")
    axes[1].legend(title="mode", fontsize="x-small", ncol=2, loc="best")
    fig.suptitle(title if reference is None else f"{title}\n{reference}", fontsize="medium")
    return fig


def plot_mac_matrices(comparisons: Sequence[ModeComparison], titles: Sequence[str], suptitle: str) -> Figure:
    """MAC between true (rows) and identified (columns, in the order of the true modes they pair with) shapes.

    Parameters
    ----------
    comparisons : sequence of ModeComparison
    titles : sequence of str
        One per panel.
    suptitle : str
    """
    if len(comparisons) != len(titles) or not comparisons:
        raise DataError(f"{len(comparisons)} comparisons for {len(titles)} titles")
    n = len(comparisons)
    cols = min(4, n)
    rows = int(np.ceil(n / cols))
    fig = Figure(figsize=(3.2 * cols, 3.0 * rows + 0.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    im = None
    for ax, comp, t in zip(axes, comparisons, titles, strict=False):
        idx = comp.index
        mat = np.zeros((idx.size, idx.size))
        for j, k in enumerate(idx):
            if k >= 0:
                mat[:, j] = comp.mac_matrix[:, k]
        im = ax.imshow(mat, vmin=0, vmax=1, cmap="viridis", origin="upper")
        ax.set_title(f"{t}\nmin diag {np.nanmin(comp.mac):.3f}" if comp.n_found else t, fontsize="small")
        ticks = np.arange(0, idx.size, 5)
        ax.set_xticks(ticks, [str(k + 1) for k in ticks])
        ax.set_yticks(ticks, [str(k + 1) for k in ticks])
        ax.set_xlabel("identified (paired with true mode)")
        ax.set_ylabel("true mode")
    for ax in axes[n:]:
        ax.axis("off")
    if im is not None:
        fig.colorbar(im, ax=axes[:n].tolist(), shrink=0.6, label="MAC")
    fig.suptitle(suptitle, fontsize="medium")
    return fig
