"""Figures of a sampling run: corner, trace, rank, posterior predictive, modal posteriors.

All functions take result objects (:class:`~bayespelvis.bayes.runs.RunData`,
:class:`~bayespelvis.bayes.modal_posterior.ModalPosterior`) and return a
:class:`matplotlib.figure.Figure`; none calls ``show()``.

The posterior of the pelvis parameters is extremely narrow at the paper's
noise level (relative SDs 1e-6 to 1e-3), so parameters are drawn as
deviations from a reference (the truth when known, else the posterior mean):
relative deviations in ppm (1e-6) for masses, stiffnesses and damping,
absolute deviations x 1e6 for the dimensionless ``f_k``, ``f_c``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import corner
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from bayespelvis.bayes.fine_grid import FineGridBands
from bayespelvis.bayes.modal_posterior import ModalPosterior
from bayespelvis.bayes.prior_predictive import PriorPredictive
from bayespelvis.bayes.runs import RunData
from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import noise_line_scale

__all__ = [
    "deviations",
    "plot_corner",
    "plot_fine_grid",
    "plot_modal_posterior",
    "plot_ppc",
    "plot_prior_predictive",
    "plot_rank",
    "plot_trace",
]


def deviations(
    names: Sequence[str], values: ArrayLike, reference: ArrayLike, units: Sequence[str] | None = None
) -> tuple[NDArray[np.float64], list[str]]:
    """Deviations of draws from a reference, in ppm (relative) or 1e-6 (dimensionless factors), with axis labels.

    Parameters
    ----------
    names : sequence of str
    values : (..., n) array_like
    reference : (n,) array_like
    units : sequence of str, optional
        SI unit per parameter; dimensionless ones (``"1"``) and zero references get absolute deviations.
    """
    v = np.asarray(values, dtype=float)
    ref = np.asarray(reference, dtype=float)
    units = ("",) * len(names) if units is None else tuple(units)
    out = np.empty_like(v)
    labels = []
    for i, n in enumerate(names):
        if units[i] == "1" or ref[i] == 0:
            out[..., i] = (v[..., i] - ref[i]) * 1e6
            labels.append(f"{n} - ref (x1e-6)")
        else:
            out[..., i] = (v[..., i] / ref[i] - 1.0) * 1e6
            labels.append(f"{n} (ppm)")
    return out, labels


def _reference(run: RunData) -> NDArray[np.float64]:
    truth = run.truth
    return truth if truth is not None else run.flat().mean(axis=0)


def plot_corner(run: RunData, names: Sequence[str] | None = None, max_points: int = 20000) -> Figure:
    """Corner plot (``corner``) of the posterior, truth lines when the truth is known."""
    use = list(run.names if names is None else names)
    idx = [run.names.index(n) for n in use]
    flat = run.flat()
    if flat.shape[0] > max_points:
        flat = flat[:: int(np.ceil(flat.shape[0] / max_points))]
    ref = _reference(run)
    dev, labels = deviations(run.names, flat, ref, run.units)
    truths = np.zeros(len(idx)) if run.truth is not None else None
    size = max(6.0, 1.1 * len(idx))
    fig = Figure(figsize=(size, size))
    corner.corner(
        dev[:, idx],
        labels=[labels[i] for i in idx],
        truths=truths,
        truth_color="C3",
        fig=fig,
        plot_datapoints=False,
        quantiles=(0.025, 0.975),
        label_kwargs={"fontsize": 7},
        max_n_ticks=3,
    )
    for ax in fig.axes:
        ax.tick_params(labelsize=5)
    fig.suptitle(
        "Posterior (deviation from the " + ("truth" if run.truth is not None else "posterior mean") + ")", fontsize=10
    )
    return fig


def plot_trace(run: RunData, walkers_per_ensemble: int = 3) -> Figure:
    """Traces of a few walkers per ensemble, one row per parameter, with each ensemble's marginal."""
    ref = _reference(run)
    dev, labels = deviations(run.names, run.draws, ref, run.units)
    n = len(run.names)
    fig = Figure(figsize=(10, 1.2 * n + 0.6), layout="constrained")
    axes = fig.subplots(n, 2, gridspec_kw={"width_ratios": [4, 1]}, squeeze=False)
    ensembles = np.unique(run.ensemble)
    for i in range(n):
        for k in ensembles:
            chains = np.flatnonzero(run.ensemble == k)
            for c in chains[:walkers_per_ensemble]:
                axes[i, 0].plot(dev[c, :, i], lw=0.4, color=f"C{k}", alpha=0.8)
            axes[i, 1].hist(
                dev[chains, :, i].ravel(),
                bins=40,
                histtype="step",
                color=f"C{k}",
                density=True,
                orientation="horizontal",
            )
        axes[i, 0].set_ylabel(labels[i], fontsize=6)
        axes[i, 0].tick_params(labelsize=6)
        axes[i, 1].tick_params(labelsize=6, labelleft=False)
    axes[-1, 0].set_xlabel("kept draw (after burn-in and thinning)")
    return fig


def plot_rank(run: RunData, bins: int = 20) -> Figure:
    """Rank histograms per ensemble: ranks of each ensemble's draws among all draws (uniform if they agree)."""
    n = len(run.names)
    ncol = 5
    nrow = int(np.ceil(n / ncol))
    fig = Figure(figsize=(2.4 * ncol, 1.9 * nrow), layout="constrained")
    axes = np.atleast_2d(fig.subplots(nrow, ncol, squeeze=False))
    ensembles = np.unique(run.ensemble)
    for i in range(nrow * ncol):
        ax = axes.ravel()[i]
        if i >= n:
            ax.set_axis_off()
            continue
        values = run.draws[..., i]
        ranks = np.argsort(np.argsort(values.ravel())).reshape(values.shape) / values.size
        for k in ensembles:
            ax.hist(
                ranks[run.ensemble == k].ravel(), bins=bins, range=(0, 1), histtype="step", color=f"C{k}", density=True
            )
        ax.axhline(1.0, color="k", lw=0.6, ls="--")
        ax.set_title(run.names[i], fontsize=8)
        ax.tick_params(labelsize=6)
        if i % ncol == 0:
            ax.set_ylabel("density", fontsize=7)
        if i >= n - ncol:
            ax.set_xlabel("normalised rank", fontsize=7)
    fig.suptitle(f"Rank plots: one line per ensemble ({len(ensembles)}), flat = agreement", fontsize=9)
    return fig


def _residual_scale(run: RunData, g: float | None, pred: NDArray[np.complex128]) -> float | NDArray[np.float64]:
    """``g s_k / sqrt 2`` per line (the run's noise kind; one number for receptance noise), else the spread."""
    if g is None or not np.isfinite(g):
        return float(np.std(pred.real - np.median(pred.real, 0)))
    kind = str(run.attrs.get("noise_kind", "receptance"))
    s = noise_line_scale(kind, 2 * np.pi * run.frequency_hz)
    return float(g) / np.sqrt(2) if s is None else float(g) * s / np.sqrt(2)


def plot_ppc(run: RunData, outputs: Sequence[str] = ("drive",), noise_g: float | None = None) -> Figure:
    """Posterior-predictive check per output: |H| with the 5-95 % band of replicated data, and standardised residuals.

    The lower panel of each output shows ``(D - median) / (g / sqrt 2)`` for the
    real and imaginary parts against the predictive band, so that a misfit far
    above the noise shows even where the band is invisible on the magnitude plot.
    """
    missing = [o for o in outputs if o not in run.outputs]
    if missing:
        raise DataError(f"outputs {missing} are not in the run (have {list(run.outputs)[:3]} ...)")
    g = noise_g if noise_g is not None else run.attrs.get("noise_g")
    fig = Figure(figsize=(9, 3.6 * len(outputs)), layout="constrained")
    axes = fig.subplots(2 * len(outputs), 1, squeeze=False)[:, 0]
    f = run.frequency_hz
    for j, name in enumerate(outputs):
        o = run.outputs.index(name)
        pred = run.predictive[:, o, :]
        lo, med, hi = np.quantile(np.abs(pred), [0.05, 0.5, 0.95], axis=0)
        ax = axes[2 * j]
        ax.fill_between(f, lo, hi, color="C0", alpha=0.3, label="posterior predictive 5-95 %")
        ax.semilogy(f, med, color="C0", lw=0.8)
        ax.semilogy(f, np.abs(run.observed[o]), "k.", ms=3, label="data")
        ax.set_ylabel(f"|{name}| (m/N)")
        ax.legend(fontsize=7)
        ax = axes[2 * j + 1]
        scale = _residual_scale(run, g, pred)
        center = np.median(pred, axis=0)
        for part, c, lab in ((np.real, "C1", "real"), (np.imag, "C2", "imag")):
            band = np.quantile(part(pred - center), [0.05, 0.95], axis=0) / scale
            ax.fill_between(f, band[0], band[1], color=c, alpha=0.2)
            ax.plot(f, part(run.observed[o] - center) / scale, ".", color=c, ms=3, label=f"{lab} residual")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel(
            "residual / (g/sqrt2)"
            if run.attrs.get("noise_kind", "receptance") == "receptance"
            else "residual / (g s_k/sqrt2)"
        )
        ax.legend(fontsize=7, ncol=2)
    axes[-1].set_xlabel("frequency (Hz)")
    return fig


def plot_prior_predictive(pp: PriorPredictive, outputs: Sequence[str] = ("drive",)) -> Figure:
    """Prior predictive bands of ``|H|`` per output, with the data when the result carries them."""
    missing = [o for o in outputs if o not in pp.outputs]
    if missing:
        raise DataError(f"outputs {missing} are not in the prior predictive result (have {list(pp.outputs)[:3]} ...)")
    fig = Figure(figsize=(9, 3.0 * len(outputs)), layout="constrained")
    axes = fig.subplots(len(outputs), 1, squeeze=False)[:, 0]
    n = pp.levels.size
    for ax, name in zip(axes, outputs, strict=True):
        o = pp.outputs.index(name)
        for k in range(n // 2):
            lo, hi = pp.bands[k, o], pp.bands[n - 1 - k, o]
            ax.fill_between(
                pp.frequency_hz,
                lo,
                hi,
                color="C0",
                alpha=0.15 + 0.15 * k,
                label=f"prior predictive {100 * pp.levels[k]:g}-{100 * pp.levels[n - 1 - k]:g} %",
            )
        ax.set_yscale("log")
        if pp.observed is not None:
            ax.plot(pp.frequency_hz, np.abs(pp.observed[o]), "k.", ms=3, label="data")
        ax.set_ylabel(f"|{name}|")
        ax.legend(fontsize=7)
    title = f"{pp.n_draws} prior draws"
    if np.isfinite(pp.inside):
        title += f"; {100 * pp.inside:.1f} % of the data inside the outer band"
    axes[0].set_title(title, fontsize=9)
    axes[-1].set_xlabel("frequency (Hz)")
    return fig


def plot_modal_posterior(
    modal: ModalPosterior,
    table4_percent: ArrayLike | None = None,
    tool_errors_percent: Mapping[str, ArrayLike] | None = None,
    reference_label: str = "reference",
) -> Figure:
    """Posterior spread of the damping ratios and frequencies per mode.

    Parameters
    ----------
    modal : ModalPosterior
    table4_percent : (n_modes,) array_like, optional
        The paper's Table 4 column of the case (damping in %), drawn as markers.
    tool_errors_percent : mapping of str to (n_modes,) array_like, optional
        Relative damping errors (%) of modal-analysis tools, drawn against the
        posterior's relative spread (e.g. the paper's ME'scope/SDT maxima, or our
        identification results).
    reference_label : str
        What the reference modes are (``"truth"``, ``"posterior mean"``), for the legend.
    """
    z = modal.damping_ratio * 100
    f = modal.frequency_hz
    n = z.shape[1]
    modes = np.arange(1, n + 1)
    fig = Figure(figsize=(10, 8), layout="constrained")
    ax1, ax2, ax3 = fig.subplots(3, 1)
    q = np.quantile(z, [0.025, 0.5, 0.975], axis=0)
    fixed_point = modal.method != "exact poles"
    label = "posterior 95 % (fixed point)" if fixed_point else "posterior 95 % (exact poles)"
    ax1.errorbar(modes, q[1], yerr=[q[1] - q[0], q[2] - q[1]], fmt="o", ms=3, capsize=3, label=label)
    ze = modal.exact_damping_ratio * 100
    if fixed_point and np.all(np.isfinite(ze)):
        ax1.plot(modes + 0.2, np.median(ze, axis=0), "s", ms=3, color="C2", label="exact poles (median)")
    ref = modal.reference.damping_ratio * 100
    ax1.plot(modes, ref, "_", ms=12, color="C3", label=f"reference ({reference_label})")
    if table4_percent is not None:
        ax1.plot(modes - 0.2, np.asarray(table4_percent, dtype=float), "x", color="k", label="paper Table 4")
    ax1.set_yscale("log")
    ax1.set_ylabel("damping ratio (%)")
    ax1.set_xlabel("mode")
    ax1.legend(fontsize=7)
    rel_sd = 100 * z.std(axis=0, ddof=1) / np.abs(z.mean(axis=0))
    ax2.semilogy(modes, rel_sd, "o-", label="posterior SD of damping (relative)")
    ax2.semilogy(
        modes, 100 * f.std(axis=0, ddof=1) / f.mean(axis=0), "s-", label="posterior SD of frequency (relative)"
    )
    for k, (name, err) in enumerate((tool_errors_percent or {}).items()):
        e = np.abs(np.asarray(err, dtype=float))
        if e.size == n:
            ax2.semilogy(modes, e, "^--", color=f"C{k + 3}", label=f"{name} |damping error|")
        elif e.size == 1:
            ax2.axhline(float(e[0]), color=f"C{k + 3}", ls="--", lw=0.8, label=f"{name} max |damping error|")
        else:
            raise ParameterError(f"tool_errors_percent[{name!r}] has {e.size} values, expected {n} (per mode) or 1")
    ax2.set_ylabel("relative posterior SD (%)")
    ax2.set_xlabel("mode")
    ax2.legend(fontsize=7)
    ax3.boxplot(
        [(f[:, r] / modal.reference.frequency_hz[r] - 1) * 1e6 for r in range(n)], positions=modes, showfliers=False
    )
    ax3.set_ylabel("frequency - reference (ppm)")
    ax3.set_xlabel("mode")
    for ax in (ax1, ax2, ax3):
        ax.set_xticks(modes)
        ax.set_xlim(0.4, n + 0.6)
    if np.any(modal.swaps):
        fig.suptitle(
            f"{int(np.sum(modal.swaps))} of {modal.n_draws} draws reorder modes (labels kept by MAC)", fontsize=9
        )
    return fig


def plot_fine_grid(
    bands: FineGridBands,
    run: RunData,
    recording: tuple[ArrayLike, ArrayLike, Sequence[str]] | None = None,
) -> Figure:
    """The model's ``|H|`` on a fine grid (posterior 5-95 % band and median) over the data, one panel per output.

    Parameters
    ----------
    bands : FineGridBands
    run : RunData
        Its lines (the ones the posterior was computed from) are drawn as points.
    recording : (frequency_hz, H, labels), optional
        The recording's own lines (receptances), drawn as a thin grey line.
    """
    n = len(bands.outputs)
    fig = Figure(figsize=(9, 3.2 * n), layout="constrained")
    axes = fig.subplots(n, 1, squeeze=False)[:, 0]
    for ax, name in zip(axes, bands.outputs, strict=True):
        o = bands.outputs.index(name)
        if recording is not None and name in recording[2]:
            f_rec, h_rec = np.asarray(recording[0]), np.asarray(recording[1])
            ax.semilogy(f_rec, np.abs(h_rec[list(recording[2]).index(name)]), color="0.6", lw=0.5, label="recording")
        ax.fill_between(
            bands.frequency_hz, bands.bands[0, o], bands.bands[2, o], color="C0", alpha=0.35, label="model 5-95 %"
        )
        ax.semilogy(bands.frequency_hz, bands.bands[1, o], color="C0", lw=0.7, label="model median")
        if name in run.outputs:
            ax.semilogy(run.frequency_hz, np.abs(run.observed[run.outputs.index(name)]), "k.", ms=4, label="lines used")
        ax.set_ylabel(f"|{name}| (m/N)")
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_title(
        f"Model on {bands.frequency_hz.size} lines ({bands.n_draws} posterior draws) over the {run.frequency_hz.size} "
        "lines of the posterior",
        fontsize=9,
    )
    axes[-1].set_xlabel("frequency (Hz)")
    return fig
