"""Posterior spread of the damping ratios against Table 4 and the modal-analysis tools' errors (issue 5, item 4).

Takes a version-B run of one case (default ``out/study/case7_B.nc`` from ``bayespelvis study``; its modal
posterior must be in the file), identifies the same case from the 0.05 Hz grid with Eq. 8 noise (seed
``2007 + case``, as ``analysis/identify_paper_eval.py``) with PolyMAX + LSFD and the pole/residue output-error fit,
and draws, per mode: the posterior 95 % band of the fixed-point damping ratio with Table 4 and the truth; the
posterior relative SD beside the tools' absolute damping errors (against the fixed point, the paper's truth) and
their own Cramer-Rao SDs; and the paper's tools' largest damping error (13 %).

Run: ``.venv/bin/python analysis/bayes_modal_vs_tools.py [--run out/study/case7_B.nc] [--out out/analysis/bayes]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bayespelvis.bayes.runs import load_run
from bayespelvis.frf.data import simulate
from bayespelvis.identify import polymax
from bayespelvis.identify.evaluation import compare, pelvis_truths
from bayespelvis.identify.poleres import poleres
from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import get_case
from bayespelvis.model.paper import table4_percent
from bayespelvis.plots.bayes import plot_modal_posterior

PAPER_TOOLS_MAX_DAMPING_ERROR_PCT = 13.0  # Section 4.3: tool 1 up to +13 %, tool 2 up to 9 %


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", default="out/study/case7_B.nc")
    parser.add_argument("--seed", type=int, default=2007)
    parser.add_argument("--out", default="out/analysis/bayes")
    args = parser.parse_args()
    run = load_run(args.run)
    if run.modal is None:
        raise SystemExit(f"{args.run}: the run has no modal posterior (sample with --modal-draws > 0)")
    if "case" not in run.meta:
        raise SystemExit(f"{args.run}: not a synthetic case (no 'case' in its metadata)")
    case = int(run.meta["case"])
    model = default_model()
    theta = get_case(case).theta(model)
    data = simulate(model, theta, "modal", noise=True, rng=np.random.default_rng(args.seed + case))
    truth = pelvis_truths(model, theta)["fixed_point"]
    pm = polymax(data, order_max=60, lsfd_partner="independent")
    pr = poleres(data, start=pm, partner="free", add_modes=2)
    errors = {}
    rows = []
    for name, ident in (("PolyMAX+LSFD (ours)", pm), ("poleres (ours)", pr)):
        c = compare(ident, truth)
        errors[name] = c.damping_error_pct
        rows.append((name, c))
    errors["paper tools (max)"] = np.array([PAPER_TOOLS_MAX_DAMPING_ERROR_PCT])
    fig = plot_modal_posterior(run.modal, table4_percent=table4_percent()[:, case - 1], tool_errors_percent=errors)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / f"modal_posterior_vs_tools_case{case}.png", dpi=120)
    z = run.modal.damping_ratio
    post_rel_sd = 100 * z.std(axis=0, ddof=1) / z.mean(axis=0)
    table = []
    for r in range(z.shape[1]):
        row = {
            "mode": r + 1,
            "posterior_mean_damping_pct": float(100 * z[:, r].mean()),
            "truth_damping_pct": float(100 * run.modal.reference.damping_ratio[r]),
            "table4_pct": float(table4_percent()[r, case - 1]),
            "posterior_rel_sd_pct": float(post_rel_sd[r]),
        }
        for name, c in rows:
            row[f"{name} error_pct"] = float(c.damping_error_pct[r])
            sd_pct = abs(c.damping_error_pct[r] / c.damping_error_sd[r]) if c.damping_error_sd[r] else np.nan
            row[f"{name} own_sd_pct"] = float(sd_pct)
        table.append(row)
    (out / f"modal_posterior_vs_tools_case{case}.json").write_text(json.dumps(table, indent=1))
    head = ["mode", "posterior rel. SD (%)"] + [f"{n} error (%) / own SD (%)" for n, _ in rows]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for row in table:
        cells = [str(row["mode"]), f"{row['posterior_rel_sd_pct']:.4f}"]
        cells += [f"{row[f'{n} error_pct']:+.3f} / {row[f'{n} own_sd_pct']:.3f}" for n, _ in rows]
        print("| " + " | ".join(cells) + " |")
    ratio = np.nanmedian([row[f"{rows[1][0]} own_sd_pct"] / row["posterior_rel_sd_pct"] for row in table])
    print(f"\nmedian ratio of the output-error fit's own damping SD to the posterior's: {ratio:.0f}")
    print(f"figure and table in {out}/")


if __name__ == "__main__":
    main()
