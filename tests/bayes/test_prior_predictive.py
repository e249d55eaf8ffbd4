"""Prior predictive FRF bands: the truth's data lie inside them, data in the wrong unit do not."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.prior_predictive import prior_predictive
from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import simulate
from bayespelvis.model.cases import CASES
from bayespelvis.plots.bayes import plot_prior_predictive
from tests.conftest import specimen


def _lik(model, data):
    return FRFLikelihood(model, data, model.parameters.names)


N_DRAWS = 300  # enough for the 0.15 % / 99.85 % quantiles to be stable to a few percent of the band


@pytest.mark.parametrize("case", sorted(CASES))
def test_data_of_every_case_lie_inside_the_prior_band(model, case):
    data = simulate(
        model, specimen(model, case, seed=300 + case), "updating", noise=True, rng=np.random.default_rng(case)
    )
    pp = prior_predictive(_lik(model, data), np.random.default_rng(0), n_draws=N_DRAWS)
    assert pp.bands.shape == (5, 28, 56)
    assert np.all(np.diff(pp.bands, axis=0) >= 0)
    assert pp.inside >= 0.95  # measured 0.969-0.998 over the 7 cases


def test_data_in_millimetres_fall_outside_the_prior_band(model, case7_updating):
    data, _ = case7_updating
    wrong = replace(data, H=data.H * 1000.0)  # mm/N read as m/N
    pp = prior_predictive(_lik(model, wrong), np.random.default_rng(0), n_draws=N_DRAWS)
    assert pp.inside < 0.05  # measured 0.004 on the 56 lines


def test_prior_predictive_plot(model, case7_updating):
    data, _ = case7_updating
    pp = prior_predictive(_lik(model, data), np.random.default_rng(0), n_draws=50)
    fig = plot_prior_predictive(pp, outputs=["drive", "sacrum.p1.y"])
    assert len(fig.axes) == 2 and "inside the outer band" in fig.axes[0].get_title()
    with pytest.raises(DataError, match=r"outputs \['nowhere'\] are not in the prior predictive result"):
        plot_prior_predictive(pp, outputs=["nowhere"])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_draws": 5}, r"n_draws 5: need at least 20 prior draws"),
        ({"levels": (0.5,)}, r"levels \[0\.5\]: need >= 2 increasing probabilities"),
        ({"levels": (0.9, 0.1)}, r"levels \[0\.9, 0\.1\]: need >= 2 increasing"),
        ({"levels": (0.0, 0.5)}, r"levels \[0\.0, 0\.5\]: need >= 2 increasing probabilities in \(0, 1\)"),
    ],
)
def test_bad_arguments(model, case7_updating, kwargs, message):
    data, _ = case7_updating
    with pytest.raises(ParameterError, match=message):
        prior_predictive(_lik(model, data), np.random.default_rng(0), **kwargs)
