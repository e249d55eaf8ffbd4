"""FRF figures take data objects and return figures (no show)."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from bayespelvis.errors import DataError
from bayespelvis.frf.data import simulate
from bayespelvis.model.cases import CASES
from bayespelvis.plots.frf import plot_drive_point, plot_frf_overview


def test_drive_point_figure(model, tmp_path):
    noisy = simulate(model, CASES[7].theta(model), "screening", noise=True, rng=np.random.default_rng(0))
    clean = simulate(model, CASES[7].theta(model), "screening")
    fig = plot_drive_point(noisy, reference=clean, modes_hz=[10.0, 100.0])
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert len(ax.lines) == 4  # noisy, clean, 2 mode markers
    np.testing.assert_allclose(ax.lines[0].get_ydata(), np.abs(noisy.H[-1]))
    fig.savefig(tmp_path / "f.png")


def test_overview_figure_has_one_panel_per_body_group(model):
    a = simulate(model, CASES[1].theta(model), "screening")
    b = simulate(model, CASES[7].theta(model), "screening")
    fig = plot_frf_overview([a, b], ["case 1", "case 7"])
    assert len(fig.axes) == 4
    assert sum(len(ax.lines) for ax in fig.axes) == 2 * 28


def test_unknown_channel(model):
    a = simulate(model, CASES[1].theta(model), "screening")
    with pytest.raises(DataError, match=r"no FRF labelled 'hip'"):
        plot_drive_point(a, label="hip")
