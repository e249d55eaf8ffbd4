"""The report of a sampling run: figures, the parameter and mode tables and an index page with a summary.

Written for a person: every value with its SI unit and as many digits as its
posterior SD supports (two significant digits of the SD), ``z`` defined where
it is shown, the joint (Mahalanobis) position of the truth beside the count of
truths outside their intervals, a table of the modes with their intervals, and
the model drawn on the fine grid over the data.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bayespelvis._format import format_sd as _sd_text
from bayespelvis._format import format_with_sd
from bayespelvis.bayes.checks import coverage
from bayespelvis.bayes.fine_grid import FineGridBands
from bayespelvis.bayes.modal_posterior import ModalPosterior
from bayespelvis.bayes.prior_predictive import PriorPredictive
from bayespelvis.bayes.runs import RunData
from bayespelvis.errors import first_line
from bayespelvis.frf.data import KIND_UNITS
from bayespelvis.io.files import REPORT_TITLE, output_folder, save_figure, write_text
from bayespelvis.plots.bayes import (
    plot_corner,
    plot_fine_grid,
    plot_modal_posterior,
    plot_ppc,
    plot_prior_predictive,
    plot_rank,
    plot_trace,
)

__all__ = [
    "Z_DEFINITION",
    "coverage_sentence",
    "format_with_sd",
    "mode_table",
    "parameter_table",
    "summary_paragraph",
    "write_report",
]

#: What the report's ``z`` is (printed under the table).
Z_DEFINITION = (
    "z = (truth - posterior mean) / posterior SD: the distance of the true value from the posterior mean in "
    "posterior SDs; for a calibrated posterior about 95 % of the |z| lie below 1.96."
)


def parameter_table(run: RunData) -> list[dict[str, object]]:
    """Posterior mean, SD, 99.7 % interval, truth and z-score ``(truth - mean) / sd``, R-hat and ESS per parameter.

    Values in SI units (``unit``), unrounded (the writers round them to the SD).
    """
    flat = run.flat()
    diag = {row["parameter"]: row for row in run.attrs.get("diagnostics", [])}
    truth = run.truth
    rows = []
    for i, n in enumerate(run.names):
        x = flat[:, i]
        d = diag.get(n, {})
        row: dict[str, object] = {
            "parameter": n,
            "unit": run.units[i],
            "mean": float(x.mean()),
            "sd": float(x.std(ddof=1)),
            "q0.0015": float(np.quantile(x, 0.0015)),
            "q0.9985": float(np.quantile(x, 0.9985)),
            "r_hat": float(d.get("r_hat_nested", np.nan)),
            "r_hat_walkers": float(d.get("r_hat", np.nan)),
            "ess_bulk": float(d.get("ess_bulk", np.nan)),
            "ess_tail": float(d.get("ess_tail", np.nan)),
        }
        if truth is not None:
            row["truth"] = float(truth[i])
            # the same sign as bayespelvis.bayes.checks.coverage: (truth - mean) / sd
            row["z"] = float((truth[i] - x.mean()) / x.std(ddof=1)) if x.std() > 0 else float("nan")
        rows.append(row)
    return rows


def _col(rows: list[dict[str, object]], key: str) -> list[float]:
    return [float(r[key]) for r in rows]  # type: ignore[arg-type]


def _display_rows(rows: list[dict[str, object]]) -> tuple[list[str], list[list[str]]]:
    """Header and text cells of the parameter table: values rounded to their SD, units, z, R-hat, ESS."""
    truth = "truth" in rows[0]
    header = ["parameter", "unit", "mean", "SD", "99.7 % interval"]
    header += ["truth", "z"] if truth else []
    header += ["R-hat", "ESS bulk", "ESS tail"]
    cells = []
    for r in rows:
        sd = float(r["sd"])  # type: ignore[arg-type]
        lo, hi = (format_with_sd(float(r[k]), sd) for k in ("q0.0015", "q0.9985"))  # type: ignore[arg-type]
        row = [str(r["parameter"]), str(r["unit"]) or "-", format_with_sd(float(r["mean"]), sd), _sd_text(sd)]  # type: ignore[arg-type]
        row.append(f"[{lo}, {hi}]")
        if truth:
            row += [format_with_sd(float(r["truth"]), sd), f"{float(r['z']):+.2f}"]  # type: ignore[arg-type]
        row += [f"{float(r['r_hat']):.4f}", f"{float(r['ess_bulk']):.0f}", f"{float(r['ess_tail']):.0f}"]  # type: ignore[arg-type]
        cells.append(row)
    return header, cells


def coverage_sentence(run: RunData) -> str:
    """Where the truth lies in the posterior, jointly and per parameter ("" when the truth is not known).

    The joint statistic is the squared Mahalanobis distance ``d^2 = (t - m)^T S^-1 (t - m)`` of the truth
    ``t`` from the posterior mean ``m`` under the posterior covariance ``S``, which for a calibrated
    Gaussian posterior follows chi-square with one degree of freedom per parameter.
    """
    if run.truth is None:
        return ""
    from scipy import stats

    try:
        cov = coverage(run.flat(), run.truth, run.names)
    except np.linalg.LinAlgError:  # a covariance of draws that do not vary in some direction
        return "The truth's place in the posterior is not computed: the draws' covariance is singular."
    n = len(run.names)
    bound = float(stats.chi2.ppf(0.999, n))
    verdict = "inside" if cov.mahalanobis2 <= bound else "OUTSIDE"
    outside = int(np.sum(cov.outside95))
    return (
        f"Jointly, the truth lies at squared Mahalanobis distance d^2 = {cov.mahalanobis2:.1f} from the posterior "
        f"mean (chi-square with {n} degrees of freedom: p = {cov.p_value:.3g}; {verdict} the 99.9 % bound "
        f"{bound:.1f}); per parameter, {outside} of {n} truths lie outside their central 95 % interval "
        f"(about {0.05 * n:.0f} expected by chance; the parameters' errors are correlated)."
    )


def mode_table(modal: ModalPosterior, truth_known: bool) -> tuple[list[str], list[list[str]]]:
    """Header and cells of the modes table: fixed-point frequency and damping, mean, SD and 95 % interval.

    The reference column holds the modes that label the draws: those of the true parameters when the run
    was given the truth (``truth_known``), else those of the posterior mean.
    """
    ref = "truth" if truth_known else "posterior mean"
    header = ["mode", "frequency (Hz)", "SD (Hz)", "95 % interval (Hz)", f"{ref} (Hz)"]
    header += ["damping (%)", "SD (%)", "95 % interval (%)", f"{ref} (%)"]
    cells = []
    for r in range(modal.frequency_hz.shape[1]):
        row = [str(r + 1)]
        for x, reference in (
            (modal.frequency_hz[:, r], modal.reference.frequency_hz[r]),
            (100 * modal.damping_ratio[:, r], 100 * modal.reference.damping_ratio[r]),
        ):
            sd = float(x.std(ddof=1)) if x.size > 1 else float("nan")
            lo, hi = np.quantile(x, [0.025, 0.975])
            row += [format_with_sd(float(x.mean()), sd), _sd_text(sd)]
            row += [f"[{format_with_sd(float(lo), sd)}, {format_with_sd(float(hi), sd)}]"]
            row += [format_with_sd(float(reference), sd)]
        cells.append(row)
    return header, cells


def _markdown(header: list[str], cells: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(c) + " |" for c in cells]
    return "\n".join(lines)


def _html_table(header: list[str], cells: list[list[str]]) -> str:
    out = ["<table border='1' cellspacing='0' cellpadding='3'><tr>"]
    out.append("".join(f"<th>{html.escape(c)}</th>" for c in header) + "</tr>")
    for row in cells:
        out.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def summary_paragraph(run: RunData, modal: ModalPosterior | None) -> str:
    """One paragraph saying what the run found."""
    rows = parameter_table(run)
    conv = bool(run.attrs.get("converged", 0))
    rel = [
        f / abs(m) for f, m, u in zip(_col(rows, "sd"), _col(rows, "mean"), run.units, strict=True) if u != "1" and m
    ]
    text = [
        f"Sampled {len(run.names)} parameters ({', '.join(run.names[:3])}, ...) with {run.draws.shape[0]} chains "
        f"({len(np.unique(run.ensemble))} ensembles) for {run.attrs.get('n_steps')} steps; "
        f"{'converged' if conv else 'NOT converged'} by the stated criteria "
        f"(max R-hat between ensembles {max(_col(rows, 'r_hat')):.4f}, "
        f"min bulk ESS {min(_col(rows, 'ess_bulk')):.0f}, min tail ESS {min(_col(rows, 'ess_tail')):.0f}).",
        f"Noise model '{run.attrs.get('noise_model')}'"
        + (
            f", g = {float(run.attrs['noise_g']):.3e} {KIND_UNITS[str(run.attrs.get('noise_kind', 'receptance'))]}"
            if np.isfinite(float(run.attrs.get("noise_g", np.nan)))
            else ""
        )
        + f". Relative posterior SDs of the physical parameters range from {min(rel):.1e} to {max(rel):.1e}.",
    ]
    if run.truth is not None:
        z = np.array([float(r["z"]) for r in rows])  # type: ignore[arg-type]
        text.append(f"Against the known truth: |z| <= {np.max(np.abs(z)):.2f} (z defined under the table).")
        text.append(coverage_sentence(run))
    lines = run.meta.get("lines")
    if isinstance(lines, dict):
        text.append(
            f"Computed from {lines.get('n_lines')} of the recording's {lines.get('n_available')} lines "
            f"({lines.get('rule')})."
        )
    if "ppc_p_value" in run.attrs:
        chi2 = float(run.attrs["ppc_chi2_per_dof"])
        p = float(run.attrs["ppc_p_value"])
        if int(run.attrs.get("ppc_flagged", 0)):
            text.append(
                f"MISFIT: the posterior-predictive check rejects the model (residual chi^2/dof {chi2:.3g} against 1 "
                f"for noise alone, p = {p:.3g} < {float(run.attrs['ppc_alpha']):g}); the intervals above are those "
                "of a model that does not explain the data and must not be read as uncertainties of the truth."
            )
        else:
            text.append(f"The posterior-predictive check passes (residual chi^2/dof {chi2:.4f}, p = {p:.3g}).")
    if "prior_predictive_inside" in run.attrs:
        inside = float(run.attrs["prior_predictive_inside"])
        text.append(
            f"Before the data, {100 * inside:.1f} % of the measured points lie inside the prior predictive "
            "99.7 % band"
            + (" (the priors admit the data)." if inside >= 0.9 else ": the priors exclude much of the data.")
        )
    if "meta_start_outside_prior" in run.attrs:
        text.append(
            f"The least-squares optimum lay outside the prior ({run.attrs['meta_start_outside_prior']}): "
            "the posterior is pressed against the prior bounds."
        )
    if modal is not None:
        zr = modal.damping_ratio.std(axis=0, ddof=1) / modal.damping_ratio.mean(axis=0)
        text.append(
            f"Through the {'exact poles' if modal.method == 'exact poles' else 'fixed-point solver'} "
            f"({modal.n_draws} draws), the damping ratios have relative posterior SDs "
            f"{zr.min():.1e} to {zr.max():.1e} (largest for mode {int(np.argmax(zr)) + 1}); "
            f"{int(np.sum(modal.swaps))} draws reorder modes (labels kept by MAC)."
        )
    return " ".join(text)


def write_report(
    run: RunData,
    out: str | Path,
    modal: ModalPosterior | None = None,
    outputs: Sequence[str] = ("drive",),
    table4_percent: np.ndarray | None = None,
    prior_check: PriorPredictive | None = None,
    fine_grid: FineGridBands | None = None,
    recording: tuple[np.ndarray, np.ndarray, Sequence[str]] | None = None,
) -> Path:
    """Write the figures, ``diagnostics.md`` and ``index.html`` / ``index.md`` into ``out``; returns the index.

    Parameters
    ----------
    run : RunData
    out : str or Path
        Folder (created).
    modal : ModalPosterior, optional
        Adds the modal figure and the table of modes with their intervals.
    outputs : sequence of str
        Outputs of the predictive figures.
    table4_percent : (n_modes,) ndarray, optional
        The paper's damping column of the case, in the modal figure.
    prior_check : PriorPredictive, optional
    fine_grid : FineGridBands, optional
        The model on a fine grid (:func:`~bayespelvis.bayes.fine_grid.fine_grid_bands`), drawn over the data.
    recording : (frequency_hz, H, labels), optional
        The recording's own lines (receptances), drawn under ``fine_grid``.
    """
    d = Path(out)
    output_folder(d)
    figures, not_drawn = {}, []
    try:
        figures["corner.png"] = ("Corner plot", plot_corner(run))
    except (ValueError, AssertionError) as exc:  # corner refuses draws without range (walkers that never moved)
        not_drawn.append(f"Corner plot not drawn ({first_line(exc)}): a parameter's draws do not vary.")
    figures |= {
        "trace.png": ("Traces", plot_trace(run)),
        "rank.png": ("Rank plots", plot_rank(run)),
        "ppc.png": ("Posterior predictive (the lines of the posterior)", plot_ppc(run, outputs)),
    }
    if fine_grid is not None:
        figures["fine_grid.png"] = ("The model on the fine grid", plot_fine_grid(fine_grid, run, recording))
    if prior_check is not None:
        figures["prior_predictive.png"] = ("Prior predictive", plot_prior_predictive(prior_check, outputs))
    if modal is not None:
        label = "truth" if "truth_full" in run.meta else "posterior mean"
        fig = plot_modal_posterior(modal, table4_percent=table4_percent, reference_label=label)
        figures["modal.png"] = ("Modal posteriors", fig)
    for name, (_, fig) in figures.items():
        save_figure(fig, d / name, dpi=110)
    header, cells = _display_rows(parameter_table(run))
    notes = ["Values in SI units, rounded to two significant digits of their posterior SD.", *not_drawn]
    if run.truth is not None:
        notes.append(Z_DEFINITION)
    tables = [("Parameters", header, cells, notes)]
    if modal is not None:
        mh, mc = mode_table(modal, "truth_full" in run.meta)
        which = "Exact-pole modes" if modal.method == "exact poles" else "Fixed-point modes (Eqs. 9-15)"
        mode_note = (
            f"{which} of {modal.n_draws} posterior draws; 95 % intervals from the 2.5 and 97.5 % "
            "quantiles; damping ratios in %."
        )
        tables.append(("Modes", mh, mc, [mode_note]))
    write_text(d / "diagnostics.md", _markdown(header, cells) + "\n")
    summary = summary_paragraph(run, modal)
    index_md = [f"# Posterior report: {Path(run.path).name}", "", summary, ""]
    body = [f"<h1>Posterior report: {html.escape(Path(run.path).name)}</h1>", f"<p>{html.escape(summary)}</p>"]
    for title, h, c, n in tables:
        index_md += [f"## {title}", "", _markdown(h, c), "", *[f"{x}  " for x in n], ""]
        body += [f"<h2>{html.escape(title)}</h2>", _html_table(h, c)]
        body += [f"<p>{html.escape(x)}</p>" for x in n]
    for name, (title, _) in figures.items():
        index_md += [f"## {title}", "", f"![{title}]({name})", ""]
        body.append(f"<h2>{html.escape(title)}</h2><img src='{name}' style='max-width:100%'>")
    write_text(d / "index.md", "\n".join(index_md))
    write_text(
        d / "index.html",
        f"<!doctype html><html><head><meta charset='utf-8'>{REPORT_TITLE} report</title></head><body>"
        + "\n".join(body)
        + "</body></html>\n",
    )
    return d / "index.html"
