"""Figures of the updating study are built from result objects and returned, never shown."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from bayespelvis.errors import DataError
from bayespelvis.frf.grids import UPDATING_GRID
from bayespelvis.plots.update import plot_bias, plot_landscape, plot_mac_cases, plot_search_log
from bayespelvis.update.evaluation import compare_to_truth
from bayespelvis.update.landscape import line_crossings, parameter_sweeps
from bayespelvis.update.paper import paper_procedure
from tests.update.conftest import case_data, case_truth


def test_landscape_figure(model):
    truth = case_truth(7)
    sw = parameter_sweeps(model, case_data(7), truth, names=["m_ili_L", "k_ps_L", "c_p"], n_points=41)
    cr = {"m_ili_L": line_crossings(model, sw, "m_ili_L", UPDATING_GRID.frequency_hz, stride=4)}
    fig = plot_landscape(sw, crossings=cr, ncols=2)
    assert isinstance(fig, Figure)
    assert sum(ax.get_visible() for ax in fig.axes) == 3
    with pytest.raises(DataError, match="was not swept"):
        plot_landscape(sw, names=["k_il_L"])


def test_bias_and_mac_figures(model):
    comps = {}
    for case in (1, 7):
        truth = case_truth(case)
        const = truth.copy()
        const[18:] = 0.0
        comps[case] = compare_to_truth(model, const, truth)
    fig = plot_bias(comps, model.parameters.names[:18], title="constant model")
    assert len(fig.axes) == 3 and len(fig.axes[2].lines) >= 18
    fig = plot_mac_cases(comps)
    assert isinstance(fig, Figure)
    with pytest.raises(DataError, match="at least one"):
        plot_bias({}, ())


def test_search_log_figure(model):
    r = paper_procedure(model, case_data(3), "B", centre=case_truth(3), max_trials=5, rng=np.random.default_rng(0))
    fig = plot_search_log(r)
    assert fig.axes[0].get_yscale() == "log"
