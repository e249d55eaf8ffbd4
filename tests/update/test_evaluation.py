"""Comparison with the truth in parameter and modal space (Figs. 10-11)."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from bayespelvis.update.evaluation import compare_to_truth, parameter_errors
from tests.update.conftest import case_truth


def test_truth_against_itself(model):
    truth = case_truth(7)
    c = compare_to_truth(model, truth, truth)
    assert_allclose(c.parameter_error, 0, atol=0)
    assert_allclose(c.frequency_error, 0, atol=1e-15)
    assert_allclose(c.damping_error, 0, atol=1e-12)
    assert_allclose(c.mac_diagonal, 1, rtol=1e-12)
    assert c.switched == ()


def test_parameter_errors_are_absolute_for_zero_truths(model):
    truth = case_truth(5)  # f_c = 0
    theta = truth.copy()
    theta[0] *= 1.02
    theta[19] = 0.05
    e = parameter_errors(model, theta, truth)
    assert e[0] == 0.02 or np.isclose(e[0], 0.02)
    assert e[19] == 0.05


def test_version_a_model_of_a_case_7_specimen_has_modal_errors(model):
    truth = case_truth(7)
    const = truth.copy()
    const[18:] = 0.0  # the constant model with the true constant parameters
    c = compare_to_truth(model, const, truth)
    assert np.all(c.frequency_error[10:] < 0)  # f_k = 1 stiffens the upper modes, the constant model misses it
    assert np.all(c.damping_error < 0)  # and f_c = 1 adds damping to every mode
