"""Validate the evidence estimators against nested sampling (dynesty) where all three are affordable.

Screening grid (12 lines), noise x30 the paper's (posterior SDs ~1e-3 of nominal, so nested sampling needs
~1e6 likelihood calls), cases 1 and 7, versions A and B: Laplace, importance sampling from MCMC draws, and
dynesty. Run: ``.venv/bin/python analysis/bayes_evidence.py [--factor 30] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from bayespelvis.bayes.evidence import importance_log_evidence, laplace_log_evidence, nested_log_evidence
from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import Posterior, find_map
from bayespelvis.bayes.sampler import SamplerSettings, sample_posterior
from bayespelvis.frf.data import simulate
from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import get_case


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--factor", type=float, default=30.0)
    parser.add_argument("--cases", default="1,7")
    parser.add_argument("--nlive", type=int, default=400)
    parser.add_argument("--out", default="out/evidence")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = default_model()
    rows = []
    for c in [int(x) for x in args.cases.split(",")]:
        truth = get_case(c).theta(model)
        data = simulate(
            model, truth, "screening", noise=True, rng=np.random.default_rng(40 + c), noise_factor=5e-6 * args.factor
        )
        for version in ("A", "B"):
            names = model.free_parameters(version)
            fixed = truth.copy()
            if version == "A":
                fixed[-2:] = 0.0
            post = Posterior(FRFLikelihood(model, data, names, fixed=fixed))
            rng = np.random.default_rng(c)
            m = find_map(post, fixed[model.parameters.indices(names)], max_nfev=500)
            t0 = time.perf_counter()
            run = sample_posterior(
                post, m, SamplerSettings(n_walkers=48, chunk=250, min_steps=1000, max_steps=4000, seed=c)
            )
            t_mcmc = time.perf_counter() - t0
            lap = laplace_log_evidence(post, m)
            imp = importance_log_evidence(
                post, run.flat()[rng.choice(run.flat().shape[0], 5000, replace=False)], rng, n=40000
            )
            t0 = time.perf_counter()
            nest = nested_log_evidence(post, rng, nlive=args.nlive, maxcall=4_000_000)
            t_nest = time.perf_counter() - t0
            row = {
                "case": c,
                "version": version,
                "laplace": lap.log_z,
                "importance": imp.log_z,
                "importance_err": imp.log_z_err,
                "importance_rel_ess": imp.diagnostic,
                "nested": nest.log_z,
                "nested_err": nest.log_z_err,
                "nested_calls": nest.n_evaluations,
                "information_nats": nest.diagnostic,
                "mcmc_s": t_mcmc,
                "nested_s": t_nest,
            }
            rows.append(row)
            print(
                f"case {c} {version}: log Z Laplace {lap.log_z:.2f}, importance {imp.log_z:.2f} +- {imp.log_z_err:.2f} "
                f"(rel ESS {imp.diagnostic:.2f}), nested {nest.log_z:.2f} +- {nest.log_z_err:.2f} "
                f"({nest.n_evaluations} calls, H = {nest.diagnostic:.0f} nats, {t_nest:.0f} s)"
            )
    (out / "evidence.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
