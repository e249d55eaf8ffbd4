"""The paper's procedure (Section 3.3.2): acceptance, thresholds, behaviour with Eq. 8 noise."""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.errors import ParameterError
from bayespelvis.frf.grids import SCREENING_GRID
from bayespelvis.model.cases import get_case
from bayespelvis.update.cost import UpdateCost, on_grid
from bayespelvis.update.paper import PAPER_THRESHOLD_B, paper_procedure, screening_threshold
from bayespelvis.update.search import noise_floor
from tests.update.conftest import FACTOR_ATOL, PHYSICAL_RTOL, case_data, recovery_errors

#: The paper's termination (an accepted step lowering J by < 1e-17) leaves errors of this order on noise-free data.
PAPER_TERMINATION_RTOL = 1e-4


def test_noise_free_version_b_is_accepted_and_exact(model):
    truth = get_case(7).theta(model)
    r = paper_procedure(model, case_data(7), "B", centre=truth, max_trials=50, rng=np.random.default_rng(0))
    assert r.success and r.method == "paper" and r.threshold == PAPER_THRESHOLD_B
    accepted = [t for t in r.trials if t.accepted]
    assert len(accepted) == 1 and accepted[0] is r.trials[-1] and accepted[0].screening.cost < 1e-13
    assert all(t.full is None for t in r.trials[:-1])
    assert r.trials[-1].full.status == -2  # stopped by the paper's tolerance on the cost
    phys, fac = recovery_errors(r.theta, truth)
    assert phys <= PAPER_TERMINATION_RTOL and fac <= PAPER_TERMINATION_RTOL
    assert r.n_local_fits == len(r.trials) + 1


def test_with_eq8_noise_the_papers_threshold_is_below_the_noise_floor(model):
    """g = 5e-6 max|alpha| (the static line): the screening floor is ~8.8e-13 > 1e-13, so no start is accepted."""
    data = case_data(1, seed=7)
    truth = get_case(1).theta(model)
    screen = UpdateCost(model, on_grid(data, SCREENING_GRID), "B")
    assert noise_floor(screen) == pytest.approx(8.8e-13, rel=0.01)
    r = paper_procedure(model, data, "B", centre=truth, max_trials=3, rng=np.random.default_rng(0))
    assert not r.success and len(r.trials) == 3 and not any(t.accepted for t in r.trials)
    assert min(t.screening.cost for t in r.trials) > PAPER_THRESHOLD_B
    assert r.message == "no full fit was made"


def test_noise_threshold_accepts_the_global_basin(model):
    data = case_data(5, seed=8)
    truth = get_case(5).theta(model)
    r = paper_procedure(model, data, "B", centre=truth, threshold="noise", max_trials=100, rng=np.random.default_rng(1))
    assert r.success
    phys, fac = recovery_errors(r.theta, truth)
    assert phys <= PHYSICAL_RTOL and fac <= FACTOR_ATOL


def test_version_a_threshold_is_the_cost_at_nominal(model):
    data = case_data(2, seed=1)
    screen = UpdateCost(model, on_grid(data, SCREENING_GRID), "A")
    x = np.ones(18)
    assert screening_threshold(screen, "A", None, x) == pytest.approx(screen.cost(x))
    assert screening_threshold(screen, "A", "noise", x) == pytest.approx(screen.cost(x))
    assert screening_threshold(screen, "B", 3e-12, x) == 3e-12


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"start_range": 0.0}, ParameterError, "start_range"),
        ({"max_trials": 0}, ParameterError, "max_trials"),
        ({"factor_range": (1.0, 0.0)}, ParameterError, "factor_range"),
        ({"threshold": "low"}, ParameterError, "threshold 'low'"),
        ({"threshold": -1.0}, ParameterError, "positive number"),
        ({"centre": np.ones((2, 20))}, ParameterError, "one full parameter vector"),
    ],
)
def test_paper_procedure_rejects_bad_options(model, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        paper_procedure(model, case_data(1), "B", **{"max_trials": 1, **kwargs})


def test_noise_threshold_needs_the_noise_amplitude(model):
    with pytest.raises(ParameterError, match="noise_g"):
        paper_procedure(model, case_data(1), "B", threshold="noise", max_trials=1)
