"""Speed of the forward model (pytest-benchmark; `make bench` reports medians).

Targets (issue 2): 28 FRFs on the 56-point grid for a new parameter vector <= 150 us; 28 FRFs on the
11001-line grid <= 10 ms and >= 20x faster than the direct per-line solve (same group); the fixed-point
modal table of one case <= 10 ms. Issue 9: the same for ``models/pelvis-sensors.toml`` (a point mass off
each body's centre of gravity: non-diagonal M) <= 1.5x the paper model's, FRFs and the updating residual +
Jacobian (the updating group lives here because tests/benchmarks/test_bench_update.py is the paper's).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bayespelvis.frf.data import simulate
from bayespelvis.frf.derivatives import frf_jacobian
from bayespelvis.frf.grids import MODAL_GRID, UPDATING_GRID
from bayespelvis.frf.modal_route import modal_evaluator
from bayespelvis.frf.synthesis import frf, frf_direct, frf_modal, frf_poles
from bayespelvis.modal.exact import exact_poles
from bayespelvis.modal.fixed_point import fixed_point_modes
from bayespelvis.model.assembly import PelvisModel, build_model
from bayespelvis.model.cases import CASES
from bayespelvis.model.spec import load_model
from bayespelvis.update.cost import UpdateCost

MODELS = Path(__file__).parents[2] / "models"


def _cycle(pool: np.ndarray):
    """A function returning the rows of ``pool`` in turn: fresh vectors, so that nothing can be cached."""
    state = {"i": 0}

    def next_row():
        state["i"] = (state["i"] + 1) % len(pool)
        return pool[state["i"]]

    return next_row


def _pool(model: PelvisModel):
    """Parameter vectors +-5 % about case 7."""
    base = CASES[7].theta(model)
    return _cycle(base * np.random.default_rng(0).uniform(0.95, 1.05, (256, base.size)))


@pytest.fixture
def thetas(model):
    return _pool(model)


@pytest.fixture(scope="module")
def sensors():
    """``models/pelvis-sensors.toml``: 9 accelerometer masses, M not diagonal."""
    return build_model(load_model(MODELS / "pelvis-sensors.toml"))


@pytest.mark.benchmark(group="frf-56-lines")
def test_frf_updating_grid_new_parameters_sensors_model(benchmark, sensors):
    w, next_theta = UPDATING_GRID.omega, _pool(sensors)
    h = benchmark(lambda: frf(sensors, next_theta(), w))
    assert h.shape == (28, 56)


def _cost_points(cost: UpdateCost):
    """Dimensionless points of an updating cost +-5 % about case 7."""
    x7 = cost.x_of(CASES[7].theta(cost.model))
    return _cycle(x7 * np.random.default_rng(0).uniform(0.95, 1.05, (256, cost.n_free)))


@pytest.mark.parametrize("which", ["paper", "sensors"])
@pytest.mark.benchmark(group="update-cost-56-lines")
def test_update_residuals_and_jacobian_56_lines(benchmark, model, sensors, which):
    """Version B (20 or 21 parameters) as the optimiser calls it, Jacobian into one reused array."""
    m = model if which == "paper" else sensors
    data = simulate(m, CASES[7].theta(m), "updating", noise=True, rng=np.random.default_rng(7))
    cost = UpdateCost(m, data, "B")
    out = np.empty((cost.n_residuals, cost.n_free))
    point = _cost_points(cost)
    r, jac = benchmark(lambda: cost.residuals_jacobian(point(), out=out))
    assert jac.shape == (3136, m.parameters.size) and r.shape == (3136,)


@pytest.mark.benchmark(group="frf-56-lines")
def test_frf_updating_grid_new_parameters(benchmark, model, thetas):
    w = UPDATING_GRID.omega
    h = benchmark(lambda: frf(model, thetas(), w))
    assert h.shape == (28, 56)


@pytest.mark.benchmark(group="frf-56-lines")
def test_modal_evaluator_updating_grid_new_parameters(benchmark, model, thetas):
    """The precomputed kernel alone (no argument validation, no grid lookup): what frf() costs beyond it."""
    ev = modal_evaluator(model, UPDATING_GRID.omega)
    h = benchmark(lambda: ev(thetas()))
    assert h.shape == (28, 56)


@pytest.mark.benchmark(group="frf-56-lines")
def test_frf_updating_grid_batch_of_64(benchmark, model):
    thetas = CASES[7].theta(model) * np.random.default_rng(1).uniform(0.95, 1.05, (64, 20))
    h = benchmark(lambda: frf_modal(model, thetas, UPDATING_GRID.omega))
    assert h.shape == (64, 28, 56)


@pytest.mark.benchmark(group="frf-56-lines")
def test_frf_updating_grid_direct(benchmark, model, thetas):
    w = UPDATING_GRID.omega
    benchmark(lambda: frf_direct(model, thetas(), w))


@pytest.mark.benchmark(group="jacobian-56-lines")
def test_frf_and_jacobian_updating_grid(benchmark, model, thetas):
    _h, dh = benchmark(lambda: frf_jacobian(model, thetas(), UPDATING_GRID.omega))
    assert dh.shape == (20, 28, 56)


@pytest.mark.benchmark(group="frf-11001-lines")
def test_frf_modal_grid_fast(benchmark, model, thetas):
    h = benchmark(lambda: frf(model, thetas(), MODAL_GRID.omega))
    assert h.shape == (28, 11001)


@pytest.mark.benchmark(group="frf-11001-lines")
def test_frf_modal_grid_direct_per_line(benchmark, model, thetas):
    benchmark.pedantic(lambda: frf_direct(model, thetas(), MODAL_GRID.omega), rounds=5, iterations=1)


@pytest.mark.benchmark(group="modal")
def test_fixed_point_modal_table(benchmark, model):
    r = benchmark(lambda: fixed_point_modes(model, CASES[7].theta(model)))
    assert r.converged.all()


@pytest.mark.benchmark(group="modal")
def test_exact_poles(benchmark, model, thetas):
    benchmark(lambda: exact_poles(model, thetas()))


@pytest.mark.benchmark(group="frf-56-lines")
def test_frf_updating_grid_poles(benchmark, model, thetas):
    benchmark(lambda: frf_poles(model, thetas(), UPDATING_GRID.omega))
