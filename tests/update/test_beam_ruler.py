"""The measured "clamped ruler" (pydvma): it is no cantilever, where its accelerometer is, its modes after the fit.

Ground truth: the peer tool's identified frequencies (sdypy-EMA LSCF, tests/data/realdata/README.md) and the
measured residues. The run goes through the analysis script's own steps (``analysis/beam_ruler.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[2] / "analysis"))
from beam_import import ruler_to_uff
from beam_ruler import (
    BAND_HZ,
    SHAPES,
    candidate_models,
    evidence_table,
    identified_bending_modes,
    layout_fit,
    oriented,
    sign_pattern,
)

from bayespelvis.io.uff import read_uff
from bayespelvis.model.spec import load_model

MODEL = Path(__file__).parents[2] / "models" / "beam-ruler.toml"
#: sdypy-EMA LSCF, the bending modes in z (551.18 Hz, torsion, and 823.31 Hz left out).
PEER_LSCF_HZ = np.array([39.47, 108.57, 212.50, 352.28, 517.60, 729.44, 968.74])
IDENTIFIED_RTOL = 0.004  # our PolyMAX against the peer's: the bound of tests/identify/test_realdata.py (defaults)
LAYOUT_MISFIT_MAX = 0.06  # relative residue misfit of the free-free layout (measured 0.038)
CANTILEVER_MISFIT_FACTOR = 3.0  # cantilever layouts at least this much worse (measured 4.5 and 5.6)
POSITION_ATOL = 0.01  # grid points and accelerometer against the model file's, fraction of the length
#: The fitted free-free beam's first 6 bending frequencies against the peer's, per cent: measured at most 1.58 %
#: (mode 5, 525.8 against 517.6 Hz, beside the 551 Hz mode a bending model does not have; modes 1-4 within 0.2 %).
FREQUENCY_RTOL_PCT = 2.0
MODES_1_TO_4_RTOL_PCT = 0.3


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return read_uff(ruler_to_uff(tmp_path_factory.mktemp("ruler") / "ruler.uff", band=BAND_HZ))


@pytest.fixture(scope="module")
def modes(recording):
    return identified_bending_modes(recording)


def test_the_residues_are_free_free_shapes_and_g10_not_g3_is_next_to_the_accelerometer(modes):
    """Free-free shapes put the 10 points in order on a grid; cantilever shapes fit the residues far worse."""
    f = modes["frequency_hz"]
    assert np.all(np.abs(f / PEER_LSCF_HZ - 1) < IDENTIFIED_RTOL), f
    signs = sign_pattern(modes["residues"])
    assert signs[9] in ("+" * 7, "-" * 7)  # g10: one sign in every mode, as a drive point
    assert len(set(signs[2])) == 2  # g3 (the file name's "acc_3"): both signs, no drive point
    assert signs[0] == "+-+-+-+" or signs[0] == "-+-+-+-"  # g1: the mirror end of a free-free beam
    fits = {name: layout_fit(modes["residues"], f, shape, n_grid=501) for name, shape in SHAPES.items()}
    ff = oriented(fits["free-free"])
    assert ff["relative_misfit"] < LAYOUT_MISFIT_MAX
    for name, other in fits.items():
        if name != "free-free":
            assert other["relative_misfit"] > CANTILEVER_MISFIT_FACTOR * ff["relative_misfit"], name
    assert np.all(np.diff(ff["x"]) > 0)  # in order along the beam
    points = load_model(MODEL).geometry.points
    assert np.allclose(ff["x"], [points[f"g{j}"] for j in range(1, 11)], atol=POSITION_ATOL)
    assert abs(ff["x_sensor"] - points["accelerometer"]) < POSITION_ATOL


def test_free_ends_fit_the_peer_frequencies_and_the_clamp_is_rejected(recording):
    """The file (free-free) within 2 % of the peer in modes 1-6; the README's clamp: log B < -100 with g unknown."""
    spec = load_model(MODEL)
    rec = recording.as_kind("receptance").band(*spec.lines.band).thinned(spec.lines.max_lines)
    models = candidate_models(spec, ["Euler-Bernoulli", "+ clamped_left"])
    table = evidence_table(models, rec, PEER_LSCF_HZ[:6])
    err = np.array([r["error_pct"] for r in table["Euler-Bernoulli"]["frequencies"]])
    assert np.all(np.abs(err) < FREQUENCY_RTOL_PCT), err
    assert np.all(np.abs(err[:4]) < MODES_1_TO_4_RTOL_PCT), err
    clamp = table["+ clamped_left"]
    assert clamp["log_bayes_factor_jeffreys"] < -100.0  # g unknown: the conservative evidence
    assert clamp["log_bayes_factor"] < clamp["log_bayes_factor_jeffreys"]
    assert clamp["chi2_per_dof"] > 1.3 * table["Euler-Bernoulli"]["chi2_per_dof"]
