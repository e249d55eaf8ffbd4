"""Small, fast posterior problems for the Bayesian tests."""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import Posterior, find_map
from bayespelvis.frf.data import simulate
from tests.conftest import specimen


@pytest.fixture(scope="session")
def case7_updating(model):
    """Case 7 on a specimen (seed 7, +-15 %), the 56 updating lines of its recording with Eq. 8 noise (seed 11).

    Returns data and truth. The recording's noise (g = 5e-6 max|alpha| over 0.05 Hz lines) leaves several
    parameters prior-dominated on the 12 screening lines (relative SD up to 0.6), so the posterior tests use 56.
    """
    theta = specimen(model, 7, seed=7)
    data = simulate(model, theta, "updating", noise=True, rng=np.random.default_rng(11))
    return data, theta


@pytest.fixture(scope="session")
def posterior7(model, case7_updating):
    data, _ = case7_updating
    return Posterior(FRFLikelihood(model, data, model.parameters.names))


@pytest.fixture(scope="session")
def map7(posterior7, case7_updating):
    return find_map(posterior7, case7_updating[1])
