"""Speed of the updating (pytest-benchmark; `make bench` reports medians).

Targets (issue 4): one 56-line residual + Jacobian evaluation for 20 parameters <= 1 ms; the full version B
global search of one case <= 30 s on one core (the median over the 7 cases is measured by
``analysis/update_global_search.py``). Issue 9: updating one specimen of an open model (``models/pelvis-sensors.toml``,
21 parameters, a non-diagonal M) <= 30 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.frf.data import simulate
from bayespelvis.frf.grids import SCREENING_GRID
from bayespelvis.model.cases import CASES
from bayespelvis.update.cost import UpdateCost, on_grid
from bayespelvis.update.equation_error import equation_error_estimate
from bayespelvis.update.search import global_search
from tests.update.conftest import example_model, specimen_errors, specimen_truth


@pytest.fixture(scope="module")
def data7(model):
    return simulate(model, CASES[7].theta(model), "updating", noise=True, rng=np.random.default_rng(7))


@pytest.fixture
def points():
    """Fresh dimensionless points, so that nothing is cached between calls."""
    pool = np.random.default_rng(0).uniform(0.95, 1.05, (256, 20))
    pool[:, 18:] = np.random.default_rng(1).uniform(0.5, 1.5, (256, 2))
    state = {"i": 0}

    def next_point():
        state["i"] = (state["i"] + 1) % len(pool)
        return pool[state["i"]]

    return next_point


@pytest.mark.benchmark(group="update-cost-56-lines")
def test_residuals_and_jacobian_56_lines_20_parameters(benchmark, model, data7, points):
    """As the optimiser calls it: the Jacobian written into one reused array (local_fit does the same)."""
    cost = UpdateCost(model, data7, "B")
    out = np.empty((cost.n_residuals, cost.n_free))
    r, jac = benchmark(lambda: cost.residuals_jacobian(points(), out=out))
    assert np.shares_memory(jac, out) and jac.shape == (3136, 20) and r.shape == (3136,)


@pytest.mark.benchmark(group="update-cost-56-lines")
def test_residuals_and_jacobian_56_lines_fresh_arrays(benchmark, model, data7, points):
    cost = UpdateCost(model, data7, "B")
    benchmark(lambda: cost.residuals_jacobian(points()))


@pytest.mark.benchmark(group="update-cost-56-lines")
def test_residuals_56_lines(benchmark, model, data7, points):
    cost = UpdateCost(model, data7, "B")
    r = benchmark(lambda: cost.residuals(points()))
    assert r.shape == (3136,)


@pytest.mark.benchmark(group="update-cost-12-lines")
def test_residuals_and_jacobian_12_lines(benchmark, model, data7, points):
    cost = UpdateCost(model, on_grid(data7, SCREENING_GRID), "B")
    out = np.empty((cost.n_residuals, cost.n_free))
    benchmark(lambda: cost.residuals_jacobian(points(), out=out))


@pytest.mark.benchmark(group="update-search")
def test_equation_error_estimate(benchmark, model, data7):
    est = benchmark(lambda: equation_error_estimate(model, data7, "B"))
    assert est.theta.shape == (20,)


@pytest.mark.benchmark(group="update-search")
def test_global_search_version_b_case_7(benchmark, model, data7):
    r = benchmark.pedantic(
        lambda: global_search(model, data7, "B", n_starts=8, rng=np.random.default_rng(0)), rounds=3, iterations=1
    )
    assert r.n_local_fits == 10  # start, confirming repeat, 8 Latin-hypercube starts


@pytest.fixture(scope="module")
def sensors_specimen():
    """A specimen (+-15 %) of pelvis-sensors.toml with 4 g sensors, case 7, Eq. 8 noise of the recording."""
    model = example_model("pelvis-sensors.toml")
    truth = specimen_truth(model, 7, seed=3, added=("m_sensor", 0.004))
    return model, truth, simulate(model, truth, "updating", noise=True, rng=np.random.default_rng(7))


@pytest.mark.benchmark(group="update-search")
def test_equation_error_estimate_pelvis_sensors(benchmark, sensors_specimen):
    model, _, data = sensors_specimen
    est = benchmark(lambda: equation_error_estimate(model, data, "B"))
    assert est.profile.shape == (21, 21)


@pytest.mark.benchmark(group="update-search")
def test_global_search_pelvis_sensors_specimen(benchmark, sensors_specimen):
    """As ``update models/pelvis-sensors.toml --case 7 --specimen 3``: the equation-error start and 4 starts."""
    model, truth, data = sensors_specimen
    r = benchmark.pedantic(
        lambda: global_search(model, data, "B", n_starts=4, rng=np.random.default_rng(0)), rounds=3, iterations=1
    )
    assert r.cost <= 1.05 * r.noise_floor
    assert specimen_errors(model, r.theta, truth)["m_sensor"] <= 0.02  # the check for a 4 g sensor
