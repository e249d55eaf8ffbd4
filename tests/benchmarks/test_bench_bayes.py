"""Speed of the Bayesian layer (pytest-benchmark; `make bench`).

Targets (issue 5): log-likelihood of one parameter vector on the 56-line grid <= 150 us, of a batch of 64
<= 3 ms; with the 9 sensor masses of ``models/pelvis-sensors.toml`` (non-diagonal M) <= 1.5x the paper
model's (issue 9); 1000 posterior draws through the fixed-point solver <= 15 s. (ESS per second of a full case-7 run is
measured by analysis/bayes_coverage.py and reported in the notes.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.modal_posterior import modal_posterior
from bayespelvis.frf.data import simulate
from bayespelvis.model.assembly import build_model
from bayespelvis.model.cases import CASES
from bayespelvis.model.spec import load_model


@pytest.fixture(scope="module")
def lik7(model):
    theta = CASES[7].theta(model)
    data = simulate(model, theta, "updating", noise=True, rng=np.random.default_rng(1))
    return FRFLikelihood(model, data, model.parameters.names), theta


@pytest.fixture(scope="module")
def lik7_sensors():
    model = build_model(load_model(Path(__file__).parents[2] / "models" / "pelvis-sensors.toml"))
    theta = CASES[7].theta(model)
    data = simulate(model, theta, "updating", noise=True, rng=np.random.default_rng(1))
    return FRFLikelihood(model, data, model.parameters.names), theta


@pytest.mark.parametrize("which", ["paper", "sensors"])
@pytest.mark.benchmark(group="log-likelihood-56-lines")
def test_log_likelihood_one_vector(benchmark, lik7, lik7_sensors, which):
    lik, theta = lik7 if which == "paper" else lik7_sensors
    pool = theta * np.random.default_rng(0).normal(1, 1e-5, (256, theta.size))
    state = {"i": 0}

    def call():
        state["i"] = (state["i"] + 1) % 256
        return lik(pool[state["i"]])

    assert np.isfinite(benchmark(call))


@pytest.mark.benchmark(group="log-likelihood-56-lines")
def test_log_likelihood_batch_of_64(benchmark, lik7):
    lik, theta = lik7
    batch = theta * np.random.default_rng(0).normal(1, 1e-5, (64, theta.size))
    out = benchmark(lambda: lik(batch))
    assert out.shape == (64,)


@pytest.mark.benchmark(group="modal-posterior")
def test_1000_draws_through_the_fixed_point_solver(benchmark, model):
    theta = CASES[7].theta(model)
    n = 20 if benchmark.disabled else 1000  # the default suite only checks that it runs
    draws = theta * np.random.default_rng(0).normal(1, 1e-4, (n, theta.size))
    result = benchmark.pedantic(lambda: modal_posterior(model, draws, theta, n_draws=None), rounds=1, iterations=1)
    assert result.frequency_hz.shape == (n, 18)
