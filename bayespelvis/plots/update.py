"""Figures of the updating study: the landscape (Fig. 12), version A's bias (Figs. 10-11), search logs.

Every function takes result objects of :mod:`bayespelvis.update` and returns a
:class:`matplotlib.figure.Figure`; none calls ``show()``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from bayespelvis.errors import DataError
from bayespelvis.update.evaluation import ModalComparison
from bayespelvis.update.landscape import LineCrossing, Sweep
from bayespelvis.update.result import UpdateResult

__all__ = ["plot_bias", "plot_landscape", "plot_mac_cases", "plot_search_log"]


def plot_landscape(
    sweep: Sweep,
    names: Sequence[str] | None = None,
    crossings: Mapping[str, Sequence[LineCrossing]] | None = None,
    ncols: int = 4,
    title: str | None = None,
    decades: float = 3.0,
) -> Figure:
    """Eq. 6 along one-parameter sweeps (Fig. 12), local minima marked, grid-line crossings drawn.

    Parameters
    ----------
    sweep : Sweep
    names : sequence of str, optional
        Which curves (default: all swept).
    crossings : mapping of str to sequence of LineCrossing, optional
        Where a modal frequency crosses a grid line along each sweep (drawn as
        thin vertical lines labelled with the mode number).
    ncols : int
    title : str, optional
    decades : float
        Decades shown below the lowest local minimum away from the centre (the
        noise-free centre itself, ~1e-30, would flatten everything else).
    """
    chosen = tuple(sweep.names if names is None else names)
    for n in chosen:
        if n not in sweep.names:
            raise DataError(f"{n!r} was not swept; swept: {list(sweep.names)}")
    nrows = -(-len(chosen) // ncols)
    fig = Figure(figsize=(max(3.2 * ncols, 8.0), 2.6 * nrows + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for ax, name in zip(axes, chosen, strict=False):
        i = sweep.names.index(name)
        x = 100 * sweep.offset if sweep.relative[i] else sweep.offset
        y = np.maximum(sweep.cost[i], np.finfo(float).tiny)
        ax.semilogy(x, y, lw=1.0, color="C0")
        mins = list(sweep.minima[i])
        if mins:
            ax.semilogy(x[mins], y[mins], "o", ms=4, color="C3", label="local minimum")
        if crossings and name in crossings:
            for c in crossings[name]:
                xc = 100 * c.offset if sweep.relative[i] else c.offset
                ax.axvline(xc, color="0.75", lw=0.6, zorder=0)
                ax.text(xc, 1.0, f"{c.mode}", transform=ax.get_xaxis_transform(), fontsize=6, ha="center", va="bottom")
        centre = int(np.argmin(np.abs(sweep.offset)))
        others = [k for k in mins if abs(k - centre) > 1] or [
            int(np.argmin(np.where(np.arange(y.size) == centre, np.inf, y)))
        ]
        ax.set_ylim(bottom=max(y.min(), 10 ** (np.log10(y[others].min()) - decades)))
        ax.set_title(name, fontsize="small", pad=10)
        ax.set_xlabel("change (%)" if sweep.relative[i] else "change (absolute)", fontsize="small")
        ax.tick_params(labelsize="x-small")
    for ax in axes[len(chosen) :]:
        ax.set_visible(False)
    axes[0].set_ylabel("Eq. 6 cost ((m/N)$^2$)", fontsize="small")
    fig.suptitle(title or "Eq. 6 along one-parameter sweeps (others at the centre)", fontsize="medium")
    return fig


def plot_bias(
    comparisons: Mapping[int, ModalComparison], parameter_names: Sequence[str], title: str | None = None
) -> Figure:
    """Errors per case (Fig. 10): (a) frequency, (b) damping ratio, per mode; (c) parameters.

    Parameters
    ----------
    comparisons : mapping of int to ModalComparison
        One per case (x axis), e.g. ``{1: ..., ..., 7: ...}``.
    parameter_names : sequence of str
        Names of the entries of ``parameter_error`` to draw (e.g. the 18 of version A).
    title : str, optional
    """
    if not comparisons:
        raise DataError("plot_bias needs at least one comparison")
    cases = sorted(comparisons)
    first = comparisons[cases[0]]
    n_modes = first.frequency_error.size
    names = tuple(parameter_names)
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    freq = np.array([100 * comparisons[c].frequency_error for c in cases])
    damp = np.array([100 * comparisons[c].damping_error for c in cases])
    for r in range(n_modes):
        axes[0].plot(cases, freq[:, r], "-o", ms=2.5, lw=0.8, label=f"{r + 1}")
        axes[1].plot(cases, damp[:, r], "-o", ms=2.5, lw=0.8)
    par = np.array([100 * comparisons[c].parameter_error[: len(names)] for c in cases])
    for j, n in enumerate(names):
        style = "-" if not n.startswith("c_s") else "--"
        axes[2].plot(cases, par[:, j], style, marker="o", ms=2.5, lw=1.0 if n.startswith("c_s") else 0.7, label=n)
    for ax, lab in zip(
        axes, ("(a) frequency error (%)", "(b) damping-ratio error (%)", "(c) parameter error (%)"), strict=True
    ):
        ax.set_xticks(cases)
        ax.set_xlabel("case")
        ax.set_title(lab, fontsize="medium")
        ax.axhline(0, color="0.6", lw=0.6)
    axes[0].legend(fontsize=6, ncol=3, title="mode", title_fontsize=7)
    axes[2].legend(fontsize=6, ncol=2)
    if title:
        fig.suptitle(title)
    return fig


def plot_mac_cases(comparisons: Mapping[int, ModalComparison], title: str | None = None) -> Figure:
    """MAC between true and updated shapes at the outputs for each case (Fig. 11).

    Parameters
    ----------
    comparisons : mapping of int to ModalComparison
    title : str, optional
    """
    if not comparisons:
        raise DataError("plot_mac_cases needs at least one comparison")
    cases = sorted(comparisons)
    ncols = min(4, len(cases))
    nrows = -(-len(cases) // ncols)
    fig = Figure(figsize=(3.0 * ncols, 2.9 * nrows + 0.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    im = None
    for ax, c in zip(axes, cases, strict=False):
        mac = comparisons[c].mac
        n = mac.shape[0]
        im = ax.imshow(mac, vmin=0, vmax=1, cmap="viridis", origin="lower", extent=(0.5, n + 0.5, 0.5, n + 0.5))
        ax.set_title(f"case {c}", fontsize="small")
        ax.set_xlabel("updated mode", fontsize="x-small")
        ax.set_ylabel("true mode", fontsize="x-small")
        ax.tick_params(labelsize="x-small")
    for ax in axes[len(cases) :]:
        ax.set_visible(False)
    if im is not None:
        fig.colorbar(im, ax=list(axes[: len(cases)]), shrink=0.8, label="MAC")
    if title:
        fig.suptitle(title)
    return fig


def plot_search_log(result: UpdateResult, title: str | None = None) -> Figure:
    """Cost of every trial of a search: screening and full fits, with the acceptance threshold.

    Parameters
    ----------
    result : UpdateResult
    title : str, optional
    """
    if not result.trials:
        raise DataError("the result has no trials to draw")
    fig = Figure(figsize=(7, 3.8), layout="constrained")
    ax = fig.add_subplot()
    idx = np.array([t.index for t in result.trials])
    screen = np.array([t.screening.cost if t.screening is not None else np.nan for t in result.trials])
    full = np.array([t.full.cost if t.full is not None else np.nan for t in result.trials])
    if np.any(np.isfinite(screen)):
        ax.semilogy(idx, screen, ".", ms=4, color="C0", label="screening fit")
    if np.any(np.isfinite(full)):
        ax.semilogy(idx, full, "o", ms=5, color="C3", mfc="none", label="full fit")
    if result.threshold is not None:
        ax.axhline(result.threshold, color="k", ls="--", lw=0.8, label=f"threshold {result.threshold:.1e}")
    if result.noise_floor is not None:
        ax.axhline(
            result.noise_floor, color="C2", ls=":", lw=0.8, label=f"noise floor (full grid) {result.noise_floor:.1e}"
        )
    ax.set_xlabel("trial")
    ax.set_ylabel("Eq. 6 cost ((m/N)$^2$)")
    ax.legend(fontsize="small")
    ax.set_title(title or f"version {result.version}, {result.method}: {len(result.trials)} trials")
    return fig
