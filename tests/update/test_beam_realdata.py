"""The measured free-free beam (pyuff): where its accelerometer is, and its modes after the fit.

Ground truth: the peer tool's identified frequencies (sdypy-EMA LSCF, tests/data/realdata/README.md). The issue's
check: the first 6 modes after the fit within 0.2 % of the identified ones, and a Bayes factor for the physics
the data support. The run goes through the analysis script's own steps (``analysis/beam_realdata.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

sys.path.insert(0, str(Path(__file__).parents[2] / "analysis"))
from beam_import import txt_beam_to_uff
from beam_realdata import (
    BAND_HZ,
    PEER_HZ,
    candidate_models,
    evidence_table,
    identified_bending_modes,
    layout_from_residues,
    modal_damping_step,
    sensor_from_residues,
)

from bayespelvis.io.uff import read_uff
from bayespelvis.model.spec import load_model

FREQUENCY_RTOL_PCT = 0.2  # the check, per cent of the identified frequency
DAMPING_RTOL = 0.25  # a fitted modal damping ratio against the identified one, relative
SENSOR_ATOL = 0.005  # the accelerometer's position against the model file's, fraction of the length


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return read_uff(txt_beam_to_uff(tmp_path_factory.mktemp("beam") / "beam.uff", BAND_HZ))


def test_the_accelerometer_sits_at_the_far_end_not_at_the_first_hammer_point(recording):
    """FRF 1's residues alternate in sign over the modes: it is no drive-point FRF."""
    f, _, res = identified_bending_modes(recording)
    assert np.all(np.abs(f / np.array(PEER_HZ) - 1) < 2e-3)
    assert np.all(np.sign(res[0].imag) == [1, -1, 1, -1, 1, -1])
    layout = layout_from_residues(res)
    found = sensor_from_residues(res, f, list(layout.values()))
    spec = load_model("beam-freefree.toml")
    assert abs(found["x_sensor"] - spec.geometry.points["accelerometer"]) < SENSOR_ATOL
    assert found["drive_point_misfit"] > 100 * found["relative_misfit"]


@pytest.fixture(scope="module")
def table(recording):
    models = candidate_models(load_model("beam-freefree.toml"))
    rec = recording.as_kind("receptance").band(*BAND_HZ)
    return rec, evidence_table({k: models[k] for k in ("Euler-Bernoulli", "+ both")}, rec, np.array(PEER_HZ))


def test_the_supported_physics_brings_the_six_modes_within_the_check(table):
    """Euler-Bernoulli + accelerometer mass + rotary inertia: all 6 modes within 0.2 %; decisive evidence."""
    _, table = table
    both = table["+ both"]
    assert max(abs(r["error_pct"]) for r in both["frequencies"]) < FREQUENCY_RTOL_PCT
    assert both["log_bayes_factor_jeffreys"] > 100.0  # g unknown: the conservative evidence
    assert both["log_bayes_factor"] > both["log_bayes_factor_jeffreys"]
    assert both["chi2_per_dof"] < table["Euler-Bernoulli"]["chi2_per_dof"] / 10


def test_a_damping_ratio_per_mode_is_supported_and_finds_the_identified_ratios(recording, table):
    """models/beam-freefree-modal.toml from the loss-factor optimum: decisive evidence over one loss factor, and
    the ratios of bending modes 2-6 within 25 % of the identification's (mode 1: 1 Hz lines 0.5 Hz from a peak
    0.05 Hz wide see almost none of its damping)."""
    rec, table = table
    f_id, z_id, _ = identified_bending_modes(recording)
    row = modal_damping_step(rec, table["+ both"], f_id)
    assert row["log_bayes_factor_over_loss_factor_jeffreys"] > 100.0
    assert row["chi2_per_dof"] < table["+ both"]["chi2_per_dof"]
    assert max(abs(r["error_pct"]) for r in row["frequencies"]) < FREQUENCY_RTOL_PCT
    ratios = np.array([row["theta"][f"zeta_b{k}"] for k in range(2, 7)])
    assert_allclose(ratios, z_id[1:6], rtol=DAMPING_RTOL)
