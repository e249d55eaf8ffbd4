"""The paper's procedure (Section 3.3.2): acceptance, thresholds, behaviour with Eq. 8 noise.

The procedure is the paper's (start sets drawn about the truth, its threshold and tolerance), run on the specimens of
tests/update/conftest.py; no test here reproduces a number of the paper's own, so none takes the book values as the
truth.
"""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.errors import ParameterError
from bayespelvis.frf.grids import MODAL_GRID, SCREENING_GRID
from bayespelvis.frf.synthesis import frf
from bayespelvis.update.cost import UpdateCost, on_grid
from bayespelvis.update.paper import PAPER_THRESHOLD_B, paper_procedure, screening_threshold
from bayespelvis.update.search import noise_floor
from tests.update.conftest import (
    FACTOR_ATOL,
    PHYSICAL_RTOL,
    assert_consistent_with_the_noise,
    case_data,
    case_truth,
    recovery_errors,
)

#: The paper's termination (an accepted step lowering J by < 1e-17) leaves errors of this order on noise-free data.
PAPER_TERMINATION_RTOL = 1e-4


def test_noise_free_version_b_is_accepted_and_exact(model):
    truth = case_truth(7)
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
    """g = 5e-6 max|alpha| of the recording: the 12-line screening floor, 28 x 12 (a + b) g^2 / 2, is far above 1e-13.

    Recomputed from the formula (case 1's specimen: 1.3e-8; 8.8e-13 at the old per-grid g of the book values), so no
    start is accepted.
    """
    data = case_data(1, seed=7)
    truth = case_truth(1)
    screen = UpdateCost(model, on_grid(data, SCREENING_GRID), "B")
    g = 5e-6 * float(np.abs(frf(model, truth, MODAL_GRID.omega)).max())
    floor = 28 * 12 * (1.0 + 10.0) * g**2 / 2
    assert noise_floor(screen) == pytest.approx(floor, rel=1e-12)
    assert floor > 1e3 * PAPER_THRESHOLD_B
    r = paper_procedure(model, data, "B", centre=truth, max_trials=3, rng=np.random.default_rng(0))
    assert not r.success and len(r.trials) == 3 and not any(t.accepted for t in r.trials)
    assert min(t.screening.cost for t in r.trials) > PAPER_THRESHOLD_B
    assert r.message == "no full fit was made"


def test_noise_threshold_accepts_the_global_basin_at_the_old_per_grid_noise(model):
    """g of the 56 lines: the first start set under 1e-13 + 1.5 floors is in the global basin, within the 1 %."""
    data = case_data(5, seed=8, noise_reference="grid")
    truth = case_truth(5)
    r = paper_procedure(model, data, "B", centre=truth, threshold="noise", max_trials=100, rng=np.random.default_rng(1))
    assert r.success
    phys, fac = recovery_errors(r.theta, truth)
    assert phys <= PHYSICAL_RTOL and fac <= FACTOR_ATOL


def test_at_the_recordings_noise_the_noise_threshold_also_accepts_other_basins(model):
    """The recording's g (84 times more in case 5): 12 screening lines no longer tell the basins apart.

    Measured on case 5's specimen, noise seed 8, start seeds 1-12: 4 accepted fits are the global minimum (within 2.5
    SDs), 6 are local minima at 1.16-8.7 times the truth's cost (19-144 SDs off), 2 accept nothing in 100 start sets
    (case 7: 2 of 12 global). The global search (tests/update/test_search.py) reaches the global minimum on such data.
    """
    data = case_data(5, seed=8)
    truth = case_truth(5)
    at_truth = UpdateCost(model, data, "B").cost_theta(truth)
    kw = {"centre": truth, "threshold": "noise", "max_trials": 100}
    local = paper_procedure(model, data, "B", rng=np.random.default_rng(1), **kw)
    assert local.success and local.cost > 1.1 * at_truth  # accepted, and not the global minimum
    best = paper_procedure(model, data, "B", rng=np.random.default_rng(2), **kw)
    assert best.success
    assert_consistent_with_the_noise(model, data, best, truth)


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
