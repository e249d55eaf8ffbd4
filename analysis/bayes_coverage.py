"""Coverage of the version-B posterior over the 7 cases (Eq. 8 data, 56-line grid).

Run: ``.venv/bin/python analysis/bayes_coverage.py [--out DIR] [--cases 1-7]``. Prints the z-score table and the
two tests of ``bayespelvis.bayes.coverage``; writes one netCDF per case (reports: ``bayespelvis report``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from bayespelvis.bayes.coverage import coverage_from_runs, coverage_study, format_coverage
from bayespelvis.model.assembly import default_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/coverage")
    parser.add_argument("--cases", default="1-7")
    parser.add_argument("--from-runs", action="store_true", help="recompute the tests from the netCDF runs in --out")
    args = parser.parse_args()
    a, _, b = args.cases.partition("-")
    cases = list(range(int(a), int(b or a) + 1))
    t0 = time.perf_counter()
    if args.from_runs:
        paths = [Path(args.out) / f"case{c}_B.nc" for c in cases]
        study = coverage_from_runs(default_model(), paths)
    else:
        study = coverage_study(default_model(), cases, out_dir=args.out)
    text = format_coverage(study)
    print(text)
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    out = Path(args.out)
    (out / "coverage.txt").write_text(text + "\n")
    summary = {
        "n_outside": study.n_outside,
        "n_pairs": study.n_pairs,
        "binomial_p": study.binomial_p,
        "correlated_p": study.correlated_p,
        "cases": [
            {
                "case": r.case,
                "mahalanobis2": r.coverage.mahalanobis2,
                "p": r.coverage.p_value,
                "converged": r.converged,
                "n_steps": r.n_steps,
                "z": r.coverage.z.tolist(),
                "quantile": r.coverage.quantile.tolist(),
            }
            for r in study.cases
        ],
    }
    (out / "coverage.json").write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
