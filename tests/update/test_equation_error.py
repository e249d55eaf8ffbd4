"""The equation-error start: exact on noise-free data, a start inside the global basin with noise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.model.cases import get_case
from bayespelvis.update.cost import UpdateCost
from bayespelvis.update.equation_error import equation_error_applicable, equation_error_estimate
from tests.update.conftest import NOISE_FREE_RTOL, case_data, recovery_errors


@pytest.mark.parametrize("case", [1, 5, 7])
def test_equation_error_is_exact_on_noise_free_data(model, case):
    truth = get_case(case).theta(model)
    est = equation_error_estimate(model, case_data(case), "B")
    phys, fac = recovery_errors(est.theta, truth)
    assert phys <= NOISE_FREE_RTOL and fac <= NOISE_FREE_RTOL
    assert est.passes == 2 and est.profile.shape == (21, 21)


def test_version_a_keeps_the_factors_fixed(model):
    est = equation_error_estimate(model, case_data(1), "A")
    assert est.theta[18] == 0 and est.theta[19] == 0
    assert recovery_errors(est.theta, get_case(1).theta(model))[0] <= NOISE_FREE_RTOL


def test_with_noise_the_start_is_already_at_the_noise_floor(model):
    """Pass 2 (whitened) is the linearised output error: its Eq. 6 cost is within 10 % of the truth's."""
    data = case_data(7, seed=3)
    truth = get_case(7).theta(model)
    cost = UpdateCost(model, data, "B")
    est = equation_error_estimate(model, data, "B")
    assert cost.cost_theta(est.theta) <= 1.1 * cost.cost_theta(truth)
    one = equation_error_estimate(model, data, "B", passes=1)
    assert cost.cost_theta(one.theta) > cost.cost_theta(est.theta)


def test_needs_outputs_that_observe_every_dof(model):
    few = dataclasses.replace(model, output_map=model.output_map[:9], outputs=model.outputs[:9])
    assert equation_error_applicable(model) and not equation_error_applicable(few)
    with pytest.raises(DataError, match="observe every dof"):
        equation_error_estimate(few, case_data(7).select(np.arange(9)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"passes": 3}, "passes must be 1 or 2"),
        ({"grid_points": 1}, "grid_points"),
        ({"factor_range": (1.0, 0.5)}, "factor_range"),
        ({"version": "Z"}, "version 'Z'"),
    ],
)
def test_rejects_bad_options(model, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        equation_error_estimate(model, case_data(7), **kwargs)


def test_bias_compensation_reduces_the_errors_in_variables_bias(model):
    """With 20 times the noise, the regressors' noise shrinks pass 1 towards zero; compensation removes most of it."""
    from bayespelvis.frf.data import simulate

    truth = get_case(1).theta(model)
    g = 20 * case_data(1, seed=1).noise_g
    data = simulate(model, truth, "updating", noise=True, rng=np.random.default_rng(0), noise_g=g)
    plain = equation_error_estimate(model, data, "B", passes=1, noise_g=None)
    comp = equation_error_estimate(model, data, "B", passes=1)
    err_plain = np.median(np.abs(plain.theta[:18] / truth[:18] - 1))
    err_comp = np.median(np.abs(comp.theta[:18] / truth[:18] - 1))
    assert err_comp < 0.5 * err_plain


def test_reference_whitening_skips_pass_1(model):
    data = case_data(7, seed=3)
    truth = get_case(7).theta(model)
    est = equation_error_estimate(model, data, "B", reference=truth)
    assert est.passes == 1 and est.profile.size == 0
    assert recovery_errors(est.theta, truth)[0] < 0.01
    with pytest.raises(ParameterError, match="passes=2"):
        equation_error_estimate(model, data, "B", reference=truth, passes=1)
    with pytest.raises(ParameterError, match="noise_g"):
        equation_error_estimate(model, data, "B", noise_g="estimate")
