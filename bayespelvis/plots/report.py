"""The report of a sampling run: figures, the R-hat/ESS table and an index page with a summary."""

from __future__ import annotations

import html
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bayespelvis.bayes.modal_posterior import ModalPosterior
from bayespelvis.bayes.prior_predictive import PriorPredictive
from bayespelvis.bayes.runs import RunData
from bayespelvis.io.files import save_figure, write_text
from bayespelvis.plots.bayes import (
    plot_corner,
    plot_modal_posterior,
    plot_ppc,
    plot_prior_predictive,
    plot_rank,
    plot_trace,
)

__all__ = ["parameter_table", "summary_paragraph", "write_report"]


def parameter_table(run: RunData) -> list[dict[str, object]]:
    """Posterior mean, SD, 99.7 % interval, truth and z-score ``(truth - mean) / sd``, R-hat and ESS per parameter."""
    flat = run.flat()
    diag = {row["parameter"]: row for row in run.attrs.get("diagnostics", [])}
    truth = run.truth
    rows = []
    for i, n in enumerate(run.names):
        x = flat[:, i]
        d = diag.get(n, {})
        row: dict[str, object] = {
            "parameter": n,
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
            f", g = {float(run.attrs['noise_g']):.3e} m/N"
            if np.isfinite(float(run.attrs.get("noise_g", np.nan)))
            else ""
        )
        + f". Relative posterior SDs of the physical parameters range from {min(rel):.1e} to {max(rel):.1e}.",
    ]
    if run.truth is not None:
        z = np.array([float(r["z"]) for r in rows])  # type: ignore[arg-type]
        text.append(
            f"Against the known truth: |z| <= {np.max(np.abs(z)):.2f}; {int(np.sum(np.abs(z) > 1.96))} of {z.size} "
            "truths lie outside their central 95 % interval."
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
            f"Through the fixed-point solver ({modal.n_draws} draws), the damping ratios have relative posterior SDs "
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
) -> Path:
    """Write the figures, ``diagnostics.md`` and ``index.html`` / ``index.md`` into ``out``; returns the index."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    figures = {
        "corner.png": ("Corner plot", plot_corner(run)),
        "trace.png": ("Traces", plot_trace(run)),
        "rank.png": ("Rank plots", plot_rank(run)),
        "ppc.png": ("Posterior predictive", plot_ppc(run, outputs)),
    }
    if prior_check is not None:
        figures["prior_predictive.png"] = ("Prior predictive", plot_prior_predictive(prior_check, outputs))
    if modal is not None:
        figures["modal.png"] = ("Modal posteriors", plot_modal_posterior(modal, table4_percent=table4_percent))
    for name, (_, fig) in figures.items():
        save_figure(fig, d / name, dpi=110)
    rows = parameter_table(run)
    cols = list(rows[0])
    md = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        md.append("| " + " | ".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in r.values()) + " |")
    table = "\n".join(md)
    write_text(d / "diagnostics.md", table + "\n")
    summary = summary_paragraph(run, modal)
    index_md = [f"# Posterior report: {Path(run.path).name}", "", summary, "", "## Parameters", "", table, ""]
    for name, (title, _) in figures.items():
        index_md += [f"## {title}", "", f"![{title}]({name})", ""]
    write_text(d / "index.md", "\n".join(index_md))
    body = [f"<h1>Posterior report: {html.escape(Path(run.path).name)}</h1>", f"<p>{html.escape(summary)}</p>"]
    body.append("<h2>Parameters</h2><table border='1' cellspacing='0' cellpadding='3'><tr>")
    body.append("".join(f"<th>{html.escape(c)}</th>" for c in cols) + "</tr>")
    for r in rows:
        body.append(
            "<tr>"
            + "".join(
                f"<td>{v:.6g}</td>" if isinstance(v, float) else f"<td>{html.escape(str(v))}</td>" for v in r.values()
            )
            + "</tr>"
        )
    body.append("</table>")
    for name, (title, _) in figures.items():
        body.append(f"<h2>{html.escape(title)}</h2><img src='{name}' style='max-width:100%'>")
    write_text(
        d / "index.html",
        "<!doctype html><html><head><meta charset='utf-8'><title>bayespelvis report</title></head><body>"
        + "\n".join(body)
        + "</body></html>\n",
    )
    return d / "index.html"
