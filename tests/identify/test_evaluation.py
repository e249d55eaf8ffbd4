"""Comparison with the truth, and the two truths of the pelvis model."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from bayespelvis.identify.evaluation import Truth, compare, pelvis_truths
from bayespelvis.identify.results import IdentifiedModes
from bayespelvis.model.cases import CASES


def _identified(poles, shapes, sd=1e-3):
    n = poles.size
    return IdentifiedModes(
        method="test",
        poles=poles,
        shapes=shapes,
        participation=np.ones((1, n), complex),
        residues=shapes[:, None, :],
        lower_residual=np.zeros((shapes.shape[0], 1), complex),
        upper_residual=np.zeros((shapes.shape[0], 1), complex),
        kind="receptance",
        band_hz=np.array([0.0, 100.0]),
        order=2 * n,
        std_frequency_hz=np.full(n, sd),
        std_damping_ratio=np.full(n, sd),
    )


def test_compare_pairs_reordered_modes_and_flags_missing_ones():
    rng = np.random.default_rng(0)
    poles = np.array([-1 + 100j, -2 + 200j, -3 + 300j])
    shapes = rng.normal(size=(6, 3)) + 0j
    truth = Truth("t", poles, shapes)
    c = compare(_identified(poles[[2, 0]] * (1 + 1e-4), shapes[:, [2, 0]]), truth)
    assert c.found.tolist() == [True, False, True]
    assert c.index.tolist() == [1, -1, 0]
    assert_allclose(c.frequency_error_pct[[0, 2]], 0.01, rtol=1e-6)
    assert_allclose(c.mac[[0, 2]], 1.0)
    assert np.isnan(c.frequency_error_pct[1]) and c.extra.size == 0


def test_the_two_truths_agree_without_frequency_dependence_and_differ_as_documented(model):
    t1 = pelvis_truths(model, CASES[1].theta(model))
    assert_allclose(t1["exact"].poles, t1["fixed_point"].poles, rtol=1e-6)
    t5 = pelvis_truths(model, CASES[5].theta(model))  # f_k = 1, f_c = 0: same frequencies, damping apart
    assert_allclose(t5["exact"].frequency_hz, t5["fixed_point"].frequency_hz, rtol=1e-5)
    dz = t5["exact"].damping_ratio / t5["fixed_point"].damping_ratio - 1
    assert 0.08 < np.max(np.abs(dz)) < 0.10 and np.argmax(np.abs(dz)) == 17
    t7 = pelvis_truths(model, CASES[7].theta(model))
    assert_allclose(t7["fixed_point"].frequency_hz[7], 27.999, atol=1e-3)
    assert_allclose(t7["exact"].frequency_hz[7], 28.132, atol=1e-3)


def test_the_mode_switch_detector_flags_exchanged_shapes_and_not_a_correct_pairing(model):
    """Exact poles with the shapes of modes 15 and 16 exchanged: a switch of 15/16, and nothing else."""
    truth = pelvis_truths(model, CASES[1].theta(model))["exact"]
    assert compare(_identified(truth.poles, truth.shapes), truth).switched == ()
    swapped = truth.shapes.copy()
    swapped[:, [14, 15]] = swapped[:, [15, 14]]
    c = compare(_identified(truth.poles, swapped), truth)
    assert c.n_found == 18 and c.switched == (15, 16)
