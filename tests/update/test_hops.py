"""Mode hops (bayespelvis.update.hops): the modes' frequencies, the move of some of them, pairing and peaks."""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.frf.data import simulate
from bayespelvis.frf.noise import eq8_noise
from bayespelvis.identify.diagnostics import residual_peaks
from bayespelvis.modal.exact import exact_poles
from bayespelvis.modal.fixed_point import fixed_point_modes
from bayespelvis.update.cost import UpdateCost
from bayespelvis.update.hops import mode_frequencies, move_modes, pair_frequencies
from bayespelvis.workflows.diagnose import select_lines
from tests.conftest import specimen

#: A moved mode's frequency against its target (relative): the move's tolerance is 0.1 % per mode against a unit
#: penalty on the dimensionless change, in 15 iterations.
MOVED_FREQUENCY_RTOL = 2e-3
#: A held mode's frequency against its start (relative; the low modes give way most, 0.27 % measured): the local fit
#: of Eq. 6 that follows a hop brings them back.
HELD_FREQUENCY_RTOL = 5e-3
#: The same frequencies from the pole solvers themselves (relative).
SOLVER_FREQUENCY_RTOL = 1e-12


@pytest.fixture(scope="module")
def cost(model):
    truth = specimen(model, 7, seed=11)
    data = select_lines(simulate(model, truth, "modal", noise=True, rng=np.random.default_rng(12)), 40)
    return UpdateCost(model, data, model.free_parameters(), fixed=truth, weights=(1.0, 1.0), within_prior=True)


def test_mode_frequencies_are_the_exact_poles_or_the_fixed_point_in_ascending_order(model):
    from bayespelvis.diagnose.candidates import library
    from bayespelvis.diagnose.screen import extended_model

    theta = specimen(model, 3, seed=2)
    f = mode_frequencies(model, theta)
    expected = np.sort(np.abs(exact_poles(model, theta).upper) / (2 * np.pi))
    np.testing.assert_allclose(f, expected, rtol=SOLVER_FREQUENCY_RTOL)
    assert f.size == model.n_dof and np.all(np.diff(f) > 0)
    grown = extended_model(model, next(c for c in library(model) if c.family == "attached_resonator"))
    assert not grown.polynomial
    t = grown.parameters.nominal
    expected = np.sort(np.abs(fixed_point_modes(grown, t).poles) / (2 * np.pi))
    np.testing.assert_allclose(mode_frequencies(grown, t), expected, rtol=SOLVER_FREQUENCY_RTOL)


@pytest.mark.parametrize(("mode", "factor"), [(13, 1.04), (8, 1.03), (11, 0.97)])
def test_a_move_puts_the_chosen_mode_at_its_target_and_holds_the_others(cost, mode, factor):
    x0 = cost.x_of(cost.fixed)
    f0 = mode_frequencies(cost.model, cost.fixed)
    target = f0.copy()
    target[mode] *= factor
    x = move_modes(cost, x0, np.arange(f0.size), target)
    f = mode_frequencies(cost.model, cost.theta(x))
    assert f[mode] == pytest.approx(target[mode], rel=MOVED_FREQUENCY_RTOL)
    np.testing.assert_allclose(np.delete(f, mode), np.delete(f0, mode), rtol=HELD_FREQUENCY_RTOL)
    lo, hi = cost.bounds
    assert np.all((x >= lo) & (x <= hi))


def test_a_move_reaches_the_modes_of_another_specimen(cost):
    """Every mode's target is another specimen's frequency (reachable within the priors by construction; a target
    outside them is not: mode 17 3 % lower with the others held needs stiffnesses at the priors' bounds)."""
    other = specimen(cost.model, 7, seed=13)
    target = mode_frequencies(cost.model, other)
    x = move_modes(cost, cost.x_of(cost.fixed), np.arange(target.size), target, max_nfev=40)
    np.testing.assert_allclose(mode_frequencies(cost.model, cost.theta(x)), target, rtol=MOVED_FREQUENCY_RTOL)


def test_a_move_of_one_mode_alone_leaves_the_others_free(cost):
    """Only mode 14 has a target: it reaches it with a smaller change than when every other mode is held."""
    x0 = cost.x_of(cost.fixed)
    f0 = mode_frequencies(cost.model, cost.fixed)
    target = f0.copy()
    target[13] *= 1.04
    alone = move_modes(cost, x0, [13], [target[13]])
    held = move_modes(cost, x0, np.arange(f0.size), target)
    assert mode_frequencies(cost.model, cost.theta(alone))[13] == pytest.approx(target[13], rel=MOVED_FREQUENCY_RTOL)
    assert np.linalg.norm(alone - x0) < np.linalg.norm(held - x0)


def test_modes_of_a_fixed_point_that_does_not_converge_are_refused(model, monkeypatch):
    from types import SimpleNamespace

    from bayespelvis.diagnose.candidates import library
    from bayespelvis.diagnose.screen import extended_model
    from bayespelvis.modal import fixed_point

    grown = extended_model(model, next(c for c in library(model) if c.family == "attached_resonator"))
    fake = SimpleNamespace(poles=np.array([1j, 2j]), converged=np.array([True, False]))
    monkeypatch.setattr(fixed_point, "fixed_point_modes", lambda m, t: fake)
    with pytest.raises(ModelError, match=r"did not converge for modes \[2\]"):
        mode_frequencies(grown, grown.parameters.nominal)


@pytest.mark.parametrize(
    ("modes", "target", "match"),
    [
        ([1, 2], [10.0], "one length"),
        ([[1]], [[10.0]], "one length"),
        ([1], [0.0], "positive"),
        ([1], [-5.0], "positive"),
        ([1], [np.nan], "positive"),
        ([1], [np.inf], "positive"),
    ],
)
def test_a_move_with_bad_targets_is_refused_naming_them(cost, modes, target, match):
    with pytest.raises(ParameterError, match=match):
        move_modes(cost, cost.x_of(cost.fixed), modes, target)


def test_pairing_is_one_to_one_and_drops_pairs_too_far_apart():
    model_hz = np.array([10.0, 20.0, 30.0, 40.0])
    ident = np.array([20.4, 31.0, 100.0, 19.0])
    mi, ii = pair_frequencies(model_hz, ident)
    pairs = dict(zip(mi.tolist(), ii.tolist(), strict=True))
    assert pairs == {1: 0, 2: 1}  # 19 Hz goes nowhere (20 Hz is taken by the nearer 20.4), 100 Hz is 10 % off all
    assert pair_frequencies(model_hz, [])[0].size == 0
    mi, ii = pair_frequencies([0.0, 20.0, np.nan], [0.0, 20.5, -3.0])  # not positive: left unpaired
    assert mi.tolist() == [1] and ii.tolist() == [1]
    assert pair_frequencies([], ident)[1].size == 0
    mi, ii = pair_frequencies(model_hz, ident, max_log_ratio=1.0)
    assert sorted(mi.tolist()) == [0, 1, 2, 3]


def test_residual_peaks_with_eq8_noise_take_one_degree_of_freedom_per_term():
    """Eq. 8 noise alone, 28 channels x 1000 lines, windows of one line (independent, so Bonferroni is exact):
    with one degree of freedom per term the false-peak rate is the stated 10 %; taken as Gaussian noise of the
    same power (two per term) it is near 100 %, because the Eq. 8 modulus has a heavier tail."""
    rng = np.random.default_rng(1)
    f = np.arange(1000) * 0.05
    n_rep = 300
    eq8 = gauss = 0
    for _ in range(n_rep):
        e = eq8_noise((28, 1000), 1.0, rng)
        eq8 += residual_peaks(f, e, sigma=1.0, window=1, p_value=0.1, dof_per_term=1)[0].size > 0
        gauss += residual_peaks(f, e, sigma=1 / np.sqrt(2), window=1, p_value=0.1)[0].size > 0
    assert 0.05 < eq8 / n_rep < 0.16  # binomial 300 x 0.1: 30 +- 5
    assert gauss / n_rep > 0.9


def test_a_planted_peak_in_eq8_noise_is_found_where_it_is():
    rng = np.random.default_rng(2)
    f = np.arange(2000) * 0.05
    e = eq8_noise((28, 2000), 1.0, rng)
    e[:, 1200:1205] += 3.0  # 5 lines of excess on every channel
    found, excess, sigma = residual_peaks(f, e, sigma=1.0, window=7, p_value=0.01, dof_per_term=1)
    assert sigma == 1.0 and found.size >= 1
    assert abs(found[np.argmax(excess)] - f[1202]) <= 3 * 0.05


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"dof_per_term": 3, "sigma": 1.0}, "dof_per_term 3"), ({"dof_per_term": 1}, "Eq. 8 amplitude")],
)
def test_residual_peaks_refuse_a_bad_number_of_degrees_of_freedom(kwargs, match):
    e = np.ones((2, 50), dtype=complex)
    with pytest.raises(ParameterError, match=match):
        residual_peaks(np.arange(50.0), e, **kwargs)
