"""Noise of one amplitude in another FRF kind (``[model] noise_kind``): simulation, likelihood, updating cost.

The model is the paper's pelvis with ``noise_kind = "accelerance"`` (the compiled kernel's fused sum of squares
does not apply to it, so the NumPy path is what runs); the truth is a specimen away from the nominal values.
Ground truth: the Gaussian, Eq. 8 and Jeffreys densities written out line by line with the receptance
amplitude ``g omega^-2`` (scipy.stats), the weighted Eq. 6 sum written out, finite differences.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import stats

from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import Posterior, _whitened_jacobian
from bayespelvis.bayes.priors import model_prior
from bayespelvis.errors import DataError
from bayespelvis.frf.data import noise_line_scale, simulate
from bayespelvis.frf.grids import MODAL_GRID, FrequencyGrid
from bayespelvis.frf.synthesis import frf
from bayespelvis.model.assembly import PelvisModel, build_model
from bayespelvis.model.spec import load_model, parse_model
from bayespelvis.model.specimens import draw_specimen
from bayespelvis.update.cost import UpdateCost
from bayespelvis.update.search import noise_floor

LOGL_RTOL = 1e-10  # the density written out against the likelihood (sums of ~3000 terms of ~1e4 nats)
JAC_RTOL = 1e-5  # analytic against central differences (relative step 1e-6), fraction of the largest entry
N_SIGMA = 4.0  # statistical checks: tolerance in standard errors

GRID = FrequencyGrid("noise-kind-test", np.linspace(5.0, 500.0, 60))


@pytest.fixture(scope="module")
def accel_model() -> PelvisModel:
    spec = load_model("pelvis.toml")
    raw = dict(spec.raw)
    raw["model"] = {**raw["model"], "noise_kind": "accelerance"}
    return build_model(parse_model(raw, path=spec.path))


@pytest.fixture(scope="module")
def truth(accel_model: PelvisModel) -> np.ndarray:
    return draw_specimen(accel_model, np.random.default_rng(5))


@pytest.fixture(scope="module")
def noisy(accel_model: PelvisModel, truth: np.ndarray):
    return simulate(accel_model, truth, GRID, noise=True, rng=np.random.default_rng(8))


def test_the_line_scale_of_each_kind():
    w = np.array([1.0, 2.0, 10.0])
    assert noise_line_scale("receptance", w) is None
    assert_allclose(noise_line_scale("mobility", w), 1 / w, rtol=1e-15)
    assert_allclose(noise_line_scale("accelerance", w), w**-2.0, rtol=1e-15)
    with pytest.raises(DataError, match="at 0 Hz"):
        noise_line_scale("accelerance", [0.0, 1.0])
    with pytest.raises(DataError, match="noise kind 'jerk'"):
        noise_line_scale("jerk", w)


def test_simulated_noise_has_one_amplitude_in_the_noise_kind(accel_model, truth, noisy):
    """``(D - H) omega^2`` is Eq. 8 noise of amplitude g, ``g = 5e-6 max|H_acc|`` over the 0.05 Hz recording."""
    w = GRID.omega
    e_acc = (noisy.H - frf(accel_model, truth, w)) * w**2
    ref = MODAL_GRID.omega[MODAL_GRID.omega > 0]
    g = 5e-6 * float(np.abs(frf(accel_model, truth, ref) * ref**2).max())
    assert_allclose(noisy.noise_g, g, rtol=1e-12)
    u = np.abs(e_acc) ** 2 / g**2  # n_n^2: mean 1, variance 2
    se = np.sqrt(2.0 / u[:, :30].size)
    for half in (u[:, :30], u[:, 30:]):  # the same amplitude at low and high lines (receptance: 100x apart)
        assert abs(half.mean() - 1.0) < N_SIGMA * se


@pytest.mark.parametrize("noise", ["gaussian", "eq8", "jeffreys"])
def test_likelihood_is_the_density_of_the_receptances_line_by_line(accel_model, truth, noisy, noise):
    lik = FRFLikelihood(accel_model, noisy, accel_model.parameters.names, noise=noise)
    amp = noisy.noise_g * GRID.omega**-2.0  # the receptance amplitude per line
    thetas = np.stack([truth, draw_specimen(accel_model, np.random.default_rng(6), spread=0.01)])
    r = frf(accel_model, thetas, GRID.omega) - noisy.H
    if noise == "gaussian":
        sd = amp / np.sqrt(2.0)
        expect = (stats.norm.logpdf(r.real, 0, sd) + stats.norm.logpdf(r.imag, 0, sd)).sum(axis=(-2, -1))
    elif noise == "eq8":
        rho = np.abs(r)
        expect = np.sum(-np.log(np.pi * np.sqrt(2 * np.pi) * amp * rho) - rho**2 / (2 * amp**2), axis=(-2, -1))
    else:  # Jeffreys: only differences are fixed by the formula, -(n/2) log(S'_1 / S'_0)
        s = np.sum(np.abs(r * GRID.omega**2) ** 2, axis=(-2, -1))
        expect = -0.5 * lik.n_real * np.log(s / s[0])
    got = lik(thetas)
    if noise == "jeffreys":
        got = got - got[0]
    assert_allclose(got, expect, rtol=LOGL_RTOL, atol=1e-8)
    if noise != "jeffreys":  # (Jeffreys' pointwise terms add up to the profile likelihood instead)
        assert_allclose(lik.pointwise(thetas).sum(axis=-1), got, rtol=LOGL_RTOL)


def test_whitened_residuals_and_their_jacobian_follow_the_lines(accel_model, truth, noisy):
    lik = FRFLikelihood(accel_model, noisy, accel_model.parameters.names)
    other = draw_specimen(accel_model, np.random.default_rng(6), spread=0.01)
    w0, w1 = lik.whitened_residuals(truth), lik.whitened_residuals(other)
    assert_allclose(-0.5 * (w1 @ w1 - w0 @ w0), lik(other) - lik(truth), rtol=1e-9)
    post = Posterior(lik, model_prior(accel_model, lik.free))
    x = truth / post.scale
    jac = _whitened_jacobian(post, truth)
    step = 1e-6 * np.maximum(np.abs(x), 1e-3)
    fd = np.empty_like(jac)
    for i in range(x.size):
        up, dn = x.copy(), x.copy()
        up[i] += step[i]
        dn[i] -= step[i]
        fd[:, i] = (lik.whitened_residuals(post.to_theta(up)) - lik.whitened_residuals(post.to_theta(dn))) / (
            2 * step[i]
        )
    assert np.abs(jac - fd).max() <= JAC_RTOL * np.abs(fd).max()


def test_the_updating_cost_weighs_each_line_as_the_noise_kind_says(accel_model, truth, noisy):
    """``J = sum_k (omega_k / omega_max)^4 |H - D|^2`` (weights 1, 1); its Jacobian; its noise floor."""
    cost = UpdateCost(accel_model, noisy, "B", fixed=truth, weights=(1.0, 1.0))
    x = cost.x_of(truth) * 1.01
    w4 = (GRID.omega / GRID.omega.max()) ** 4
    r = frf(accel_model, cost.theta(x), GRID.omega) - noisy.H
    assert_allclose(cost.cost(x), np.sum(w4 * np.abs(r) ** 2), rtol=1e-10)
    assert_allclose(cost.data_cost, np.sum(w4 * np.abs(noisy.H) ** 2), rtol=1e-12)  # a model predicting 0
    _, jac = cost.residuals_jacobian(x)
    fd = np.empty_like(jac)
    for i in range(x.size):
        h = 1e-6 * max(abs(x[i]), 1e-3)
        up, dn = x.copy(), x.copy()
        up[i] += h
        dn[i] -= h
        fd[:, i] = (cost.residuals(up) - cost.residuals(dn)) / (2 * h)
    assert np.abs(jac - fd).max() <= JAC_RTOL * np.abs(fd).max()
    # the floor: the expected cost at the truth over Eq. 8 noise of the noise kind
    clean = frf(accel_model, truth, GRID.omega)
    rng = np.random.default_rng(3)
    draws = []
    for _ in range(40):
        d = simulate(accel_model, truth, GRID, noise=True, rng=rng, noise_g=noisy.noise_g)
        draws.append(np.sum(w4 * np.abs(clean - d.H) ** 2))
    floor = noise_floor(cost)
    se = np.std(draws, ddof=1) / np.sqrt(len(draws))
    assert abs(np.mean(draws) - floor) < N_SIGMA * se


def test_the_pelvis_keeps_one_amplitude_in_the_receptances(model, truth):
    """Without the key nothing changes: no line scale; Eq. 6 with the paper's weights (1, 10), unweighted by line."""
    data = simulate(model, truth, GRID, noise=True, rng=np.random.default_rng(8))
    lik = FRFLikelihood(model, data, model.parameters.names)
    assert lik.line_scale is None
    assert_allclose(lik.noise_amplitude, data.noise_g)
    cost = UpdateCost(model, data, "B", fixed=truth)
    assert cost.weights == (1.0, 10.0) and cost.noise_unit == 1.0
    r = frf(model, truth, GRID.omega) - data.H
    assert_allclose(cost.cost(cost.x_of(truth)), np.sum(r.real**2 + 10 * r.imag**2), rtol=1e-10)


def test_a_grid_with_0_hz_loses_that_line_under_another_noise_kind(accel_model, truth):
    """Noise constant in accelerance has no receptance amplitude at 0 Hz: simulate leaves the line out, says so."""
    grid = FrequencyGrid("with-dc", np.linspace(0.0, 500.0, 51))
    data = simulate(accel_model, truth, grid, noise=True, rng=np.random.default_rng(2))
    assert data.frequency_hz[0] == 10.0 and data.meta["dropped_0_hz"]
    assert simulate(accel_model, truth, grid).frequency_hz[0] == 0.0  # noise-free: every line
