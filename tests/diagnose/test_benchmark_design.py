"""The concealed-effect benchmark's thresholds (``analysis/diagnose_benchmark.py``): each recording's own.

Ground truth: the definition itself. At ``level`` x its threshold a concealed effect has the expected score
``level x z_crit`` on its own recording (its specimen, its Eq. 8 noise with the effect in ``max|H|``), which is
checked by screening the noise-free recording at the specimen.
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


@pytest.mark.parametrize(("family", "noise", "level"), [("channel_gain", "paper", 1.0), ("sensor_mass", "40x", 3.0)])
def test_own_threshold_is_level_times_z_crit_over_the_recordings_own_information(
    family: str, noise: str, level: float
) -> None:
    """``(psi - psi_0) ||(I - P) s||`` at the recording's own ``g`` (computed here from the noisy recording and the
    screen at the specimen, not from the function's outputs) is ``level x z_crit``."""
    cand = bench._subcandidate(family)
    theta = _specimen(1021, 1)
    model = bench._model()
    factor = bench.NOISE[noise]
    own = bench.own_threshold(cand, theta, Z_CRIT, level, factor, LINES)
    truth, th = bench._truth_of(cand, theta, own["psi"])
    rec = simulate(truth, th, "modal", noise=True, rng=np.random.default_rng(0), noise_factor=factor)
    lines = select_lines(simulate(model, theta, "modal"), LINES, model.spec.lines.band)
    norm = float(screen(baseline_state(model, lines, theta, model.free_parameters(), rec.noise_g), [cand]).norm[0])
    assert (own["psi"] - cand.null_value) * norm == pytest.approx(level * Z_CRIT, rel=LEVEL_RTOL)
    if family == "sensor_mass":  # the effect moves the sharpest peak: the recording's g is not the plain one
        assert rec.noise_g > 1.05 * own["g_plain"]


def test_a_small_effect_at_its_own_threshold_has_the_expected_score() -> None:
    cand = bench._subcandidate("channel_gain")
    theta = _specimen(1018, 5)
    model = bench._model()
    own = bench.own_threshold(cand, theta, Z_CRIT, 1.0, bench.NOISE["paper"], LINES)
    truth, th = bench._truth_of(cand, theta, own["psi"])
    data = select_lines(simulate(truth, th, "modal"), LINES, model.spec.lines.band)
    base = baseline_state(model, data, theta, model.free_parameters(), own["g"])
    # r = H(theta) - D = -(psi - psi_0) s: the projected score is +(psi - psi_0) ||(I - P) s|| / 1 = z_crit
    assert float(screen(base, [cand]).z[0]) == pytest.approx(Z_CRIT, rel=SCORE_RTOL)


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
