"""Small, fast posterior problems for the Bayesian tests."""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import Posterior, find_map
from bayespelvis.frf.data import simulate
from bayespelvis.model.cases import CASES


@pytest.fixture(scope="session")
def case7_screening(model):
    """Case 7 on the 12-line screening grid with Eq. 8 noise (seed 11): data, truth."""
    theta = CASES[7].theta(model)
    data = simulate(model, theta, "screening", noise=True, rng=np.random.default_rng(11))
    return data, theta


@pytest.fixture(scope="session")
def posterior7(model, case7_screening):
    data, _ = case7_screening
    return Posterior(FRFLikelihood(model, data, model.parameters.names))


@pytest.fixture(scope="session")
def map7(posterior7, case7_screening):
    return find_map(posterior7, case7_screening[1])
