"""Speed of ``diagnose`` (pytest-benchmark; runs only with ``--benchmark-enable``, e.g. ``make bench``).

Target (issue 10, item 5): a recording of 28 FRFs x 11001 lines (0-550 Hz every 0.05 Hz) at the CLI's defaults
(600 lines used, 1000 bootstrap draws, two rounds at most, the identified-modes comparison) in <= 10 minutes on
2 cores. The recording is that of
``bayespelvis simulate --model models/pelvis-sensors.toml --case 7 --specimen 3 --set m_sensor=0.002 --noise
--seed 1``: 2 g at each measurement point, which the default model leaves out, so that the run goes through the
refits (the expensive path), not only the screen.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bayespelvis.frf.data import simulate
from bayespelvis.model.assembly import build_model, default_model
from bayespelvis.model.cases import get_case
from bayespelvis.model.spec import load_model
from bayespelvis.model.specimens import DEFAULT_SPREAD, draw_specimen
from bayespelvis.workflows.diagnose import DiagnoseSettings, diagnose

DIAGNOSE_TARGET_S = 600.0
SENSORS = Path(__file__).resolve().parents[2] / "models" / "pelvis-sensors.toml"


@pytest.fixture(scope="module")
def concealed_sensor_mass():
    model = build_model(load_model(SENSORS))
    theta = get_case(7).theta(model, draw_specimen(model, np.random.default_rng(3), DEFAULT_SPREAD))
    theta[model.parameters.index("m_sensor")] = 0.002
    return simulate(model, theta, "modal", noise=True, rng=np.random.default_rng(1))


@pytest.mark.benchmark(group="diagnose-28x11001")
def test_diagnose_at_the_cli_defaults(benchmark, concealed_sensor_mass):
    if benchmark.disabled:
        pytest.skip("benchmark only (--benchmark-enable, make bench): one run takes minutes")
    assert concealed_sensor_mass.H.shape == (28, 11001)
    result = benchmark.pedantic(
        lambda: diagnose(default_model(), concealed_sensor_mass, DiagnoseSettings()), rounds=1, iterations=1
    )
    assert result.lines <= DiagnoseSettings().max_lines and result.rounds[0].detection.detected
    if benchmark.stats is not None:
        assert benchmark.stats.stats.max <= DIAGNOSE_TARGET_S


@pytest.mark.benchmark(group="diagnose-mode-hop")
def test_one_mode_hop_move(benchmark, concealed_sensor_mass):
    """One hop's move of the second baseline search (``update.hops.move_modes``: 18 modes' frequencies by
    finite differences over 20 parameters, 15 iterations at most), mode 14 moved 4 % with the others held."""
    from bayespelvis.update.cost import UpdateCost
    from bayespelvis.update.hops import mode_frequencies, move_modes
    from bayespelvis.workflows.diagnose import select_lines

    model = default_model()
    data = select_lines(concealed_sensor_mass, DiagnoseSettings().max_lines)
    theta = get_case(7).theta(model, draw_specimen(model, np.random.default_rng(3), DEFAULT_SPREAD))
    cost = UpdateCost(model, data, model.free_parameters(), fixed=theta, weights=(1.0, 1.0), within_prior=True)
    start = mode_frequencies(model, theta)
    target = start.copy()
    target[13] *= 1.04
    x = benchmark(move_modes, cost, cost.x_of(theta), np.arange(target.size), target)
    # moved most of the way (the accuracy where the priors allow it: tests/update/test_hops.py)
    assert abs(mode_frequencies(model, cost.theta(x))[13] - target[13]) < 0.5 * abs(start[13] - target[13])
