"""The paper's updating procedure (Section 3.3.2) on the 7 cases: trials, costs, errors, failure rate over seeds.

Run: ``.venv/bin/python analysis/update_paper_procedure.py [--out DIR] [--seeds N] [--literal-trials N]``.

1. noise-free data, versions A and B, start sets +-10 % about the true ("nominal") parameters;
2. Eq. 8 noise with the paper's threshold 1e-13: the screening cost cannot fall below its noise floor;
3. Eq. 8 noise with the noise-aware threshold (1e-13 + 1.5 x floor), ``--seeds`` seeds per case: failure rate,
   for factor starts drawn like the others (about the truth) and uniform in [0, 1] (no knowledge of f_k, f_c);
4. version A with noise: trials and the acceptance test "below the cost at nominal";
5. the role of the local optimizer: part 3 for cases 5 and 7 with a first trust region as large as the
   parameters themselves (scipy's default for an unshifted start) instead of 1 % of nominal.
Writes ``update_paper_procedure.json``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from update_common import case_data, errors, save_json

from bayespelvis.frf.grids import SCREENING_GRID
from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import get_case
from bayespelvis.update.cost import UpdateCost, on_grid
from bayespelvis.update.paper import PAPER_MAX_TRIALS, paper_procedure
from bayespelvis.update.search import noise_floor

CASES = range(1, 8)


def summary(r, truth) -> dict:  # type: ignore[no-untyped-def]
    return {
        "success": r.success,
        "accepted": any(bool(t.accepted) for t in r.trials),
        "full_fit_status": r.status,
        "trials": len(r.trials),
        "local_fits": r.n_local_fits,
        "cost": r.cost,
        "threshold": r.threshold,
        "min_screening_cost": min(t.screening.cost for t in r.trials),
        "wall_time_s": r.wall_time,
        **errors(r.theta, truth),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/update")
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--literal-trials", type=int, default=200, help="trials of part 2 (paper: 2000)")
    parser.add_argument("--max-trials", type=int, default=PAPER_MAX_TRIALS)
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = default_model()
    rec: dict = {"noise_convention": "g = 5e-6 max|alpha| over the 28 FRFs of the 56-line grid (its max: 0 Hz)"}

    print("1. noise-free data, start sets +-10 % about the truth", flush=True)
    part1 = {}
    for version in ("B", "A"):
        for c in CASES:
            truth = get_case(c).theta(model)
            r = paper_procedure(model, case_data(model, c, None), version, centre=truth, rng=np.random.default_rng(c))
            part1[f"{version}{c}"] = summary(r, truth)
            s = part1[f"{version}{c}"]
            print(
                f"  {version} case {c}: success={s['success']} trials={s['trials']} J={s['cost']:.2e} "
                f"errors {s['max_physical_rel']:.1e}/{s['max_factor_abs']:.1e} t={s['wall_time_s']:.1f}s",
                flush=True,
            )
    rec["noise_free"] = part1

    print("2. Eq. 8 noise, the paper's threshold 1e-13", flush=True)
    part2 = {}
    for c in CASES:
        truth = get_case(c).theta(model)
        data = case_data(model, c, 1000 + c)
        floor = noise_floor(UpdateCost(model, on_grid(data, SCREENING_GRID), "B"))
        r = paper_procedure(
            model, data, "B", centre=truth, max_trials=args.literal_trials, rng=np.random.default_rng(c)
        )
        part2[c] = {**summary(r, truth), "screening_noise_floor": floor}
        print(
            f"  case {c}: accepted={r.success} after {len(r.trials)} trials; lowest screening cost "
            f"{part2[c]['min_screening_cost']:.2e} vs threshold 1e-13 (screening noise floor {floor:.2e})",
            flush=True,
        )
    rec["noisy_paper_threshold"] = part2

    print(f"3. Eq. 8 noise, noise-aware threshold, {args.seeds} seeds x 7 cases", flush=True)
    part3: dict = {}
    for label, frange in (("factors_about_truth", None), ("factors_uniform_0_1", (0.0, 1.0))):
        runs = []
        t0 = time.perf_counter()
        for c in CASES:
            truth = get_case(c).theta(model)
            for s in range(args.seeds):
                data = case_data(model, c, s)
                r = paper_procedure(
                    model,
                    data,
                    "B",
                    centre=truth,
                    factor_range=frange,
                    threshold="noise",
                    max_trials=args.max_trials,
                    rng=np.random.default_rng(10_000 + s),
                )
                e = errors(r.theta, truth)
                ok = r.success and e["max_physical_rel"] <= 0.01 and e["max_factor_abs"] <= 0.01
                runs.append({"case": c, "seed": s, "ok": ok, **summary(r, truth)})
            cr = [x for x in runs if x["case"] == c]
            print(
                f"  {label} case {c}: failures {sum(not x['ok'] for x in cr)}/{len(cr)}, trials median "
                f"{np.median([x['trials'] for x in cr]):.0f} max {max(x['trials'] for x in cr)}, "
                f"time median {np.median([x['wall_time_s'] for x in cr]):.1f}s",
                flush=True,
            )
        part3[label] = {
            "runs": runs,
            "failure_rate": float(np.mean([not x["ok"] for x in runs])),
            "trials_median": float(np.median([x["trials"] for x in runs])),
            "wall_time_total_s": time.perf_counter() - t0,
        }
        print(f"  {label}: failure rate {part3[label]['failure_rate']:.3f} over {len(runs)} runs", flush=True)
    rec["noisy_noise_threshold"] = part3

    print("4. version A with Eq. 8 noise (acceptance: below the screening cost at nominal)", flush=True)
    part4 = {}
    for c in CASES:
        truth = get_case(c).theta(model)
        r = paper_procedure(model, case_data(model, c, 1), "A", centre=truth, rng=np.random.default_rng(c))
        part4[c] = summary(r, truth)
        print(
            f"  A case {c}: accepted={part4[c]['accepted']} (full fit status {r.status}) trials={len(r.trials)} "
            f"J={r.cost:.2e} "
            f"max physical error {part4[c]['max_physical_rel']:.2f}",
            flush=True,
        )
    rec["version_a_noisy"] = part4

    print("5. cases 5 and 7 with a first trust region of 100 % of nominal (step = 1)", flush=True)
    part5 = {}
    for c in (5, 7):
        truth = get_case(c).theta(model)
        runs = []
        for s in range(args.seeds):
            r = paper_procedure(
                model,
                case_data(model, c, s),
                "B",
                centre=truth,
                threshold="noise",
                max_trials=args.max_trials,
                step=1.0,
                rng=np.random.default_rng(10_000 + s),
            )
            e = errors(r.theta, truth)
            runs.append({"seed": s, "ok": r.success and e["max_physical_rel"] <= 0.01, **summary(r, truth)})
        part5[c] = {
            "runs": runs,
            "failure_rate": float(np.mean([not x["ok"] for x in runs])),
            "trials_median": float(np.median([x["trials"] for x in runs])),
            "trials_max": max(x["trials"] for x in runs),
        }
        print(
            f"  case {c}: failures {sum(not x['ok'] for x in runs)}/{len(runs)}, trials median "
            f"{part5[c]['trials_median']:.0f} max {part5[c]['trials_max']}",
            flush=True,
        )
    rec["large_first_step"] = part5
    save_json(out / "update_paper_procedure.json", rec)
    print(f"wrote {out / 'update_paper_procedure.json'}")


if __name__ == "__main__":
    main()
