"""Figures of ``diagnose``: each returns a Figure with the axes, labels and marks its result object asks for."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure
from numpy.testing import assert_allclose

from bayespelvis.bayes.posterior import MapResult
from bayespelvis.diagnose.candidates import FAMILIES, library
from bayespelvis.diagnose.localize import mode_bands, residual_map
from bayespelvis.diagnose.screen import extended_model
from bayespelvis.diagnose.select import LOG_BF_THRESHOLD, Refit
from bayespelvis.errors import DataError
from bayespelvis.plots.diagnose import (
    band_tick_labels,
    plot_added_parameters,
    plot_candidates,
    plot_modal_table,
    plot_residual_map,
)

CHANNELS = ("a.x", "a.y", "b.x", "drive")
HOT = [(1, 1), (3, 2)]  # (channel, band) cells given a misfit far above the noise


def _map(hot=HOT, channels=CHANNELS, seed=0):
    f = np.linspace(0.0, 100.0, 201)
    bands = mode_bands(f, np.array([20.0, 60.0]), np.array([0.05, 0.05]))
    nb = len(bands.labels)
    rng = np.random.default_rng(seed)
    mean = np.full(len(channels) * nb, 10.0)
    var = np.full_like(mean, 20.0)
    stat = mean + np.sqrt(var) * rng.uniform(-1, 1, mean.size)  # within the noise
    for c, b in hot:
        stat[c * nb + b] = 500.0
    return residual_map(channels, bands, stat, mean, var, q=0.05)


@pytest.fixture(scope="module")
def refit(model):
    """A sensor-mass refit (the library's candidate on the default model) with a MAP and Laplace SD of its own."""
    cand = next(c for c in library(model) if c.family == "sensor_mass")
    ext = extended_model(model, cand)
    names = (*model.free_parameters(), "m_sensor")
    theta = ext.parameters.nominal.copy()
    theta[ext.parameters.index("m_sensor")] = 0.004
    n = len(names)
    res = MapResult(np.zeros(n), theta[ext.parameters.indices(names)], 0.0, np.eye(n), True, "ok", 1)
    return Refit(cand, ext, names, res, theta, 10.0, 7.5, {"m_sensor": (0.004, 1e-4)}, 1)


def test_residual_map_before_and_after_has_band_and_channel_labels_and_marks_discoveries():
    before, after = _map(), _map(hot=[])
    assert before.significant.sum() == len(HOT) and not after.significant.any()
    fig = plot_residual_map(before, after)
    assert isinstance(fig, Figure)
    ax_before, ax_after, colorbar = fig.axes
    assert [t.get_text() for t in ax_before.get_xticklabels()] == band_tick_labels(before)
    assert band_tick_labels(before)[0].startswith("gap  0-") and "mode 1" in band_tick_labels(before)[1]
    assert [t.get_text() for t in ax_before.get_yticklabels()] == list(CHANNELS)
    assert ax_before.get_ylabel() == "channel" and "band" in ax_before.get_xlabel()
    marks = ax_before.collections[0].get_offsets()  # one square per discovery, at (band, channel)
    assert sorted(map(tuple, np.asarray(marks).astype(int))) == sorted((b, c) for c, b in HOT)
    assert not ax_after.collections and "0 of" in ax_after.get_title()
    assert "z" in colorbar.get_ylabel()
    assert ax_before.images[0].norm is ax_after.images[0].norm  # one colour scale for both


def test_residual_map_alone_and_mismatched_channels():
    assert len(plot_residual_map(_map(), titles=("baseline",)).axes) == 2
    with pytest.raises(DataError, match="different channels"):
        plot_residual_map(_map(), _map(channels=("p", "q", "r", "s")))
    with pytest.raises(DataError, match="1 titles for 2 maps"):
        plot_residual_map(_map(), _map(), titles=("only one",))


def test_candidate_chart_has_every_family_and_both_thresholds(refit):
    family_p = {f: 0.5 for f in FAMILIES} | {"sensor_mass": 1e-3}
    fig = plot_candidates(family_p, [refit], alpha=0.01, accepted="sensor_mass", n_boot=999)
    ax_p, ax_b = fig.axes
    assert [t.get_text() for t in ax_p.get_yticklabels()] == list(FAMILIES)
    heights = [p.get_width() for p in ax_p.patches]
    assert_allclose(heights[0], 3.0)
    assert_allclose(heights[1:], -np.log10(0.5))
    lines_p = [ln.get_xdata()[0] for ln in ax_p.get_lines()]
    assert_allclose(sorted(lines_p), sorted([-np.log10(0.005), 3.0]))  # alpha / 2 and the bootstrap floor
    lines_b = [ln.get_xdata()[0] for ln in ax_b.get_lines()]
    assert LOG_BF_THRESHOLD in lines_b
    bars = [p.get_width() for p in ax_b.patches]
    assert 7.5 in bars and pytest.approx(7.5 - np.log(2.0)) in bars  # log B and with the prior width doubled
    assert sum("not refitted" in t.get_text() for t in ax_b.texts) == len(FAMILIES) - 1
    with pytest.raises(DataError):
        plot_candidates({})


def test_added_parameter_is_drawn_over_its_prior_support(refit):
    fig = plot_added_parameters([refit])
    ax = fig.axes[0]
    assert ax.get_xlabel() == "m_sensor (kg)"
    assert_allclose(ax.get_xlim(), (0.0, 0.02))  # the library's prior: uniform 0-20 g
    x, y = ax.get_lines()[0].get_data()
    assert_allclose(x[np.argmax(y)], 0.004, atol=2e-6)
    assert_allclose(y.max(), 1 / (1e-4 * np.sqrt(2 * np.pi)), rtol=1e-3)
    assert "0.004 +- 0.0001 kg" in ax.get_title()
    assert len(ax.child_axes) == 1  # the zoom on MAP +- 4 SD (the posterior is 40 times narrower than the prior)
    with pytest.raises(DataError, match="no added parameter"):
        plot_added_parameters([])


def test_a_profile_interval_is_shaded_and_named_in_the_title(refit):
    """An accepted refit's profile interval (skewed: 3.2-5.9 g about a 4 g MAP) is shaded on the axis and its
    zoom, and the title gives the MAP and the interval, not the Laplace SD."""
    from dataclasses import replace

    from bayespelvis.diagnose.select import ParameterInterval

    iv = ParameterInterval(0.004, 1e-4, 0.0032, 0.0059, "profile")
    fig = plot_added_parameters([replace(refit, intervals={"m_sensor": iv})])
    ax = fig.axes[0]
    assert "0.004 kg (MAP), 99.7 %: 0.0032 to 0.0059 kg" in ax.get_title() and "+-" not in ax.get_title()
    for a in (ax, *ax.child_axes):
        (span,) = a.patches
        x0, x1 = span.get_x(), span.get_x() + span.get_width()
        assert_allclose((x0, x1), (0.0032, 0.0059))
    plain = plot_added_parameters([refit]).axes[0].child_axes[0].get_xlim()
    assert_allclose(ax.child_axes[0].get_xlim(), plain)  # the zoom on MAP +- 4 SD keeps its limits


def _modes(n=4):
    rows = [
        {
            "mode": r + 1,
            "model_frequency_hz": 10.0 * (r + 1),
            "model_damping_ratio": 0.01,
            "frequency_model_minus_identified_pct": 0.5 if r else None,
            "damping_model_minus_identified_pct": -2.0,
            "mac": 0.99,
        }
        for r in range(n)
    ]
    after = [dict(row, frequency_model_minus_identified_pct=0.01) for row in rows]
    return {"identified": n - 1, "before": rows, "after": after}


def test_modal_table_before_after():
    fig = plot_modal_table(_modes())
    axes = fig.axes
    assert len(axes) == 3
    assert "frequency" in axes[0].get_ylabel() and "damping" in axes[1].get_ylabel()
    assert axes[2].get_ylabel() == "MAC"
    before, after = axes[0].get_lines()[:2]
    assert np.isnan(before.get_ydata()[0])  # no identified mode paired with mode 1
    assert_allclose(after.get_ydata(), 0.01)
    assert [t.get_text() for t in axes[2].get_xticklabels()] == ["1", "2", "3", "4"]
    with pytest.raises(DataError, match="skipped"):
        plot_modal_table({})


def test_the_report_gives_the_map_and_the_profile_interval_where_one_was_taken(refit):
    """The report's text of an added parameter: MAP +- Laplace SD, or the MAP and its profile interval."""
    from dataclasses import replace

    from bayespelvis.diagnose.select import ParameterInterval
    from bayespelvis.workflows.diagnose_report import _added_text

    assert _added_text(refit) == "m_sensor = 0.004 +- 0.0001 kg"
    iv = ParameterInterval(0.004, 1e-4, 0.0032, 0.0059, "profile")
    assert _added_text(replace(refit, intervals={"m_sensor": iv})) == (
        "m_sensor = 0.004 kg (MAP; 99.7 % profile interval 0.0032 to 0.0059)"
    )
