"""ESS per second of a short emcee run of the case-7 version-B posterior, kernel against NumPy (`make bench`).

Issue 13's target: ``sample`` of case 7, version B, to its convergence rule, at >= 3x the NumPy path's ESS
per second. A full run takes minutes; this runs both backends on the same posterior, start and seed (so the
same chains, up to rounding) for a fixed number of steps and reports each one's min bulk ESS per wall and
per CPU second, and their ratio, in ``extra_info``; both write the checkpoint, as the CLI does. With
benchmarks disabled (the default suite) the runs are a few steps long and only check that they work.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import Posterior, find_map
from bayespelvis.bayes.sampler import SamplerSettings, sample_posterior
from bayespelvis.frf._kernel import KERNEL_VARIABLE
from bayespelvis.frf.data import simulate
from tests.conftest import specimen


@pytest.fixture(scope="module")
def post7(model):
    """Case 7 on a specimen (seed 7), 56 updating lines with Eq. 8 noise (seed 11), version B, and its MAP."""
    theta = specimen(model, 7, seed=7)
    data = simulate(model, theta, "updating", noise=True, rng=np.random.default_rng(11))
    post = Posterior(FRFLikelihood(model, data, model.free_parameters("B")))
    return post, find_map(post, theta)


@pytest.mark.benchmark(group="sample-case7-B")
def test_ess_per_second_kernel_vs_numpy(benchmark, post7, monkeypatch, tmp_path):
    post, start = post7
    steps = 100 if benchmark.disabled else 1000
    settings = SamplerSettings(n_walkers=40 if benchmark.disabled else 64, chunk=50, min_steps=steps, max_steps=steps)
    runs = {}

    def run_both():
        for name in ("numba", "numpy"):
            monkeypatch.setenv(KERNEL_VARIABLE, name)
            wall, cpu = time.perf_counter(), time.process_time()
            runs[name] = res = sample_posterior(post, start, settings, path=tmp_path / f"{name}.h5")  # as the CLI
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            ess = res.diagnostics.min_ess_bulk
            benchmark.extra_info[name] = {
                "steps": res.n_steps,
                "wall_s": round(wall, 2),
                "cpu_s": round(cpu, 2),
                "min_ess_bulk": round(ess, 1),
                "min_ess_tail": round(res.diagnostics.min_ess_tail, 1),
                "ess_per_s": round(ess / wall, 2),
                "ess_per_cpu_s": round(ess / cpu, 2),
            }
        k, n = benchmark.extra_info["numba"], benchmark.extra_info["numpy"]
        benchmark.extra_info["ratio_ess_per_s"] = round(k["ess_per_s"] / n["ess_per_s"], 2)
        benchmark.extra_info["ratio_ess_per_cpu_s"] = round(k["ess_per_cpu_s"] / n["ess_per_cpu_s"], 2)

    benchmark.pedantic(run_both, rounds=1, iterations=1)
    for res in runs.values():
        assert res.n_steps == steps
        assert res.draws.shape[0] == settings.n_ensembles * settings.n_walkers
        assert res.draws.shape[2] == post.ndim
        assert np.all(np.isfinite(res.diagnostics.ess_bulk)) and res.diagnostics.min_ess_bulk > 0
        assert np.all(np.isfinite(res.log_prob))
    # the two backends give the same log posterior on the kernel's kept draws
    x = post.to_x(runs["numba"].flat()[::50])
    monkeypatch.setenv(KERNEL_VARIABLE, "numpy")
    lp_numpy = post.log_prob(x)
    monkeypatch.setenv(KERNEL_VARIABLE, "numba")
    np.testing.assert_allclose(post.log_prob(x), lp_numpy, rtol=0, atol=1e-3)
