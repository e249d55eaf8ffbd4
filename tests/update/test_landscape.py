"""Fig. 12: one-parameter sweeps, their local minima, and the grid lines that make the walls."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import find_peaks

from bayespelvis.errors import ParameterError
from bayespelvis.frf.grids import UPDATING_GRID
from bayespelvis.update.landscape import line_crossings, mode_gaps, parameter_sweeps, sweep_minima
from tests.update.conftest import case_data, case_truth

FRF_ROUTE_RTOL = 1e-10  # documented agreement of the direct, modal and pole routes (relative to peak |H|)
PAPER_FIG12 = ("m_ili_L", "m_sac", "k_il_L", "k_ps_L")


@pytest.fixture(scope="module")
def sweep(model):
    return parameter_sweeps(model, case_data(7), case_truth(7), n_points=161)


def test_fig12_parameters_have_local_minima_away_from_the_truth(sweep):
    centre = int(np.argmin(np.abs(sweep.offset)))
    assert np.all(np.argmin(sweep.cost, axis=1) == centre)  # the global minimum of every sweep is the truth
    # noise-free data: the cost at the truth is round-off of the FRF routes (agreement ~1e-12 of |H|)
    scale = float(np.sum(np.abs(case_data(7).H) ** 2))
    assert sweep.cost[:, centre].max() < FRF_ROUTE_RTOL**2 * scale
    for name in PAPER_FIG12:
        assert name in sweep.spurious
    for name in ("c_s_L", "c_s_R", "c_p", "f_c", "k_as_L", "k_pv"):
        assert name not in sweep.spurious  # convex over +-20 % (the paper: "the other parameters")


def test_every_wall_of_m_ili_is_a_mode_crossing_a_grid_line(model, sweep):
    name = "m_ili_L"
    y = sweep.cost[sweep.names.index(name)]
    walls, _ = find_peaks(np.log(y), prominence=0.01)
    crossings = line_crossings(model, sweep, name, UPDATING_GRID.frequency_hz)
    step = sweep.offset[1] - sweep.offset[0]
    assert walls.size >= 2
    for k in walls:
        nearest = min(abs(c.offset - sweep.offset[k]) for c in crossings)
        assert nearest <= 1.5 * step
    # a mode that sits on a line at the truth (crossing within 0.5 % of it; on case 7's specimen modes 13 and 16,
    # 0.08 and 0.21 Hz above the 170 and 290 Hz lines; mode 18 at 430 Hz on the book values): crossing it is no wall,
    # the true peak is on that line
    on_line = [c for c in crossings if abs(c.offset) < 0.005]
    assert {(c.mode, c.line_hz) for c in on_line} == {(13, 170.0), (16, 290.0)}
    assert all(min(abs(c.offset - sweep.offset[k]) for k in walls) > 3 * step for c in on_line)


def test_mode_gaps_of_the_close_pairs(model, sweep):
    gaps = mode_gaps(model, sweep, "k_ps_L", stride=8)
    assert set(gaps) == {(9, 10), (15, 16)}
    # on the book values (left = right) both pairs come within 5 Hz; the specimen draws left and right apart, which
    # splits 15/16 (9.6 Hz at the truth, 9.0 Hz at least along the sweep, measured) but not 9/10 (0.40 Hz, 0.34 Hz)
    assert 0 < gaps[(9, 10)][1] < 1.0 and 0 < gaps[(15, 16)][1] < 10.0


def test_sweep_minima_on_a_known_curve():
    x = np.linspace(-1, 1, 201)
    y = 2 + np.cos(6 * np.pi * x) + 0.5 * x
    mins = sweep_minima(y)
    assert len(mins) == 6  # cos(6 pi x) has period 1/3
    assert sweep_minima(y + 1e-9 * np.sin(500 * x), depth=1e-3) == mins


@pytest.mark.parametrize(
    ("kwargs", "match"), [({"span": 1.5}, "span"), ({"n_points": 10}, "odd integer"), ({"names": ["k_q"]}, "k_q")]
)
def test_sweeps_reject_bad_options(model, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        parameter_sweeps(model, case_data(7), case_truth(7), **kwargs)


def test_sweep_minima_rejects_bad_curves():
    with pytest.raises(ParameterError, match="at least 3 points"):
        sweep_minima([1.0, 2.0])
    with pytest.raises(ParameterError, match="finite and positive"):
        sweep_minima([1.0, 0.0, 2.0])
