"""The compiled kernel against the NumPy path, in the same run (pytest-benchmark; `make bench`).

Issue 13's targets (medians on 2 cores): log-likelihood of 28 FRFs x 56 lines for one vector <= 50 us,
a batch of 64 <= 2 ms; 28 FRFs on the 11001-line grid <= 3 ms; the Jacobian of 20 parameters on 56 lines
>= 3x faster than the NumPy path. Every group holds the kernel (``numba``, threads by the thread policy or
``-1``/``-2`` threads) and the NumPy reference (``numpy``); docs/kernel.md records a run.
"""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis._threads import KERNEL_THREADS_VARIABLE
from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.frf._kernel import KERNEL_VARIABLE
from bayespelvis.frf.data import simulate
from bayespelvis.frf.derivatives import ModalJacobian
from bayespelvis.frf.grids import MODAL_GRID, UPDATING_GRID
from bayespelvis.frf.modal_route import ModalEvaluator
from bayespelvis.frf.synthesis import frf_poles
from bayespelvis.model.cases import CASES
from bayespelvis.update.cost import UpdateCost

ROUTES = ["numba", "numpy"]
THREADED = ["numba-1", "numba-2", "numpy"]


@pytest.fixture
def route(request, monkeypatch):
    """Select the backend (and the kernel's threads) named by the test's ``route`` parameter."""
    name, _, threads = request.param.partition("-")
    monkeypatch.setenv(KERNEL_VARIABLE, name)
    if threads:
        monkeypatch.setenv(KERNEL_THREADS_VARIABLE, threads)
    return request.param


@pytest.fixture(scope="module")
def lik7(model):
    theta = CASES[7].theta(model)
    data = simulate(model, theta, "updating", noise=True, rng=np.random.default_rng(1))
    return FRFLikelihood(model, data, model.parameters.names), theta


def _pool(theta, n=256, spread=0.05, seed=0):
    return theta * np.random.default_rng(seed).uniform(1 - spread, 1 + spread, (n, theta.size))


@pytest.mark.parametrize("route", ROUTES, indirect=True)
@pytest.mark.benchmark(group="kernel-loglik-56-lines-one")
def test_loglik_one_vector(benchmark, lik7, route):
    lik, theta = lik7
    pool, state = _pool(theta), {"i": 0}

    def call():
        state["i"] = (state["i"] + 1) % len(pool)
        return lik(pool[state["i"]])

    assert np.isfinite(benchmark(call))


@pytest.mark.parametrize("route", THREADED, indirect=True)
@pytest.mark.benchmark(group="kernel-loglik-56-lines-batch-64")
def test_loglik_batch_of_64(benchmark, lik7, route):
    lik, theta = lik7
    batch = _pool(theta, 64, seed=1)
    assert benchmark(lambda: lik(batch)).shape == (64,)


@pytest.mark.parametrize("route", THREADED, indirect=True)
@pytest.mark.benchmark(group="kernel-frf-11001-lines")
def test_frf_11001_lines(benchmark, model, route):
    ev = ModalEvaluator(model, MODAL_GRID.omega)
    pool, state = _pool(CASES[7].theta(model), 16), {"i": 0}

    def call():
        state["i"] = (state["i"] + 1) % len(pool)
        return ev(pool[state["i"]])

    assert benchmark(call).shape == (28, 11001)


@pytest.mark.benchmark(group="kernel-frf-11001-lines")
def test_frf_11001_lines_pole_residue_route(benchmark, model):
    """The route ``frf`` takes above 600 lines for polynomial terms (the NumPy baseline of the target)."""
    pool, state = _pool(CASES[7].theta(model), 16), {"i": 0}

    def call():
        state["i"] = (state["i"] + 1) % len(pool)
        return frf_poles(model, pool[state["i"]], MODAL_GRID.omega)

    assert benchmark(call).shape == (28, 11001)


@pytest.mark.parametrize("route", ROUTES, indirect=True)
@pytest.mark.benchmark(group="kernel-jacobian-20-56-lines")
def test_jacobian_20_parameters(benchmark, model, route):
    jac = ModalJacobian(model, UPDATING_GRID.omega)
    out = np.empty((28, 56, 20), dtype=complex)
    pool, state = _pool(CASES[7].theta(model)), {"i": 0}

    def call():
        state["i"] = (state["i"] + 1) % len(pool)
        return jac.frf_jacobian_ofp(pool[state["i"]], out=out)

    assert benchmark(call)[1].shape == (28, 56, 20)


@pytest.mark.parametrize("route", ROUTES, indirect=True)
@pytest.mark.benchmark(group="kernel-update-cost-56-lines")
def test_update_residuals_and_jacobian(benchmark, model, route):
    data = simulate(model, CASES[7].theta(model), "updating", noise=True, rng=np.random.default_rng(7))
    cost = UpdateCost(model, data, "B")
    out = np.empty((cost.n_residuals, cost.n_free))
    x7 = cost.x_of(CASES[7].theta(model))
    pool, state = _pool(x7), {"i": 0}

    def call():
        state["i"] = (state["i"] + 1) % len(pool)
        return cost.residuals_jacobian(pool[state["i"]], out=out)

    assert benchmark(call)[1].shape == (3136, 20)
