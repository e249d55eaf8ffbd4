"""The Latin-hypercube box stays a box when the optimum of an absolute parameter lies outside its range."""

from __future__ import annotations

import numpy as np

from bayespelvis.frf.data import simulate
from bayespelvis.update.cost import UpdateCost
from bayespelvis.update.search import latin_hypercube, start_box
from tests.conftest import specimen


def test_an_optimum_beyond_a_factor_range_gives_a_valid_box(model):
    """A baseline that absorbs missing physics can put f_k at 2.9, above its range [0, 2] (seen in diagnose)."""
    data = simulate(model, specimen(model, 7, seed=1), "updating")
    cost = UpdateCost(model, data, "B")
    centre = cost.x_of(cost.fixed)
    centre[cost.names.index("f_k")] = 2.9
    lower, upper = start_box(cost, 0.1, centre)
    assert np.all(lower <= upper)
    i = cost.names.index("f_k")
    assert lower[i] < upper[i] <= 2.0 + 1e-12  # centred on the edge of the range, inside the bounds
    starts = latin_hypercube(4, lower, upper, np.random.default_rng(0))
    assert np.all((starts >= lower) & (starts <= upper))
