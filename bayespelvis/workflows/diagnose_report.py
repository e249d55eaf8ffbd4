"""The report page of a diagnosis: the verdict, the tests behind it, the maps, the candidates, the modes.

:func:`write_diagnosis_report` writes ``index.html`` and its figures
(:mod:`bayespelvis.plots.diagnose`) into a folder, every file atomically
(:mod:`bayespelvis.io.files`). The page is written for a person who has not read
the code: each section says what the number means and which threshold it is
held against.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import numpy as np

from bayespelvis._format import format_sd, format_with_sd
from bayespelvis.diagnose.select import LOG_BF_THRESHOLD, Refit
from bayespelvis.frf.data import KIND_UNITS
from bayespelvis.io.files import REPORT_TITLE, output_folder, save_figure, write_text
from bayespelvis.workflows.diagnose import SKIPPED_LATER_REFITS, Diagnosis

__all__ = ["verdict_paragraph", "write_diagnosis_report"]

_STYLE = (
    "body{font-family:sans-serif;max-width:1200px;margin:1em auto;line-height:1.4}"
    "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #999;padding:2px 6px;text-align:right}"
    "th{background:#eee}td.l,th.l{text-align:left}.verdict{font-size:1.3em;padding:0.4em;border:2px solid #333}"
    "img{max-width:100%}"
)


_G_SOURCES = {
    "file": "the recording file (the UFF ID line's g=)",
    "consistency combinations": "the consistency combinations (the file states no g)",
}


def _e(text: object) -> str:
    return html.escape(str(text))


def _g(x: float | None, fmt: str = ".3g") -> str:
    return "-" if x is None or not np.isfinite(x) else format(x, fmt)


def _units(refit: Refit) -> dict[str, str]:
    p = refit.model.parameters
    return {n: ("" if p.units()[p.index(n)] == "1" else p.units()[p.index(n)]) for n in refit.added}


def _at_bound(refit: Refit, name: str, mean: float) -> bool:
    """Whether the MAP lies on its prior's bound (within 1e-4 of the support), where Laplace is no interval."""
    prior = refit.model.spec.parameter(name).prior
    if prior is None:
        return False
    lo, hi = prior.support()
    width = hi - lo if np.isfinite(hi - lo) else max(abs(mean), 1.0)
    return bool(min(abs(mean - lo), abs(hi - mean)) <= 1e-4 * width)


def _added_text(refit: Refit) -> str:
    """Each added parameter: MAP and Laplace SD, or MAP and its profile interval where the Laplace one is not."""
    units = _units(refit)
    out = []
    for n, (m, s) in refit.added.items():
        u = f" {units[n]}" if units[n] else ""
        iv = refit.interval(n)
        text = f"{n} = {m:.5g} +- {s:.2g}{u}"
        if iv.method == "profile":
            text = f"{n} = {m:.5g}{u} (MAP; 99.7 % profile interval {iv.lower:.4g} to {iv.upper:.4g})"
        out.append(text + (" (at its prior bound)" if _at_bound(refit, n, m) else ""))
    return ", ".join(out)


def verdict_paragraph(result: Diagnosis) -> str:
    """What the verdict means, in one paragraph (plain text).

    Parameters
    ----------
    result : Diagnosis

    Returns
    -------
    str
        The verdict, the p-value against the stated false-alarm rate, and for a named candidate its
        parameters, Bayes factor and the misfit before and after; for ``unexplained`` why no candidate was named;
        and the optional steps the time budget left out, when it did.
    """
    text = _verdict_text(result)
    if result.skipped:
        text += (
            f" The time budget of {result.time_budget_s:g} s was spent before these optional steps, which did not run:"
            f" {', '.join(result.skipped)}; more time (--time-budget) may change the verdict."
        )
    return text


def _verdict_text(result: Diagnosis) -> str:
    first = result.rounds[0]
    det = first.detection
    chi_before, chi_after = first.baseline.chi2_per_dof(), result.final.chi2_per_dof()
    if result.verdict == "none":
        return (
            f"Nothing is missing: the model {result.final.model.spec.name!r} explains the recording to the noise. "
            f"The detection's p-value {det.p_value:.3g} is above the stated false-alarm rate {det.alpha:g} "
            f"(a recording the model explains is called clean with probability at least {1 - det.alpha:g}); "
            f"chi^2 per degree of freedom {chi_before:.4g} (1 for noise alone)."
        )
    if result.verdict == "unexplained":
        where = ", ".join(first.map.hot_channels()[:6]) or "no single channel"
        strong = sorted(
            (r for r in first.refits if r.log_bayes_factor_decision > LOG_BF_THRESHOLD),
            key=lambda r: -r.log_bayes_factor_decision,
        )
        why = (
            f"{len(strong)} of the {len(first.refits)} refitted candidates reach the Bayes-factor threshold (best: "
            f"{strong[0].candidate.family}, log B = {strong[0].log_bayes_factor_decision:.4g}), but none brings the "
            "misfit back to the noise (omnibus test of its fit), so none is named"
            if strong
            else f"none of the {len(first.refits)} refitted candidates reaches the Bayes-factor threshold"
        )
        causes = (
            "Optional steps that can find a candidate's better fit were skipped for time (below): run again with more"
            " time before reading this as physics outside the library."
            if result.skipped
            else "Physics outside the library, several effects at once, or a recording problem are the likely causes."
        )
        return (
            f"The recording disagrees with the model (p = {det.p_value:.3g} < {det.alpha:g}), but no candidate of "
            f"the library explains the misfit: {why}. The misfit is located in {where} (residual map below); "
            f"chi^2 per degree of freedom {chi_before:.4g} (1 for noise alone). " + causes
        )
    accepted = [rd.accepted for rd in result.rounds if rd.accepted is not None]
    names = " then ".join(f"{r.candidate.family} ({r.candidate.label}; {_added_text(r)})" for r in accepted)
    remaining = result.rounds[-1].detection.detected and result.rounds[-1].accepted is None
    return (
        f"The model misses {names}. The recording disagrees with the model (p = {det.p_value:.3g} < {det.alpha:g}); "
        f"with the candidate added, its evidence is stronger by log B = "
        f"{accepted[0].log_bayes_factor_decision:.3g} (threshold {LOG_BF_THRESHOLD:.2f}, 20:1) and the misfit falls "
        f"from chi^2/dof {chi_before:.4g} to {chi_after:.4g} (1 for noise alone)"
        + (", back to the noise." if not remaining else "; a misfit remains" + _remaining_why(result) + ".")
    )


def _remaining_why(result: Diagnosis) -> str:
    """Why the misfit that remains after the named candidates is not explained (the end of a sentence)."""
    if SKIPPED_LATER_REFITS in result.skipped:
        return ", whose candidates were not refitted for want of time"
    return " that no further candidate explains"


def _detection_table(result: Diagnosis) -> str:
    rows = []
    for k, rd in enumerate(result.rounds, start=1):
        d = rd.detection
        rows.append(
            f"<tr><td>{k}</td><td class='l'>{_e(rd.baseline.model.spec.name)}</td><td>{_g(d.p_value)}</td>"
            f"<td>{_g(d.p_omnibus)}</td><td>{_g(d.p_scores)}</td><td>{d.chi2_per_dof:.5g}</td>"
            f"<td>{rd.baseline.dof}</td><td>{'yes' if d.detected else 'no'}</td>"
            f"<td class='l'>{_e(rd.accepted.candidate.family if rd.accepted else '-')}</td></tr>"
        )
    return (
        "<table><tr><th>round</th><th class='l'>model</th><th>p (decision)</th><th>p omnibus</th>"
        "<th>p scores (min-p)</th><th>chi2/dof</th><th>dof</th><th>detected</th><th class='l'>accepted</th></tr>"
        + "".join(rows)
        + "</table>"
    )


def _consistency_section(result: Diagnosis) -> str:
    c = result.consistency
    if not c.available:
        return "<p>Not available: the outputs do not over-determine the model's dofs.</p>"
    labels = result.final.data.labels
    share = (
        f"; the largest share of it ({100 * c.channel_share[c.worst_channel]:.0f} %) is explained by a change of "
        f"channel {_e(labels[c.worst_channel])}"
        if 0 <= c.worst_channel < len(labels)
        else ""
    )
    if np.isfinite(c.p_value):
        verdict = (
            "the measurement chain is not what the model says (a gain, direction or delay on one channel)"
            if c.p_value < result.rounds[0].detection.alpha
            else "consistent: no sign of a measurement-chain error"
        )
        test = f"statistic {c.statistic:.6g} on {c.dof} complex combinations, p = {c.p_value:.3g}: {verdict}"
    else:
        test = "no p-value (the noise amplitude was estimated from these combinations)"
    return (
        f"<p>Per line, {c.n_null} combinations of the outputs lie in the left null space of the output map: "
        "no mass, stiffness or damping can excite them, so they hold noise only when the measurement chain is "
        "what the model says (structural physics left out stays invisible here). "
        f"{_e(test)}. Noise amplitude from them: g = {_g(c.g_estimate, '.4e')} {_e(_g_unit(result))}{share}.</p>"
    )


def _g_unit(result: Diagnosis) -> str:
    """Unit of the noise amplitude g: that of the model file's ``noise_kind`` (m/N for receptance noise)."""
    return KIND_UNITS[result.final.model.spec.noise_kind]


def _candidate_table(result: Diagnosis) -> str:
    out = []
    for k, rd in enumerate(result.rounds, start=1):
        refits = {r.candidate.family: r for r in rd.refits}
        rows = []
        for fam in _ranked(rd):
            r = refits.get(fam)
            best = rd.where(fam)
            mark = " (accepted)" if rd.accepted is not None and rd.accepted.candidate.family == fam else ""
            rows.append(
                f"<tr><td class='l'>{_e(fam + mark)}</td><td class='l'>{_e(best.label)}</td>"
                f"<td>{_g(rd.family_p[fam])}</td>"
                f"<td>{_g(None if r is None else r.log_bayes_factor, '.2f')}</td>"
                f"<td>{_g(None if r is None else r.log_bayes_factor_importance, '.2f')}</td>"
                f"<td>{_g(None if r is None else r.log_bayes_factor_nested, '.2f')}</td>"
                f"<td>{_g(None if r is None else r.log_bayes_factor_2x, '.2f')}</td>"
                f"<td class='l'>{_e(_added_text(r)) if r is not None else 'not refitted'}</td>"
                f"<td class='l'>{_e(rd.rejected.get(fam, ''))}</td></tr>"
            )
        out.append(
            f"<h3>Round {k} ({_e(rd.baseline.model.spec.name)})</h3><table><tr><th class='l'>candidate</th>"
            "<th class='l'>where (strongest sub-candidate)</th><th>score p (family-wise)</th><th>log B (Laplace)</th>"
            "<th>log B (importance sampling)</th><th>log B (nested sampling)</th><th>log B, prior width x 2</th>"
            "<th class='l'>added parameters (MAP +- Laplace SD, or MAP and 99.7 % profile interval; SI)</th>"
            "<th class='l'>not accepted because</th></tr>" + "".join(rows) + "</table>"
        )
    return "".join(out)


def _pm(row: dict[str, Any], key: str, sd_key: str, factor: float = 1.0) -> str:
    """``value +- sd`` of a modal-table row (``factor`` x both), the value's digits matched to the SD."""
    v, sd = row.get(key), row.get(sd_key)
    if v is None:
        return "-"
    if sd is None or not sd > 0:
        return f"{factor * v:.4f}"
    return f"{format_with_sd(factor * v, factor * sd)} &plusmn; {format_sd(factor * sd)}"


def _modal_table(modes: dict[str, Any]) -> str:
    if "error" in modes:
        return f"<p>Not computed: {_e(modes['error'])}.</p>"
    if not modes or not modes.get("before"):
        return "<p>Skipped (<code>--no-identify</code>).</p>"
    after = {row["mode"]: row for row in modes.get("after", [])}
    rows = []
    for b in modes["before"]:
        a = after.get(b["mode"], {})
        rows.append(
            f"<tr><td>{b['mode']}</td><td>{_pm(b, 'model_frequency_hz', 'model_frequency_sd_hz')}</td>"
            f"<td>{_pm(a, 'model_frequency_hz', 'model_frequency_sd_hz')}</td>"
            f"<td>{_g(b['frequency_model_minus_identified_pct'], '.4f')}</td>"
            f"<td>{_g(a.get('frequency_model_minus_identified_pct'), '.4f')}</td>"
            f"<td>{_pm(b, 'model_damping_ratio', 'model_damping_ratio_sd', 100.0)}</td>"
            f"<td>{_pm(a, 'model_damping_ratio', 'model_damping_ratio_sd', 100.0)}</td>"
            f"<td>{_g(b['damping_model_minus_identified_pct'], '.3f')}</td>"
            f"<td>{_g(a.get('damping_model_minus_identified_pct'), '.3f')}</td>"
            f"<td>{_g(b['mac'], '.4f')}</td><td>{_g(a.get('mac'), '.4f')}</td></tr>"
        )
    return (
        f"<p>{modes.get('identified', '?')} modes identified in the recording (PolyMAX at its defaults), compared "
        "with the model's modes at the baseline fit (before) and at the final fit (after); '-' where no identified "
        "mode pairs with the model's. The model's values are given +- one SD of the fit's Gaussian (Laplace) "
        "approximation, drawn through the modal solver. The differences are of the model against the identified "
        "mode, in % of the identified value.</p><table><tr><th>mode</th><th>f before (Hz)</th><th>f after (Hz)</th>"
        "<th>df before (%)</th><th>df after (%)</th><th>zeta before (%)</th><th>zeta after (%)</th>"
        "<th>d zeta before (%)</th><th>d zeta after (%)</th><th>MAC before</th><th>MAC after</th></tr>"
        + "".join(rows)
        + "</table>"
    )


def _bands_text(bands: list[list[float]]) -> str:
    return ", ".join(f"{lo:.4g}-{hi:.4g} Hz" for lo, hi in bands) or "none"


def _ranked(rd: Any) -> list[str]:
    """Families in the workflow's order: family-wise p-value, then the larger statistic first."""
    return sorted(rd.family_p, key=lambda f: (rd.family_p[f], -float(rd.screen.statistic[rd.screen.best_of(f)])))


def _lines_text(result: Diagnosis) -> str:
    f = result.final.data.frequency_hz
    step = float(np.median(np.diff(f))) if f.size > 1 else float("nan")
    return (
        f"{result.lines} lines, {f[0]:.4g}-{f[-1]:.4g} Hz every {step:.4g} Hz (every k-th line of the recording, "
        f"{result.final.data.n_out} channels, receptances)"
    )


def write_diagnosis_report(result: Diagnosis, out: str | Path) -> Path:
    """Write ``index.html`` and its figures into ``out`` (created if needed); returns the page's path.

    Parameters
    ----------
    result : Diagnosis
    out : str or path-like
        The folder.

    Returns
    -------
    Path
        ``out/index.html``.
    """
    from bayespelvis.plots.diagnose import plot_added_parameters, plot_candidates, plot_modal_table, plot_residual_map

    d = Path(out)
    output_folder(d)
    first = result.rounds[0]
    det = first.detection
    after_map = result.final_map
    figures: dict[str, str] = {}

    def save(name: str, fig: Any) -> None:
        save_figure(fig, d / name, "report figure", dpi=110)
        figures[name] = name

    if after_map is None or after_map is first.map:  # nothing was added: one map, the baseline's
        save("residual_map.png", plot_residual_map(first.map, titles=("baseline fit (= final fit)",)))
    else:
        save(
            "residual_map.png", plot_residual_map(first.map, after_map, ("before (baseline fit)", "after (final fit)"))
        )
    accepted = [rd.accepted for rd in result.rounds if rd.accepted is not None]
    save(
        "candidates.png",
        plot_candidates(
            first.family_p, first.refits, det.alpha, accepted=accepted[0].candidate.family if accepted else None
        ),
    )
    shown = accepted or [r for r in first.refits if r.added]
    if shown:
        save("added_parameters.png", plot_added_parameters(shown))
    if result.modes and result.modes.get("before"):
        save("modes.png", plot_modal_table(result.modes))
    rec = result.to_json()
    m = rec["mismatch"]
    source = result.final.data.meta.get("source", "the recording")
    chi_before, chi_after = rec["improvement"]["chi2_per_dof_before"], rec["improvement"]["chi2_per_dof_after"]
    body = [
        f"<h1>Diagnosis of {_e(Path(str(source)).name)} against {_e(first.baseline.model.spec.name)}</h1>",
        f"<p class='verdict'>Missing physics: <b>{_e(result.verdict)}</b></p>",
        f"<p>{_e(verdict_paragraph(result))}</p>",
        "<h2>Is there a mismatch?</h2>",
        f"<p>Stated false-alarm rate {det.alpha:g}: the mismatch is declared when the omnibus misfit "
        "<code>||r||^2</code> or the score tests (min-p over the candidate families, each family's largest "
        "statistic given a share of the level) are improbable under Eq. 8 noise "
        f"at the fit (p below alpha / 2 = {det.alpha / 2:g} each, Bonferroni; the null from a parametric bootstrap "
        f"of {first.null.omnibus.size} draws of Eq. 8 noise, linearised about the fit). "
        f"First round: <b>{'detected' if det.detected else 'not detected'}</b>, p = {det.p_value:.3g} "
        f"(omnibus {det.p_omnibus:.3g}, scores {det.p_scores:.3g}).</p>",
        _detection_table(result),
        "<h2>Consistency test (model-free)</h2>",
        _consistency_section(result),
        "<h2>Where: the residual map</h2>",
        "<p>Standardised misfit per channel and band (each model mode's half-power band, the gaps between), "
        f"its null moments from the same bootstrap; cells outlined are discoveries at false-discovery rate "
        f"{first.map.q:g} (Benjamini-Hochberg). Before: the baseline fit; after: the final fit.</p>",
        f"<p>Channels with discoveries (before): {_e(', '.join(m['channels']) or 'none')}.<br>"
        f"Bands with discoveries (before): {_e(_bands_text(m['bands_hz']))}.</p>",
        "<img src='residual_map.png' alt='residual map'>",
        "<h2>Which physics: the candidates</h2>",
        "<p>Each candidate family is screened by a score (Lagrange-multiplier) test at the fit, the baseline "
        "parameters refitted, its p-value family-wise over the family's sub-candidates (grids of points, "
        "frequencies, channels) by the same bootstrap; families with p below alpha / 2 are refitted (at most "
        f"{len(first.refits) or 'a few'}) and weighed by their Laplace evidence against the baseline. A candidate "
        f"is accepted when log B exceeds {LOG_BF_THRESHOLD:.2f} (= log 20, 'strong') and its fit passes the omnibus "
        "test again; doubling the prior width of its k added parameters (uniform priors) lowers log B by k log 2 "
        "(column 'prior width x 2').</p>",
        _candidate_table(result),
        "<img src='candidates.png' alt='candidates'>",
    ]
    if "added_parameters.png" in figures:
        which = "accepted" if accepted else "refitted (none accepted)"
        body += [
            f"<h2>Added parameters ({which})</h2>",
            "<p>Laplace posterior (Gaussian with the MAP and the SD of the inverse Hessian) over the prior's "
            "support from the extended model file.</p>",
            "<img src='added_parameters.png' alt='added parameters'>",
        ]
    body += [
        "<h2>Fit before and after</h2>",
        f"<p>chi^2 per degree of freedom: {chi_before:.5g} before, {chi_after:.5g} after (1 for noise alone; "
        f"{result.final.dof} degrees of freedom after).</p>",
        "<h2>Modes before and after</h2>",
        _modal_table(result.modes),
    ]
    if "modes.png" in figures:
        body.append("<img src='modes.png' alt='modes'>")
    body += [
        "<h2>Noise and data</h2>",
        f"<p>Eq. 8 noise amplitude g = {result.g:.4e} {_e(_g_unit(result))}, from "
        f"{_e(_G_SOURCES.get(result.g_source, result.g_source))} "
        "(never from the misfit, which would hide the misfit). Lines used: "
        f"{_e(_lines_text(result))}.</p>",
    ]
    page = (
        f"<!doctype html><html><head><meta charset='utf-8'>{REPORT_TITLE} diagnosis</title>"
        f"<style>{_STYLE}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
    return write_text(d / "index.html", page, "report page")
