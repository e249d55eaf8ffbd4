"""The global search (equation-error start + trust-region polish + Latin-hypercube starts) on the 7 cases.

Run: ``.venv/bin/python analysis/update_global_search.py [--out DIR] [--seeds N] [--starts N] [--multistart N]``.

1. noise-free data, version B: largest parameter errors (check: 1e-6);
2. Eq. 8 noise, ``--seeds`` seeds x 7 cases: errors (check: 1 % physical, 0.01 for f_k, f_c), local fits,
   wall time per case (median over the cases), the cost against the noise floor;
3. what the start range needs: the fraction of plain local fits (random starts about the nominal
   parameters, factors uniform in [0, 1], no equation-error start) that reach the global minimum, at
   +-10 % and +-30 %, and the number of fits that gives 99 % success; the equation-error route does not
   depend on the range;
4. a 23-120 x larger noise (g from the 0.05 Hz grid, whose maximum is a resonance peak).
Writes ``update_global_search.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from update_common import case_data, errors, save_json

from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import get_case
from bayespelvis.update.cost import UpdateCost
from bayespelvis.update.local import local_fit
from bayespelvis.update.search import global_search, latin_hypercube

CASES = range(1, 8)


def run_search(model, data, truth, starts, start_range=0.1, seed=0):  # type: ignore[no-untyped-def]
    r = global_search(model, data, "B", n_starts=starts, start_range=start_range, rng=np.random.default_rng(seed))
    e = errors(r.theta, truth)
    return {
        **e,
        "ok": e["max_physical_rel"] <= 0.01 and e["max_factor_abs"] <= 0.01,
        "cost": r.cost,
        "noise_floor": r.noise_floor,
        "local_fits": r.n_local_fits,
        "optima": len(r.optima),
        "secondary_min_cost": min((o.cost for o in r.optima[1:]), default=None),
        "best_trial_origin": r.trials[r.optima[0].trials[0]].origin,
        "wall_time_s": r.wall_time,
        "nfev": r.n_evaluations,
        "njev": r.n_jacobians,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/update")
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--starts", type=int, default=8, help="Latin-hypercube starts per search")
    parser.add_argument("--multistart", type=int, default=30, help="plain local fits per case and range (part 3)")
    parser.add_argument("--parts", default="1,2,3,4", help="parts to run (the others are kept from an earlier run)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    parts = {int(p) for p in args.parts.split(",")}
    model = default_model()
    path = out / "update_global_search.json"
    rec: dict = json.loads(path.read_text()) if path.exists() else {}
    rec.update({"starts": args.starts, "seeds": args.seeds})
    if 1 in parts:
        part1(model, rec, args)
    if 2 in parts:
        part2(model, rec, args)
    if 3 in parts:
        part3(model, rec, args)
    if 4 in parts:
        part4(model, rec, args)
    save_json(path, rec)
    print(f"wrote {path}")


def part1(model, rec, args):  # type: ignore[no-untyped-def]

    print("1. noise-free, version B", flush=True)
    rec["noise_free"] = {}
    for c in CASES:
        truth = get_case(c).theta(model)
        s = run_search(model, case_data(model, c, None), truth, args.starts)
        rec["noise_free"][c] = s
        print(
            f"  case {c}: errors {s['max_physical_rel']:.1e}/{s['max_factor_abs']:.1e}, {s['local_fits']} fits, "
            f"{s['wall_time_s']:.1f}s",
            flush=True,
        )


def part2(model, rec, args):  # type: ignore[no-untyped-def]
    print(f"2. Eq. 8 noise, {args.seeds} seeds", flush=True)
    runs = []
    for c in CASES:
        truth = get_case(c).theta(model)
        for seed in range(args.seeds):
            s = run_search(model, case_data(model, c, seed), truth, args.starts, seed=seed)
            runs.append({"case": c, "seed": seed, **s})
        cr = [x for x in runs if x["case"] == c]
        print(
            f"  case {c}: ok {sum(x['ok'] for x in cr)}/{len(cr)}, worst errors "
            f"{max(x['max_physical_rel'] for x in cr):.2e}/{max(x['max_factor_abs'] for x in cr):.2e}, "
            f"cost/floor {np.median([x['cost'] / x['noise_floor'] for x in cr]):.3f}, "
            f"time median {np.median([x['wall_time_s'] for x in cr]):.1f}s",
            flush=True,
        )
    per_case_time = [float(np.median([x["wall_time_s"] for x in runs if x["case"] == c])) for c in CASES]
    rec["noisy"] = {
        "runs": runs,
        "all_ok": all(x["ok"] for x in runs),
        "worst_physical_rel": max(x["max_physical_rel"] for x in runs),
        "worst_factor_abs": max(x["max_factor_abs"] for x in runs),
        "median_wall_time_per_case_s": per_case_time,
        "median_over_cases_s": float(np.median(per_case_time)),
        "best_from_equation_error": sum(x["best_trial_origin"] == "equation-error" for x in runs),
    }
    print(
        f"  all ok: {rec['noisy']['all_ok']}; median time per case {rec['noisy']['median_over_cases_s']:.1f}s",
        flush=True,
    )


def part3(model, rec, args):  # type: ignore[no-untyped-def]
    print("3. plain multistart: fraction of local fits reaching the global minimum", flush=True)
    rec["multistart"] = {}
    for c in (1, 5, 7):
        truth = get_case(c).theta(model)
        data = case_data(model, c, 0)
        best = global_search(model, data, "B", n_starts=0)
        cost = UpdateCost(model, data, "B")
        for rng_range in (0.1, 0.3):
            lo = np.r_[np.full(18, 1 - rng_range), 0.0, 0.0]
            hi = np.r_[np.full(18, 1 + rng_range), 1.0, 1.0]
            t0 = time.perf_counter()
            hits = 0
            for x0 in latin_hypercube(args.multistart, lo, hi, np.random.default_rng(c)):
                f = local_fit(cost, x0)
                hits += bool(np.max(np.abs(f.x - best.x)) < 1e-3)
            p = hits / args.multistart
            need = float(np.ceil(np.log(0.01) / np.log(1 - p))) if 0 < p < 1 else (1.0 if p == 1 else float("inf"))
            rec["multistart"][f"case{c}_range{rng_range}"] = {
                "fits": args.multistart,
                "hits": hits,
                "p": p,
                "fits_for_99pct": need,
                "time_per_fit_s": (time.perf_counter() - t0) / args.multistart,
            }
            print(
                f"  case {c}, +-{100 * rng_range:.0f} %: {hits}/{args.multistart} reach the global minimum "
                f"-> {need} fits for 99 %",
                flush=True,
            )
        s30 = run_search(model, data, truth, args.starts, start_range=0.3)
        rec["multistart"][f"case{c}_global_search_range0.3"] = s30
        print(f"  case {c}: global search with +-30 % Latin hypercube: ok={s30['ok']}", flush=True)


def part4(model, rec, args):  # type: ignore[no-untyped-def]
    print("4. larger noise: g = 5e-6 max|alpha| of the 0.05 Hz grid", flush=True)
    rec["modal_grid_noise"] = {}
    for c in CASES:
        truth = get_case(c).theta(model)
        res = [run_search(model, case_data(model, c, s, noise_grid="modal"), truth, 0, seed=s) for s in range(3)]
        rec["modal_grid_noise"][c] = res
        print(
            f"  case {c}: worst errors {max(x['max_physical_rel'] for x in res):.2e}/"
            f"{max(x['max_factor_abs'] for x in res):.2e}, cost/floor "
            f"{np.median([x['cost'] / x['noise_floor'] for x in res]):.3f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
