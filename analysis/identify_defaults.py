"""Identification at the defaults (issue 12): every method on the 7 cases x seeds, against the exact poles.

The data are those of ``bayespelvis simulate --case N --noise --seed S`` (modal grid, Eq. 8 noise); each estimator
runs at its defaults (poleres from the PolyMAX result, which is its default start). Prints one Markdown row per
case, seed and method (modes found, worst frequency and damping errors in % and in the estimator's SDs, whether the
issue's check passes, merged-pair warnings, time) and writes them as JSON.

    python analysis/identify_defaults.py --cases 1-7 --seeds 1,2,3 --out out/analysis/identify_defaults.json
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
from bayespelvis.identify.evaluation import Truth, compare, pelvis_truths
from bayespelvis.identify.poleres import poleres
from bayespelvis.identify.results import IdentifiedModes
from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import CASES

FREQUENCY_TOL_PCT, DAMPING_TOL_PCT, DAMPING_TOL_SD = 0.05, 2.0, 3.0
HEADER = "| case | seed | method | modes | found | max abs df % (mode) | max abs dz % (mode, SD) | merged | pass | s |"


def parse_list(text: str) -> list[int]:
    """``"1-7"`` or ``"1,3,4"`` -> integers."""
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def row(case: int, seed: int, method: str, result: IdentifiedModes, truth: Truth, seconds: float) -> dict[str, Any]:
    """Errors of one fit against the exact poles."""
    c = compare(result, truth)
    z_ok = (np.abs(c.damping_error_pct) <= DAMPING_TOL_PCT) | (np.abs(c.damping_error_sd) <= DAMPING_TOL_SD)
    df = np.abs(c.frequency_error_pct)
    z_bad = np.where(z_ok, 0.0, np.abs(c.damping_error_pct))
    passed = bool(c.n_found == 18 and result.n_modes == 18 and np.nanmax(df) <= FREQUENCY_TOL_PCT and np.all(z_ok))
    return {
        "case": case,
        "seed": seed,
        "method": method,
        "n_modes": result.n_modes,
        "found": c.n_found,
        "missing": (np.flatnonzero(~c.found) + 1).tolist(),
        "max_abs_df_pct": float(np.nanmax(df)),
        "worst_df_mode": int(np.nanargmax(df)) + 1,
        "max_abs_dz_pct": float(np.nanmax(np.abs(c.damping_error_pct))),
        "worst_dz_mode": int(np.nanargmax(np.abs(c.damping_error_pct))) + 1,
        "dz_sd_at_worst": float(c.damping_error_sd[int(np.nanargmax(np.abs(c.damping_error_pct)))]),
        "max_abs_dz_pct_failing_both": float(np.nanmax(z_bad)),
        "switched": list(c.switched),
        "merged_warnings": [list(w.modes) for w in result.warnings if w.kind == "merged"],
        "pass": passed,
        "seconds": seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="1-7")
    parser.add_argument("--seeds", default="1")
    parser.add_argument("--out", default="out/analysis/identify_defaults.json")
    args = parser.parse_args()
    model = default_model()
    rows = []
    print(HEADER)
    print("|---|---|---|---|---|---|---|---|---|---|")
    for case in parse_list(args.cases):
        theta = CASES[case].theta(model)
        truth = pelvis_truths(model, theta)["exact"]
        for seed in parse_list(args.seeds):
            data = simulate(model, theta, "modal", noise=True, rng=np.random.default_rng(seed))
            fits = {}
            for method in ("polymax", "rfp", "poleres"):
                t0 = time.perf_counter()
                if method == "polymax":
                    fits[method] = polymax(data)
                elif method == "rfp":
                    fits[method] = rfp(data)
                else:
                    fits[method] = poleres(data, start=fits["polymax"])
                r = row(case, seed, method, fits[method], truth, time.perf_counter() - t0)
                rows.append(r)
                print(
                    f"| {case} | {seed} | {method} | {r['n_modes']} | {r['found']} | "
                    f"{r['max_abs_df_pct']:.4f} ({r['worst_df_mode']}) | "
                    f"{r['max_abs_dz_pct']:.2f} ({r['worst_dz_mode']}, {r['dz_sd_at_worst']:.1f}) | "
                    f"{r['merged_warnings']} | {'pass' if r['pass'] else 'FAIL'} | {r['seconds']:.1f} |",
                    flush=True,
                )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
