"""Speed of the forward model (pytest-benchmark; `make bench` reports medians).

Targets (issue 2): 28 FRFs on the 56-point grid for a new parameter vector <= 150 us; 28 FRFs on the
11001-line grid <= 10 ms and >= 20x faster than the direct per-line solve (same group); the fixed-point
modal table of one case <= 10 ms.
"""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.frf.derivatives import frf_jacobian
from bayespelvis.frf.grids import MODAL_GRID, UPDATING_GRID
from bayespelvis.frf.modal_route import modal_evaluator
from bayespelvis.frf.synthesis import frf, frf_direct, frf_modal, frf_poles
from bayespelvis.modal.exact import exact_poles
from bayespelvis.modal.fixed_point import fixed_point_modes
from bayespelvis.model.cases import CASES


@pytest.fixture
def thetas(model):
    """Fresh parameter vectors, so that nothing can be cached between calls."""
    rng = np.random.default_rng(0)
    base = CASES[7].theta(model)
    pool = base * rng.uniform(0.95, 1.05, (256, base.size))
    state = {"i": 0}

    def next_theta():
        state["i"] = (state["i"] + 1) % len(pool)
        return pool[state["i"]]

    return next_theta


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
