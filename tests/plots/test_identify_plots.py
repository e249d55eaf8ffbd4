"""Identification figures: built from result objects, returned, never shown."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from bayespelvis.errors import DataError
from bayespelvis.identify import polymax
from bayespelvis.identify._input import prepare
from bayespelvis.identify.evaluation import Truth, compare
from bayespelvis.identify.indicators import cmif
from bayespelvis.plots.identify import plot_case_errors, plot_mac_matrices, plot_stabilization
from tests.identify.conftest import modal_system


@pytest.fixture(scope="module")
def identified():
    data, poles, shapes = modal_system(np.linspace(0.0, 300.0, 1201), [30.0, 80.0, 200.0], [0.01] * 3, n_out=4)
    return data, polymax(data, order_max=20), Truth("exact", poles, shapes.astype(complex))


@pytest.mark.parametrize("log_frequency", [False, True])
def test_stabilization_figure(identified, log_frequency):
    data, r, _ = identified
    b = prepare(data)
    fig = plot_stabilization(r, indicator=(b.frequency_hz, cmif(b)[0]), log_frequency=log_frequency)
    assert isinstance(fig, Figure) and len(fig.axes) == 2


def test_case_errors_and_mac_figures(identified):
    _, r, truth = identified
    c = compare(r, truth)
    fig = plot_case_errors({1: c, 2: c}, "test", reference="paper")
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    fig = plot_mac_matrices([c, c], ["a", "b"], "MAC")
    assert isinstance(fig, Figure)


def test_plots_reject_what_they_cannot_draw(identified):
    from dataclasses import replace

    _, r, truth = identified
    with pytest.raises(DataError, match="holds no stabilization diagram"):
        plot_stabilization(replace(r, diagram=None))
    with pytest.raises(DataError, match="no comparisons"):
        plot_case_errors({}, "x")
    with pytest.raises(DataError, match="1 comparisons for 2 titles"):
        plot_mac_matrices([compare(r, truth)], ["a", "b"], "x")
