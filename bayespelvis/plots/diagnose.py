"""Figures of ``bayespelvis diagnose``: the residual map, the candidate table, the added parameters, the modes.

Functions take the result objects of :mod:`bayespelvis.diagnose` (a
:class:`~bayespelvis.diagnose.localize.ResidualMap`, the refits
:class:`~bayespelvis.diagnose.select.Refit`, the family-wise score p-values, the
``modes`` table of a diagnosis) and return a :class:`~matplotlib.figure.Figure`;
they never call ``show()``. Only this layer imports matplotlib.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.colors import SymLogNorm
from matplotlib.figure import Figure
from numpy.typing import NDArray

from bayespelvis.bayes.priors import model_prior
from bayespelvis.diagnose.candidates import FAMILIES
from bayespelvis.diagnose.localize import ResidualMap
from bayespelvis.diagnose.select import LOG_BF_THRESHOLD, Refit
from bayespelvis.errors import DataError

__all__ = ["band_tick_labels", "plot_added_parameters", "plot_candidates", "plot_modal_table", "plot_residual_map"]

#: ``|z|`` below which the colour scale of the map is linear (a cell within the noise stays pale).
_Z_LINEAR = 3.0


def band_tick_labels(rmap: ResidualMap) -> list[str]:
    """``"mode 3  41.2-45.1 Hz"`` per band of the map (``"gap"`` for the bands between modes).

    Parameters
    ----------
    rmap : ResidualMap

    Returns
    -------
    list of str
        One label per band, in the order of the map's columns.
    """
    return [
        f"{lab}  {lo:.3g}-{hi:.3g} Hz" for lab, (lo, hi) in zip(rmap.bands.labels, rmap.bands.edges_hz, strict=True)
    ]


def _draw_map(ax: Any, rmap: ResidualMap, norm: SymLogNorm, title: str) -> Any:
    n_out, n_band = rmap.z.shape
    image = ax.imshow(rmap.z, aspect="auto", cmap="RdBu_r", norm=norm, interpolation="nearest")
    rows, cols = np.nonzero(rmap.significant)
    if rows.size:
        ax.scatter(
            cols,
            rows,
            marker="s",
            s=28,
            facecolors="none",
            edgecolors="k",
            linewidths=0.8,
            label=f"discovery (Benjamini-Hochberg, q = {rmap.q:g})",
        )
        ax.legend(loc="upper right", fontsize="x-small", framealpha=0.9)
    ax.set_xticks(np.arange(n_band), band_tick_labels(rmap), rotation=90, fontsize=6)
    ax.set_yticks(np.arange(n_out), list(rmap.channels), fontsize=6)
    ax.set_xlabel("band (half-power band of each model mode, gaps between)")
    ax.set_ylabel("channel")
    ax.set_title(f"{title}: {int(rmap.significant.sum())} of {rmap.z.size} cells discovered", fontsize="small")
    return image


def plot_residual_map(before: ResidualMap, after: ResidualMap | None = None, titles: Sequence[str] = ()) -> Figure:
    """Heat map of the standardised misfit ``z`` per channel x band, discoveries outlined; before and after.

    Parameters
    ----------
    before : ResidualMap
        The map at the baseline fit (the first round).
    after : ResidualMap, optional
        The map at the final fit (same channels; its bands are the final model's). Drawn to the right,
        on the same colour scale.
    titles : sequence of str, optional
        One title per map (default ``"before"``, ``"after"``).

    Returns
    -------
    Figure
        One axis per map and a colour bar (``z = (statistic - null mean) / null SD``, symmetric-log scale,
        linear within ``|z| <= 3``).
    """
    maps = [before] if after is None else [before, after]
    names = list(titles) or ["before", "after"][: len(maps)]
    if len(names) != len(maps):
        raise DataError(f"{len(names)} titles for {len(maps)} maps")
    if after is not None and after.channels != before.channels:
        raise DataError("the maps before and after have different channels")
    finite = np.concatenate([np.abs(m.z[np.isfinite(m.z)]).ravel() for m in maps])
    top = max(_Z_LINEAR * 2.0, float(finite.max()) if finite.size else 0.0)
    norm = SymLogNorm(linthresh=_Z_LINEAR, vmin=-top, vmax=top, base=10)
    fig = Figure(figsize=(6.0 + 5.0 * len(maps), 7.5), layout="constrained")
    axes = fig.subplots(1, len(maps), sharey=True, squeeze=False)[0]
    images = [_draw_map(ax, rmap, norm, title) for ax, rmap, title in zip(axes, maps, names, strict=True)]
    for ax in axes[1:]:
        ax.set_ylabel("")
    fig.colorbar(images[0], ax=list(axes), label="standardised misfit z (null SDs)", shrink=0.8)
    fig.suptitle("Residual map: where the model and the recording disagree")
    return fig


def plot_candidates(
    family_p: Mapping[str, float],
    refits: Sequence[Refit] = (),
    alpha: float = 0.01,
    log_bf_threshold: float = LOG_BF_THRESHOLD,
    accepted: str | None = None,
    n_boot: int | None = None,
) -> Figure:
    """The candidate table as bars: family-wise score p-values and log Bayes factors with their thresholds.

    Parameters
    ----------
    family_p : mapping of str to float
        Family-wise score-test p-value of each screened family (bootstrap of the largest statistic).
    refits : sequence of Refit
        The refitted candidates (their ``log_bayes_factor`` and ``log_bayes_factor_2x``).
    alpha : float
        Stated false-alarm rate; a family leads when its p-value is below ``alpha / 2``.
    log_bf_threshold : float
        Acceptance threshold of ``log B`` (natural log).
    accepted : str, optional
        The accepted family, highlighted.
    n_boot : int, optional
        Bootstrap draws of the null: the smallest p-value they resolve, ``1 / (n_boot + 1)``, is drawn as a
        dotted line (a bar that reaches it means "at least this significant").

    Returns
    -------
    Figure
        Two axes: ``-log10 p`` per family with the line at ``alpha / 2``; ``log B`` (and ``log B`` with the
        added parameters' prior width doubled) of the refitted families with the line at the threshold.
    """
    if not family_p:
        raise DataError("no candidate family was screened")
    fams = [f for f in FAMILIES if f in family_p] + sorted(f for f in family_p if f not in FAMILIES)
    y = np.arange(len(fams))
    fig = Figure(figsize=(11, 0.45 * len(fams) + 2.2), layout="constrained")
    ax_p, ax_b = fig.subplots(1, 2, sharey=True)
    score = np.array([-np.log10(max(float(family_p[f]), 1e-300)) for f in fams])
    colors = ["C3" if f == accepted else "C0" for f in fams]
    ax_p.barh(y, score, color=colors)
    ax_p.axvline(-np.log10(alpha / 2), color="k", ls="--", lw=1, label=f"alpha / 2 = {alpha / 2:g}")
    if n_boot is not None:
        ax_p.axvline(np.log10(n_boot + 1.0), color="0.4", ls=":", lw=1, label=f"bootstrap floor 1/{n_boot + 1}")
    ax_p.set_yticks(y, fams)
    ax_p.invert_yaxis()
    ax_p.set_xlabel("-log10 family-wise score p-value")
    ax_p.set_title("screen: score (Lagrange-multiplier) tests", fontsize="small")
    ax_p.legend(loc="lower right", fontsize="x-small")
    by_family = {r.candidate.family: r for r in refits}
    lb = np.array([by_family[f].log_bayes_factor if f in by_family else np.nan for f in fams])
    lb2 = np.array([by_family[f].log_bayes_factor_2x if f in by_family else np.nan for f in fams])
    ax_b.barh(y - 0.2, np.nan_to_num(lb), height=0.4, color=colors, label="log B")
    ax_b.barh(y + 0.2, np.nan_to_num(lb2), height=0.4, color="0.6", label="log B, prior width doubled")
    for yi, v in zip(y, lb, strict=True):
        if not np.isfinite(v):
            ax_b.text(0.0, yi, "  not refitted", va="center", fontsize="x-small", color="0.4")
    ax_b.axvline(log_bf_threshold, color="k", ls="--", lw=1, label=f"threshold log B = {log_bf_threshold:.2f}")
    ax_b.axvline(0.0, color="0.3", lw=0.5)
    ax_b.set_xlabel("log Bayes factor against the baseline (natural log)")
    ax_b.set_title("refit: Laplace evidence", fontsize="small")
    ax_b.legend(loc="lower right", fontsize="x-small")
    fig.suptitle("Candidate physics")
    return fig


def _support(refit: Refit, name: str) -> tuple[float, float, str]:
    """Prior support (lower, upper) of an added parameter from the extended model, and its unit."""
    prior = model_prior(refit.model, (name,))
    unit = refit.model.parameters.units()[refit.model.parameters.index(name)]
    return float(prior.lower[0]), float(prior.upper[0]), unit


def _is_uniform(refit: Refit, name: str) -> bool:
    prior = refit.model.spec.parameter(name).prior
    return prior is not None and prior.distribution == "uniform"


def _grid(mean: float, sd: float, lo: float, hi: float) -> NDArray[np.float64]:
    lo_x = lo if np.isfinite(lo) else mean - 6 * sd
    hi_x = hi if np.isfinite(hi) else mean + 6 * sd
    x = np.concatenate([np.linspace(lo_x, hi_x, 400), mean + sd * np.linspace(-6, 6, 241)])
    return np.unique(x[(x >= lo_x) & (x <= hi_x)])


def _density(x: NDArray[np.float64], mean: float, sd: float) -> NDArray[np.float64]:
    return np.asarray(np.exp(-0.5 * ((x - mean) / sd) ** 2) / (sd * np.sqrt(2 * np.pi)))


def plot_added_parameters(refits: Sequence[Refit]) -> Figure:
    """Laplace posteriors of the added parameters (Gaussian: MAP and SD) over each prior's support.

    Parameters
    ----------
    refits : sequence of Refit
        The candidates whose added parameters are drawn (e.g. the accepted ones); each added parameter's
        prior comes from the candidate's extended model file.

    Returns
    -------
    Figure
        One axis per added parameter: the prior's support on the x axis (SI units), the Gaussian posterior,
        the MAP, its profile interval where one was taken (:meth:`Refit.interval`, shaded), and an inset zoomed
        on ``MAP +- 4 SD`` when the posterior is much narrower than the prior.

    Raises
    ------
    DataError
        If no refit adds a parameter.
    """
    items = [(r, n, m, s) for r in refits for n, (m, s) in r.added.items()]
    if not items:
        raise DataError("no added parameter to draw")
    ncol = min(3, len(items))
    nrow = int(np.ceil(len(items) / ncol))
    fig = Figure(figsize=(4.2 * ncol, 3.3 * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    for ax, (refit, name, mean, sd) in zip(axes, items, strict=False):
        lo, hi, unit = _support(refit, name)
        width = hi - lo if np.isfinite(hi - lo) else np.inf
        if not (np.isfinite(sd) and sd > 0):
            ax.axvline(mean, color="C3")
            ax.text(0.5, 0.5, "SD not available", transform=ax.transAxes, ha="center")
        else:
            x = _grid(mean, sd, lo, hi)
            ax.plot(x, _density(x, mean, sd), color="C3", label="posterior (Laplace)")
            ax.axvline(mean, color="C3", lw=0.6, ls=":")
            if np.isfinite(width) and _is_uniform(refit, name):
                ax.axhline(1.0 / width, color="0.4", ls="--", lw=1, label="prior (uniform)")
            if np.isfinite(width) and 8 * sd < 0.2 * width:
                inset = ax.inset_axes((0.55, 0.45, 0.42, 0.45))
                xi = mean + sd * np.linspace(-4, 4, 161)
                inset.plot(xi, _density(xi, mean, sd), color="C3")
                inset.tick_params(labelsize=5)
                inset.set_yticks([])
                inset.set_title("MAP +- 4 SD", fontsize=6)
        iv = refit.interval(name)
        title = f"{refit.candidate.family}: {name} = {mean:.4g} +- {sd:.2g} {unit}"
        if iv.method == "profile":
            ax.axvspan(iv.lower, iv.upper, color="C1", alpha=0.15, label="99.7 % profile interval")
            for inset in ax.child_axes:  # the zoom about the MAP keeps its limits
                xlim = inset.get_xlim()
                inset.axvspan(iv.lower, iv.upper, color="C1", alpha=0.15)
                inset.set_xlim(xlim)
            title = (
                f"{refit.candidate.family}: {name} = {mean:.4g} {unit} (MAP), 99.7 %: {iv.lower:.4g} to "
                f"{iv.upper:.4g} {unit}"
            )
        if np.isfinite(lo) and np.isfinite(hi):
            ax.set_xlim(lo, hi)
        ax.set_xlabel(f"{name} ({unit})")
        ax.set_ylabel("density")
        ax.set_title(title, fontsize="small")
        ax.legend(loc="upper left", fontsize="x-small")
    for ax in axes[len(items) :]:
        ax.set_visible(False)
    fig.suptitle("Added parameters: posterior against the prior")
    return fig


def plot_modal_table(modes: Mapping[str, Any]) -> Figure:
    """The model's modes before and after against the modes identified in the recording.

    Parameters
    ----------
    modes : mapping
        ``Diagnosis.modes``: ``{"identified": int, "before": [...], "after": [...]}``, one record per mode with
        ``frequency_model_minus_identified_pct``, ``damping_model_minus_identified_pct`` and ``mac`` (None where
        no identified mode pairs with the model's).

    Returns
    -------
    Figure
        Three axes over the mode number: frequency difference (%), damping-ratio difference (%) (both on a
        symmetric-log scale, linear within +-1 %) and MAC, before and after.

    Raises
    ------
    DataError
        If the table is empty (the comparison was skipped).
    """
    if not modes or not modes.get("before"):
        raise DataError("no modal table (the identified-modes comparison was skipped)")
    fig = Figure(figsize=(10, 7.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    keys = (
        ("frequency_model_minus_identified_pct", "frequency, model - identified (%)"),
        ("damping_model_minus_identified_pct", "damping ratio, model - identified (%)"),
        ("mac", "MAC"),
    )
    for when, marker, color, shift in (("before", "o", "C0", -0.15), ("after", "s", "C3", 0.15)):
        rows = modes.get(when, [])
        if not rows:
            continue
        r = np.array([row["mode"] for row in rows], dtype=float)
        for ax, (key, _) in zip(axes, keys, strict=True):
            v = np.array([np.nan if row[key] is None else row[key] for row in rows], dtype=float)
            ax.plot(r + shift, v, marker, color=color, ms=4, label=when, ls="none")
    for ax, (key, label) in zip(axes, keys, strict=True):
        ax.set_ylabel(label, fontsize="small")
        if key != "mac":  # linear within +-1 %, logarithmic beyond (a mismatched pair can be off by 1e4 %)
            ax.set_yscale("symlog", linthresh=1.0)
            ax.axhline(0.0, color="0.3", lw=0.5)
        else:
            ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize="x-small")
    n = len(modes["before"])
    axes[-1].set_xticks(np.arange(1, n + 1))
    axes[-1].set_xlabel("mode")
    fig.suptitle(f"Modes of the model against the {modes.get('identified', '?')} identified in the recording")
    return fig
