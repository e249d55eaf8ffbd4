"""The equation-error start: exact on noise-free data, a start inside the global basin with noise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import simulate
from bayespelvis.model.assembly import build_model
from bayespelvis.model.spec import load_model
from bayespelvis.update.cost import UpdateCost
from bayespelvis.update.equation_error import equation_error_applicable, equation_error_estimate
from tests.update.conftest import (
    ADDED,
    NOISE_FREE_RTOL,
    NOISE_SDS,
    case_data,
    case_truth,
    errors_in_sds,
    example_model,
    recovery_errors,
    specimen_errors,
    specimen_truth,
)

#: Noise-free data satisfy the force balance exactly; the profile's Nelder-Mead stops at 1e-7 of each range.
OPEN_NOISE_FREE_RTOL = 1e-5


@pytest.mark.parametrize("case", [1, 5, 7])
def test_equation_error_is_exact_on_noise_free_data(model, case):
    truth = case_truth(case)
    est = equation_error_estimate(model, case_data(case), "B")
    phys, fac = recovery_errors(est.theta, truth)
    assert phys <= NOISE_FREE_RTOL and fac <= NOISE_FREE_RTOL
    assert est.passes == 2 and est.profile.shape == (21, 21)


def test_version_a_keeps_the_factors_fixed(model):
    est = equation_error_estimate(model, case_data(1), "A")
    assert est.theta[18] == 0 and est.theta[19] == 0
    assert recovery_errors(est.theta, case_truth(1))[0] <= NOISE_FREE_RTOL


def test_with_the_recordings_noise_pass_2_starts_near_the_noise_floor(model):
    """Pass 2 (whitened) is the linearised output error: its Eq. 6 cost is a few times the truth's, pass 1's is not.

    Measured on case 7's specimen, seeds 3-5: pass 2 at 2.7, 1.8, 1.03 times the cost at the truth, pass 1 at 7e2-7e5
    times (within 10 % of the truth at the old per-grid noise, 23 times less); the refinements of the global search
    take it the rest of the way (tests/update/test_search.py).
    """
    data = case_data(7, seed=3)
    truth = case_truth(7)
    cost = UpdateCost(model, data, "B")
    est = equation_error_estimate(model, data, "B")
    assert cost.cost_theta(est.theta) <= 4 * cost.cost_theta(truth)
    one = equation_error_estimate(model, data, "B", passes=1)
    assert cost.cost_theta(one.theta) > 100 * cost.cost_theta(est.theta)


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
        ({"profile_bounds": {"f_k": (1.0, 0.5)}}, "profile bounds of 'f_k'"),
        ({"profile_bounds": {"k_ph": (0.0, 1.0)}}, "not parameters of a term or output law"),
        ({"version": "Z"}, "version 'Z'"),
    ],
)
def test_rejects_bad_options(model, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        equation_error_estimate(model, case_data(7), **kwargs)


def test_bias_compensation_reduces_the_errors_in_variables_bias(model):
    """With 20 times the old per-grid noise, the regressors' noise shrinks pass 1 towards zero; compensation removes
    most of it (median error 0.51 -> 0.13 measured). At the recording's g (124 times the per-grid g in case 1) pass 1
    is shrunk to ~0 with or without it (median error 0.96): there pass 2 and the refinements do the work."""
    truth = case_truth(1)
    g = 20 * case_data(1, seed=1, noise_reference="grid").noise_g
    data = simulate(model, truth, "updating", noise=True, rng=np.random.default_rng(0), noise_g=g)
    plain = equation_error_estimate(model, data, "B", passes=1, noise_g=None)
    comp = equation_error_estimate(model, data, "B", passes=1)
    err_plain = np.median(np.abs(plain.theta[:18] / truth[:18] - 1))
    err_comp = np.median(np.abs(comp.theta[:18] / truth[:18] - 1))
    assert err_comp < 0.5 * err_plain


def test_reference_whitening_skips_pass_1(model):
    """Whitened with the truth, the linearised output error is consistent with the noise (2.6 SDs at most measured).

    It is a linearisation, not the minimum of Eq. 6: for seed 4 it ends 43 SDs off (a start the local fit corrects).
    """
    data = case_data(7, seed=3)
    truth = case_truth(7)
    est = equation_error_estimate(model, data, "B", reference=truth)
    assert est.passes == 1 and est.profile.size == 0
    z = errors_in_sds(model, data, model.parameters.names, est.theta, truth)
    assert max(z.values()) <= NOISE_SDS, z
    with pytest.raises(ParameterError, match="passes=2"):
        equation_error_estimate(model, data, "B", reference=truth, passes=1)
    with pytest.raises(ParameterError, match="noise_g"):
        equation_error_estimate(model, data, "B", noise_g="estimate")


# --------------------------------------------------------------------------- models other than the paper's


@pytest.mark.parametrize("name", sorted(ADDED))
@pytest.mark.parametrize("case", [1, 7])
def test_equation_error_is_exact_on_noise_free_specimens_of_open_models(name, case):
    """A 4 g sensor mass (a matrix parameter) or a 0.2 ms delay (an output law), on a specimen 15 % off nominal."""
    model = example_model(name)
    truth = specimen_truth(model, case, seed=case, added=ADDED[name])
    est = equation_error_estimate(model, simulate(model, truth, "updating"), "B")
    errors = specimen_errors(model, est.theta, truth)
    assert max(errors.values()) <= OPEN_NOISE_FREE_RTOL, errors
    # the profile runs over the free law and output-law parameters: a 21 x 21 grid for two, 7^3 nodes for three
    expected = ("f_k", "f_c", "tau") if ADDED[name][0] == "tau" else ("f_k", "f_c")
    assert est.profile_names == expected
    assert est.profile.shape == ((21, 21) if len(expected) == 2 else (7, 7, 7))


def test_a_fixed_delay_keeps_its_value_and_a_wrong_one_biases_the_estimate():
    model = example_model("pelvis-delay.toml")
    truth = specimen_truth(model, 5, seed=2, added=ADDED["pelvis-delay.toml"])
    data = simulate(model, truth, "updating")
    free = [n for n in model.parameters.names if n != "tau"]
    est = equation_error_estimate(model, data, free, fixed=truth)
    assert est.theta[model.parameters.index("tau")] == truth[model.parameters.index("tau")]
    assert est.profile.shape == (21, 21)
    assert max(specimen_errors(model, est.theta, truth).values()) <= NOISE_FREE_RTOL
    wrong = truth.copy()
    wrong[model.parameters.index("tau")] = 0.0  # the delay not undone: the force balance no longer holds
    biased = equation_error_estimate(model, data, free, fixed=wrong)
    assert max(specimen_errors(model, biased.theta, truth).values()) > 1e-2


def test_a_gain_on_some_channels_is_profiled_like_any_output_law(tmp_path):
    """Channels with and without the gain have different factors: they enter as two groups of atoms."""
    f = tmp_path / "gain.toml"
    f.write_text(
        '[model]\nextends = "pelvis.toml"\nf_max_hz = 550.0\n'
        '[parameters.gain_s]\nvalue = 1.0\nunit = "1"\nprior = {distribution = "uniform", lower = 0.5, upper = 1.5}\n'
        '[[output_laws]]\nlaw = "channel_gain"\nparameter = "gain_s"\nchannels = ["sacrum.p1.x", "sacrum.p1.y"]\n'
    )
    model = build_model(load_model(f))
    truth = specimen_truth(model, 6, seed=3, added=("gain_s", 1.07))
    est = equation_error_estimate(model, simulate(model, truth, "updating"), "B")
    assert est.profile_names == ("f_k", "f_c", "gain_s")
    assert max(specimen_errors(model, est.theta, truth).values()) <= OPEN_NOISE_FREE_RTOL
