"""One local fit: convergence from inside the basin, the paper's cost tolerance, early stop, checks."""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.errors import ParameterError
from bayespelvis.update.cost import UpdateCost
from bayespelvis.update.local import PAPER_COST_TOL, local_fit
from tests.update.conftest import NOISE_FREE_RTOL, case_data, case_truth


def test_local_fit_converges_from_one_percent(model):
    """From 1 % off case 7's specimen (4 of 4 draws converge, measured).

    Not every specimen's basin reaches 1 %: on case 3's (a mode 0.04 Hz above the 10 Hz line) 1 of 4 such starts
    converges within the 400 evaluations, on case 1's (a mode 0.05 Hz below 290 Hz) 2 of 4 (test_landscape: a mode
    crossing a line is a wall).
    """
    truth = case_truth(7)
    cost = UpdateCost(model, case_data(7), "B")
    x0 = cost.x_of(truth) * np.random.default_rng(0).uniform(0.99, 1.01, 20)
    f = local_fit(cost, x0)
    assert f.success and f.status in (1, 2, 3, 4)
    assert np.max(np.abs(f.x - cost.x_of(truth))) <= NOISE_FREE_RTOL
    assert f.cost < 1e-24 < f.cost0 and f.nfev >= f.njev >= 1
    assert f.grid_lines == 56


def test_paper_cost_tolerance_stops_early(model):
    truth = case_truth(7)
    cost = UpdateCost(model, case_data(7), "B")
    x0 = cost.x_of(truth) * np.random.default_rng(0).uniform(0.99, 1.01, 20)
    f = local_fit(cost, x0, cost_tol=PAPER_COST_TOL)
    assert f.status == -2 and f.success
    assert f.cost < 1e-15  # the accepted step that triggered the stop lowered J by less than 1e-17


def test_stop_below_ends_a_screening_as_soon_as_it_is_accepted(model):
    truth = case_truth(7)
    cost = UpdateCost(model, case_data(7), "B")
    x0 = cost.x_of(truth) * np.random.default_rng(0).uniform(0.99, 1.01, 20)
    full = local_fit(cost, x0)
    early = local_fit(cost, x0, stop_below=1e-13)
    assert early.status == -2 and early.cost < 1e-13 and early.nfev < full.nfev


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"step": 0.0}, "step must be a positive number"),
        ({"max_nfev": 0}, "max_nfev"),
        ({"ftol": -1.0}, "ftol"),
        ({"cost_tol": 0.0}, "cost_tol"),
        ({"stop_below": -1.0}, "stop_below"),
    ],
)
def test_local_fit_rejects_bad_options(model, kwargs, match):
    cost = UpdateCost(model, case_data(7), "A")
    with pytest.raises(ParameterError, match=match):
        local_fit(cost, np.ones(18), **kwargs)
