"""The concealed-effect benchmark's thresholds (``analysis/diagnose_benchmark.py``): each recording's own.

Ground truth: the definition itself. At ``level`` x its threshold a concealed effect has the expected score
``level x z_crit`` on its own recording (its specimen, its Eq. 8 noise with the effect in ``max|H|``, the effect's
exact change of the FRFs), which is checked by screening the noise-free recording at the specimen.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[2] / "analysis"))
import diagnose_benchmark as bench

from bayespelvis.diagnose.baseline import baseline_state
from bayespelvis.diagnose.screen import screen
from bayespelvis.frf.data import simulate
from bayespelvis.workflows.diagnose import select_lines

Z_CRIT = 3.0  # any critical score: the threshold scales with it
LINES = 200
#: The root of the threshold's equation, relative (Brent's ``xtol`` is 1e-4 of the bracket).
LEVEL_RTOL = 2e-3
#: The screened score of a small gain error against ``level x z_crit``: the linear regime, relative.
SCORE_RTOL = 0.05


def _specimen(index: int, case: int) -> np.ndarray:
    return bench._specimen({"index": index, "case": case})[1]


def _expected_score(cand, theta, psi: float, g: float) -> float:
    """The screen's ``z`` of the noise-free recording with the effect ``psi``, at the specimen, noise ``g``."""
    model = bench._model()
    truth, th = bench._truth_of(cand, theta, psi)
    data = select_lines(simulate(truth, th, "modal"), LINES, model.spec.lines.band)
    return float(screen(baseline_state(model, data, theta, model.free_parameters(), g), [cand]).z[0])


@pytest.mark.parametrize(
    ("family", "noise", "level", "index", "case"),
    [
        ("channel_gain", "paper", 1.0, 1021, 1),
        ("sensor_mass", "40x", 3.0, 1021, 1),
        ("structural_damping", "40x", 3.0, 1503, 1),
    ],
)
def test_own_threshold_gives_level_times_z_crit_on_the_recordings_own_noise(
    family: str, noise: str, level: float, index: int, case: int
) -> None:
    """The screened score of the noise-free recording at the recording's own ``g`` (from the noisy recording, not
    from the function's outputs) is ``level x z_crit``."""
    cand = bench._subcandidate(family)
    theta = _specimen(index, case)
    factor = bench.NOISE[noise]
    own = bench.own_threshold(cand, theta, Z_CRIT, level, factor, LINES)
    truth, th = bench._truth_of(cand, theta, own["psi"])
    rec = simulate(truth, th, "modal", noise=True, rng=np.random.default_rng(0), noise_factor=factor)
    assert _expected_score(cand, theta, own["psi"], rec.noise_g) == pytest.approx(level * Z_CRIT, rel=LEVEL_RTOL)
    if family == "sensor_mass":  # the effect moves the sharpest peak: the recording's g is not the plain one
        assert abs(np.log(rec.noise_g / own["g_plain"])) > np.log(1.05)


def test_a_loss_factor_on_a_lightly_damped_case_needs_more_than_its_first_order_threshold() -> None:
    """Case 1 (0.01 % damping): a loss factor caps the peaks that its first-order signature extrapolates, so the
    effect of expected score 3 z_crit is several times the first-order one (2.4 instead of 9 at the first-order
    3 x, docs/diagnose.md)."""
    cand = bench._subcandidate("structural_damping")
    own = bench.own_threshold(cand, _specimen(1503, 1), Z_CRIT, 3.0, bench.NOISE["40x"], LINES)
    assert own["threshold"] > 2.0 * own["threshold_linear"]


def test_a_small_effect_has_its_first_order_threshold() -> None:
    """A gain error of ~1e-4 is linear: the exact effect's threshold is the first-order ``z_crit g / ||(I - P) s||``."""
    cand = bench._subcandidate("channel_gain")
    own = bench.own_threshold(cand, _specimen(1018, 5), Z_CRIT, 1.0, bench.NOISE["paper"], LINES)
    assert own["threshold"] == pytest.approx(own["threshold_linear"], rel=SCORE_RTOL)


def test_a_level_beyond_the_prior_is_reported_not_simulated(tmp_path) -> None:
    """The power law at 40 x noise, 10 x its threshold, on case 5: beyond the prior's bound 0.5 (the 3 x recording of
    case 5 has a threshold of 0.94, docs/diagnose.md)."""
    job = next(j for j in bench.plan(14, 0)[1] if j["id"] == "conc_stiffness_frequency_law_10x_40x")
    job = dict(job, case=5)
    ref = tmp_path / "thresholds" / "case5_40x.json"
    ref.parent.mkdir()
    fam = {"z_crit": 3.0, "threshold": 0.5}
    ref.write_text(json.dumps({"families": {"stiffness_frequency_law": fam}}))
    rec = bench.run_job(job, str(tmp_path), LINES, 50)
    assert "diagnosis" not in rec and rec["beyond_prior"] == [0.0, 0.5]
    assert not np.isfinite(rec["psi"]) or rec["psi"] > 0.5
    assert (tmp_path / "runs" / f"{job['id']}.json").exists() and rec["design"] == bench.DESIGN
