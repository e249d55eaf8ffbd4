"""When do the local minima of the cost (Fig. 12) carry posterior mass? Basins, weights, and a noise sweep.

Case 7, version B, 56-line grid. The basins are the distinct optima of the updating multistart
(``bayespelvis.update.global_search`` with Latin-hypercube starts within +-10 % of nominal, the paper's range);
at each noise factor (1 = the paper's g = 5e-6 max|alpha|) the same noise realisation is scaled, each basin is
re-located by a local MAP search from the previous level's optimum, sampled with emcee and weighed by its
importance-sampling evidence; each basin's draws go through the fixed-point solver.

Run: ``.venv/bin/python analysis/bayes_multimodal.py [--factors 1,100,1000,3000,10000] [--starts 20] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.multimodal import noise_sweep
from bayespelvis.bayes.posterior import Posterior
from bayespelvis.bayes.sampler import SamplerSettings
from bayespelvis.frf.data import simulate
from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import get_case
from bayespelvis.update.search import global_search


def plot_sweep(rows: list[dict[str, Any]]) -> Figure:
    """Weights, evidence gaps (with the 1/f^2 law) and the mixture's damping spread, from the JSON rows."""
    factors = sorted({r["factor"] for r in rows})
    fig = Figure(figsize=(15, 4.2), layout="constrained")
    ax1, ax2, ax3 = fig.subplots(1, 3)
    second = []
    for f in factors:
        lev = sorted((r for r in rows if r["factor"] == f), key=lambda r: -r["log_z"])
        ax1.semilogy([f] * len(lev), [max(r["weight"], 1e-300) for r in lev], "o", color="C0", ms=4)
        if len(lev) > 1:
            second.append((f, lev[0]["log_z"] - lev[1]["log_z"], lev[1]["separation_sd_from_basin0"]))
    ax1.set_xscale("log")
    ax1.set_ylim(1e-12, 2)
    ax1.set_xlabel("noise factor (x paper's g)")
    ax1.set_ylabel("posterior weight of each basin")
    fs, gap, sep = (np.array(v) for v in zip(*second, strict=True))
    ax2.loglog(fs, gap, "o-", label="log Z(best) - log Z(second basin)")
    ax2.loglog(fs, gap[0] * (fs / fs[0]) ** -2.0, "k--", lw=0.8, label="1/f^2 (a fixed cost gap over g^2)")
    ax2.loglog(fs, sep, "s-", label="separation of the two basins (Laplace SDs)")
    ax2.axhline(1.0, color="gray", lw=0.5)
    ax2.set_xlabel("noise factor (x paper's g)")
    ax2.set_ylabel("nats / SDs")
    ax2.legend(fontsize=7)
    for f in factors:
        lev = [r for r in rows if r["factor"] == f]
        w = np.array([r["weight"] for r in lev])
        m = np.array([r["damping_mean"] for r in lev])
        sd = np.array([r["damping_sd"] for r in lev])
        mean = w @ m
        var = w @ (sd**2 + m**2) - mean**2  # law of total variance over the basins
        ax3.semilogy(np.arange(1, m.shape[1] + 1), np.sqrt(np.maximum(var, 0)) / mean, "o-", ms=3, label=f"x{f:g}")
    ax3.set_xlabel("mode")
    ax3.set_ylabel("relative SD of the damping ratio (mixture of basins)")
    ax3.legend(fontsize=7)
    return fig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", type=int, default=7)
    parser.add_argument("--factors", default="1,10,100,300,1000,3000")
    parser.add_argument("--basin-tol", type=float, default=0.5, help="basin clustering tolerance, Laplace SDs")
    parser.add_argument("--starts", type=int, default=20)
    parser.add_argument("--max-basins", type=int, default=4)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--out", default="out/multimodal")
    parser.add_argument("--replot", action="store_true", help="redraw the figure from DIR/multimodal.json")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.replot:
        plot_sweep(json.loads((out / "multimodal.json").read_text())["rows"]).savefig(out / "multimodal.png", dpi=120)
        return
    model = default_model()
    truth = get_case(args.case).theta(model)
    data = simulate(model, truth, "updating", noise=True, rng=np.random.default_rng(args.seed))
    t0 = time.perf_counter()
    cache = out / f"optima_case{args.case}_seed{args.seed}_starts{args.starts}.npz"
    if cache.exists():
        saved = np.load(cache)
        thetas, costs = saved["theta"], saved["cost"]
    else:
        search = global_search(
            model, data, "B", n_starts=args.starts, centre="nominal", rng=np.random.default_rng(args.seed)
        )
        ranked = sorted(search.optima, key=lambda o: o.cost)
        thetas, costs = np.array([o.theta for o in ranked]), np.array([o.cost for o in ranked])
        np.savez(cache, theta=thetas, cost=costs)
    print(f"updating multistart: {len(costs)} distinct optima; costs {[f'{c:.3g}' for c in costs[: args.max_basins]]}")
    prior_post = Posterior(FRFLikelihood(model, data, model.parameters.names))
    assert prior_post.prior is not None
    inside = np.array([bool(prior_post.prior.contains(t)) for t in thetas])
    print(f"{int(inside.sum())} of {len(costs)} optima inside the prior box (the others cannot carry posterior mass)")
    optima_theta = thetas[inside][: args.max_basins]
    factors = [float(f) for f in args.factors.split(",")]
    levels = noise_sweep(
        lambda d: Posterior(FRFLikelihood(model, d, model.parameters.names)),
        data,
        truth,
        optima_theta,
        factors,
        np.random.default_rng(args.seed),
        settings=SamplerSettings(n_walkers=48, n_ensembles=2, chunk=250, min_steps=500, max_steps=2000, seed=args.seed),
        basin_tol=args.basin_tol,
    )
    rows = []
    for lev in levels:
        w = lev.weights
        b0 = w.basins[0].map
        for k, (b, ev, mp) in enumerate(zip(w.basins, w.evidence, lev.modal, strict=True)):
            zr = mp.damping_ratio
            separation = float(np.max(np.abs(b.map.x - b0.x) / np.maximum(b.map.sd, b0.sd)))
            damping_bias = zr.mean(axis=0) / mp.reference.damping_ratio - 1
            rows.append(
                {
                    "factor": lev.factor,
                    "g": lev.g,
                    "basin": k,
                    "log_prob_mode": b.log_prob,
                    "log_z": ev.log_z,
                    "log_z_importance": w.importance[k].log_z,
                    "importance_rel_ess": w.importance[k].diagnostic,
                    "weight": float(w.weights[k]),
                    "weight_importance": float(w.weights_importance[k]),
                    "stayed": bool(w.stayed[k]),
                    "max_rel_dev_from_truth": float(np.max(np.abs(b.map.theta / np.where(truth == 0, 1, truth) - 1))),
                    "separation_sd_from_basin0": separation,
                    "n_chain_steps": int(w.runs[k].n_steps),
                    "converged": bool(w.runs[k].converged),
                    "damping_bias_max_abs_rel": float(np.max(np.abs(damping_bias))),
                    "damping_bias_worst_mode": int(np.argmax(np.abs(damping_bias))) + 1,
                    "damping_mean": zr.mean(axis=0).tolist(),
                    "damping_sd": zr.std(axis=0, ddof=1).tolist(),
                }
            )
            print(
                f"factor {lev.factor:>7g}: basin {k} log p(mode) {b.log_prob:14.1f} log Z {ev.log_z:14.1f} "
                f"(importance {w.importance[k].log_z:14.1f}) weight {w.weights[k]:.3g} stayed {w.stayed[k]} "
                f"separation {separation:.3g} SD, max dev from truth {rows[-1]['max_rel_dev_from_truth']:.3g}, "
                f"damping bias up to {rows[-1]['damping_bias_max_abs_rel']:.3g} "
                f"(mode {rows[-1]['damping_bias_worst_mode']})"
            )
    (out / "multimodal.json").write_text(json.dumps({"rows": rows, "wall_s": time.perf_counter() - t0}, indent=1))
    plot_sweep(rows).savefig(out / "multimodal.png", dpi=120)
    print(f"wall time {time.perf_counter() - t0:.0f} s; results in {out}/")


if __name__ == "__main__":
    main()
