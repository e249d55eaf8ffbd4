"""diagnose on synthetic beams with concealed physics: it must name what the fitted model leaves out.

The truth is a Timoshenko beam (shear + rotary inertia) carrying an accelerometer, hung on a soft suspension and
tested with a roving hammer; noise of Eq. 8 at 2e-4 of the largest receptance. Fitted with

- the Euler-Bernoulli model (sensor mass included): the concealed effect is shear + rotary inertia, which the
  beam family offers as an effective rotary inertia (``rotary_inertia``);
- the Timoshenko model without the sensor: the concealed effect is the accelerometer's mass (``sensor_mass``).

Before the fix the misfit is well above the noise; with the Euler-Bernoulli model the frequencies are off too,
while the concealed sensor mass leaves them within 0.03 %: at the free end it lowers every mode by about
``2 m / (rho_A L)`` (0.3 %), which a 0.6 % heavier ``rho_A`` reproduces. After the accepted fix the first 6
natural frequencies are within 0.1 % of the truth's.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.linalg as sl

from bayespelvis.frf.data import simulate
from bayespelvis.frf.grids import FrequencyGrid
from bayespelvis.frf.synthesis import frf
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.specimens import draw_specimen
from bayespelvis.workflows.diagnose import DiagnoseSettings, diagnose

sys.path.insert(0, str(Path(__file__).parents[1] / "model"))
from test_beam import _param, beam_raw, build

FIXED_FREQUENCY_RTOL = 1e-3  # the check: frequencies after the fix within 0.1 % of the truth
NOISE_FACTOR = 2e-4
MISFIT_BEFORE = 1.5  # chi^2/dof of the baseline fit at least (measured: 2.02 without the sensor mass)


def _raw(timoshenko: bool, sensor: bool) -> dict[str, Any]:
    raw = beam_raw(timoshenko=timoshenko, sensor_mass=0.03 if sensor else None)
    raw["parameters"]["eta"] = _param(0.02, "1")
    for side in ("left", "right"):
        raw["geometry"]["ends"][side] = {"support": "elastic", "translational": "k_susp"}
    raw["parameters"]["k_susp"] = dict(_param(1000.0, "N/m"), fixed=True)
    if timoshenko:  # a 9.5 mm steel strip: r = 2.7 mm, shear + rotary inertia lower mode 6 by ~0.6 %
        raw["parameters"]["kGA"] = _param(1.7e8, "N")
        raw["parameters"]["rho_I"] = _param(1.5e-4, "kg m")
    return raw


def _frequencies(model: PelvisModel, theta: np.ndarray) -> np.ndarray:
    lam = sl.eigh(model.matrix("K", theta), model.matrix("M", theta), eigvals_only=True)
    return np.sqrt(np.abs(lam))[2:8] / (2 * np.pi)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("timoshenko_fit", "sensor_fit", "expected"),
    [
        (False, True, "rotary_inertia"),
        (True, False, "sensor_mass"),
    ],
)
def test_diagnose_names_the_concealed_beam_physics(timoshenko_fit: bool, sensor_fit: bool, expected: str) -> None:
    truth = build(_raw(True, True))
    theta = draw_specimen(truth, np.random.default_rng(11), spread=0.03)
    grid = FrequencyGrid("beam", np.linspace(10.0, 1000.0, 600))
    g = NOISE_FACTOR * float(np.abs(frf(truth, theta, grid.omega)).max())
    data = simulate(truth, theta, grid, noise=True, rng=np.random.default_rng(1), noise_g=g)
    model = build(_raw(timoshenko_fit, sensor_fit))
    d = diagnose(model, data, DiagnoseSettings(n_boot=200, identify=False))
    assert d.verdict == expected
    first = _frequencies(d.rounds[0].baseline.model, d.rounds[0].baseline.theta)
    fixed = _frequencies(d.final.model, d.final.theta)
    f_true = _frequencies(truth, theta)
    assert d.rounds[0].baseline.chi2_per_dof() > MISFIT_BEFORE  # the concealed effect shows before, in the misfit
    if sensor_fit:  # and in the frequencies; a mass at the free end lowers every mode alike, as a heavier rho_A does
        assert np.abs(first / f_true - 1).max() > 2 * FIXED_FREQUENCY_RTOL
    np.testing.assert_allclose(fixed, f_true, rtol=FIXED_FREQUENCY_RTOL)
