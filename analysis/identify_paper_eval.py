"""The paper's evaluation (Section 4.3, Figs. 6-9) of our three estimators: 7 cases, noise-free and with Eq. 8 noise.

For each case: 28 receptances x 11001 lines (0-550 Hz, 0.05 Hz), noise as Eq. 8
with ``g = 5e-6 max|alpha|`` over this grid and the fixed seed; PolyMAX + LSFD,
RFP + LSFD (both with independent partner residues, since Eq. 1 has no conjugate
symmetry for f_c > 0) and the pole/residue output-error fit (free partner poles,
started from PolyMAX, modes added where the fit error holds more than noise).
Errors in frequency (%), damping (%) and MAC against the fixed-point modes (the
paper's truth) and the exact poles; errors also in standard deviations.

Run: ``.venv/bin/python analysis/identify_paper_eval.py [--out DIR] [--seed N] [--cases 1 7] [--no-poleres]``.
Writes ``identify_eval.json``, ``identify_tables.md``, ``fig6_8_<method>_<noise>_<truth>.png`` and
``fig7_9_<method>_<noise>.png`` to DIR (default out/analysis/identify).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from bayespelvis.frf.data import simulate
from bayespelvis.identify import polymax, rfp
from bayespelvis.identify.evaluation import ModeComparison, compare, pelvis_truths
from bayespelvis.identify.poleres import poleres
from bayespelvis.identify.results import IdentifiedModes
from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import CASES
from bayespelvis.plots.identify import plot_case_errors, plot_mac_matrices

PAPER = {
    "polymax": "not in the paper (future work)",
    "rfp": "paper tool 1 (ME'scope polynomial): frequency -0.4..+0.6 %, damping up to +13 %, "
    "MAC of modes 15/18 down to 0.4",
    "poleres": "paper tool 2 (SDT output error): frequency up to 0.75 % (mode 8), damping up to 9 % (mode 18), "
    "MAC > 0.99 but mode 10 (0.94)",
}


def run_methods(data: Any, with_poleres: bool) -> dict[str, tuple[IdentifiedModes, float]]:
    out: dict[str, tuple[IdentifiedModes, float]] = {}
    t = time.perf_counter()
    pm = polymax(data, order_max=60, lsfd_partner="independent")
    out["polymax"] = (pm, time.perf_counter() - t)
    t = time.perf_counter()
    out["rfp"] = (rfp(data, order_max=60, lsfd_partner="independent"), time.perf_counter() - t)
    if with_poleres:
        t = time.perf_counter()
        out["poleres"] = (poleres(data, start=pm, partner="free", add_modes=2), time.perf_counter() - t)
    return out


def summary(c: ModeComparison) -> dict[str, Any]:
    def mx(a: np.ndarray) -> float | None:
        return float(np.nanmax(np.abs(a))) if np.any(np.isfinite(a)) else None

    return {
        "found": c.n_found,
        "missing": (np.flatnonzero(~c.found) + 1).tolist(),
        "extra": int(c.extra.size),
        "max_abs_frequency_error_pct": mx(c.frequency_error_pct),
        "max_abs_damping_error_pct": mx(c.damping_error_pct),
        "max_abs_frequency_error_sd": mx(c.frequency_error_sd),
        "max_abs_damping_error_sd": mx(c.damping_error_sd),
        "min_mac": float(np.nanmin(c.mac)) if c.n_found else None,
        "frequency_error_pct": c.frequency_error_pct.tolist(),
        "damping_error_pct": c.damping_error_pct.tolist(),
        "frequency_error_sd": c.frequency_error_sd.tolist(),
        "damping_error_sd": c.damping_error_sd.tolist(),
        "mac": c.mac.tolist(),
    }


def passes_noisy(c: ModeComparison) -> bool:
    """The issue's noisy check: all found, |df| <= 0.05 %, |dz| <= 2 % or 3 SD, MAC >= 0.99."""
    if c.n_found < c.found.size:
        return False
    z_ok = (np.abs(c.damping_error_pct) <= 2.0) | (np.abs(c.damping_error_sd) <= 3.0)
    return bool(np.all(np.abs(c.frequency_error_pct) <= 0.05) and np.all(z_ok) and np.all(c.mac >= 0.99))


def passes_clean(c: ModeComparison) -> bool:
    """The issue's noise-free check: all found, |df| <= 0.01 %, |dz| <= 0.5 %, MAC > 0.999."""
    if c.n_found < c.found.size:
        return False
    return bool(
        np.all(np.abs(c.frequency_error_pct) <= 0.01)
        and np.all(np.abs(c.damping_error_pct) <= 0.5)
        and np.all(c.mac > 0.999)
    )


def table(case: int, noise: str, rows: dict[str, dict[str, ModeComparison]], truths: dict[str, Any]) -> str:
    ex = truths["exact"]
    fp = truths["fixed_point"]
    lines = [
        f"### Case {case} ({CASES[case].label}), {noise}",
        "",
        "| mode | f fixed pt (Hz) | f exact (Hz) | zeta fp (%) | zeta exact (%) | "
        + " | ".join(f"{m} df % / dz % / MAC (vs exact)" for m in rows)
        + " |",
        "|---:|---:|---:|---:|---:|" + "---|" * len(rows),
    ]
    for k in range(ex.poles.size):
        cells = []
        for m in rows:
            c = rows[m]["exact"]
            if c.found[k]:
                cells.append(
                    f"{c.frequency_error_pct[k]:+.4f} / {c.damping_error_pct[k]:+.2f} / {c.mac[k]:.4f}"
                    f" ({c.frequency_error_sd[k]:+.1f}, {c.damping_error_sd[k]:+.1f} SD)"
                )
            else:
                cells.append("not found")
        lines.append(
            f"| {k + 1} | {fp.frequency_hz[k]:.4f} | {ex.frequency_hz[k]:.4f} | {100 * fp.damping_ratio[k]:.4f} | "
            f"{100 * ex.damping_ratio[k]:.4f} | " + " | ".join(cells) + " |"
        )
    lines.append("")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/analysis/identify")
    parser.add_argument("--seed", type=int, default=2007)
    parser.add_argument("--cases", type=int, nargs="*", default=list(range(1, 8)))
    parser.add_argument("--no-poleres", action="store_true", help="skip the (slow) output-error fit")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = default_model()
    results: dict[str, Any] = {"seed": args.seed, "cases": {}}
    comps: dict[tuple[str, str, str], dict[int, ModeComparison]] = {}
    md = ["# Modal identification of the 7 cases (generated by analysis/identify_paper_eval.py)", ""]
    for case in args.cases:
        theta = CASES[case].theta(model)
        truths = pelvis_truths(model, theta)
        rng = np.random.default_rng(args.seed + case)
        datasets = {
            "noise-free": simulate(model, theta, "modal"),
            "noisy": simulate(
                model, theta, "modal", noise=True, rng=rng, meta={"case": case, "seed": args.seed + case}
            ),
        }
        results["cases"][str(case)] = {}
        for noise, data in datasets.items():
            runs = run_methods(data, not args.no_poleres)
            rows: dict[str, dict[str, ModeComparison]] = {}
            rec: dict[str, Any] = {}
            for method, (res, secs) in runs.items():
                rows[method] = {name: compare(res, t) for name, t in truths.items()}
                for name, c in rows[method].items():
                    comps.setdefault((method, noise, name), {})[case] = c
                checker = passes_clean if noise == "noise-free" else passes_noisy
                rec[method] = {
                    "time_s": secs,
                    "n_modes": res.n_modes,
                    "warnings": list(res.warnings),
                    "pass_issue_check_vs_exact": checker(rows[method]["exact"]),
                    "vs": {name: summary(c) for name, c in rows[method].items()},
                    "closer_to": {
                        "exact": int(
                            np.sum(
                                np.abs(rows[method]["exact"].frequency_error_pct)
                                < np.abs(rows[method]["fixed_point"].frequency_error_pct)
                            )
                        ),
                        "fixed_point": int(
                            np.sum(
                                np.abs(rows[method]["exact"].frequency_error_pct)
                                > np.abs(rows[method]["fixed_point"].frequency_error_pct)
                            )
                        ),
                    },
                }
                s = rec[method]["vs"]["exact"]
                print(
                    f"case {case} {noise:10s} {method:8s} {res.n_modes:2d} modes, found {s['found']}/18, "
                    f"max|df| {s['max_abs_frequency_error_pct']:.4f} %, "
                    f"max|dz| {s['max_abs_damping_error_pct']:.3f} %, "
                    f"min MAC {s['min_mac']:.4f}, pass {rec[method]['pass_issue_check_vs_exact']}, {secs:.1f} s",
                    flush=True,
                )
            results["cases"][str(case)][noise] = rec
            md.append(table(case, noise, rows, truths))
        (out / "identify_eval.json").write_text(json.dumps(results, indent=1))
    (out / "identify_tables.md").write_text("\n".join(md))
    for (method, noise, truth), by_case in comps.items():
        tag = noise.replace("-", "")
        fig = plot_case_errors(
            by_case,
            f"{method} + LSFD, {noise}" if method != "poleres" else f"{method}, {noise}",
            reference=PAPER[method],
        )
        fig.savefig(out / f"fig6_8_{method}_{tag}_{truth}.png", dpi=110)
        if truth == "fixed_point":
            cs = sorted(by_case)
            fig = plot_mac_matrices(
                [by_case[c] for c in cs],
                [f"case {c} ({CASES[c].label})" for c in cs],
                f"{method}, {noise}: MAC against the fixed-point shapes (Figs. 7, 9)",
            )
            fig.savefig(out / f"fig7_9_{method}_{tag}.png", dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
