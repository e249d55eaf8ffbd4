"""Simulation-based calibration of the version-B posterior (screening grid), with rank histograms.

Run: ``.venv/bin/python analysis/bayes_sbc.py [--replications 100] [--workers 2] [--noise gaussian|eq8] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from bayespelvis.bayes.sbc import sbc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replications", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--noise", choices=["gaussian", "eq8"], default="gaussian")
    parser.add_argument("--seed", type=int, default=20261214)
    parser.add_argument("--out", default="out/sbc")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = sbc(n_replications=args.replications, seed=args.seed, n_workers=args.workers, noise=args.noise)
    wall = time.perf_counter() - t0
    fig = Figure(figsize=(12, 8), layout="constrained")
    axes = fig.subplots(4, 5).ravel()
    expected = args.replications / res.bins
    band = np.array([*__import__("scipy").stats.binom.ppf([0.005, 0.995], args.replications, 1 / res.bins)])
    for ax, name, r, p in zip(axes, res.names, res.ranks.T, res.p_values, strict=True):
        ax.hist(r, bins=res.bins, range=(0, res.n_ranks + 1), color="C0")
        ax.axhspan(band[0], band[1], color="0.85", zorder=0)
        ax.axhline(expected, color="k", lw=0.6)
        ax.set_title(f"{name} (p = {p:.2f})", fontsize=8)
        ax.tick_params(labelsize=6)
    fig.suptitle(f"SBC ranks, {args.replications} replications, {args.noise} noise (grey: 99 % band per bin)")
    fig.savefig(out / f"sbc_{args.noise}.png", dpi=110)
    summary = {
        "replications": args.replications,
        "noise": args.noise,
        "p_values": dict(zip(res.names, res.p_values.tolist(), strict=True)),
        "min_p_times_n": float(res.p_values.min() * len(res.names)),
        "passes": res.passes(0.01),
        "max_rhat": float(res.max_rhat.max()),
        "min_ess": float(res.min_ess.min()),
        "wall_s": wall,
    }
    (out / f"sbc_{args.noise}.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
