"""Likelihoods: the four noise models against their formulas, batching, and bad data."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import integrate, stats

from bayespelvis.bayes.likelihood import FRFLikelihood, match_outputs
from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import simulate
from tests.conftest import specimen

LOGL_RTOL = 1e-12
# Two exact FRF routes agree to ~1e-12 of the peak; against residuals of noise size that is ~1e-7 nats.
LOGL_ROUTES_ATOL = 1e-5


def test_gaussian_is_the_formula(model, case7_updating):
    data, theta = case7_updating
    lik = FRFLikelihood(model, data, model.parameters.names)
    r = lik.residuals(theta)
    var = data.noise_g**2 / 2
    expect = -0.5 * np.sum(np.abs(r) ** 2) / var - r.size * np.log(2 * np.pi * var)
    assert_allclose(lik(theta), expect, rtol=LOGL_RTOL)
    assert_allclose(lik.pointwise(theta).sum(), expect, rtol=LOGL_RTOL)


def test_fast_path_on_reordered_subset_of_outputs_is_the_formula(model, case7_updating):
    """The precomputed modal route with the data's own outputs (a subset, shuffled) against a direct solve."""
    from bayespelvis.frf.synthesis import frf_direct

    data, theta = case7_updating
    rows = [27, 3, 14, 0, 9]
    sub = data.select(rows)
    lik = FRFLikelihood(model, sub, model.parameters.names, require_all_outputs=False)
    assert lik._evaluator is not None and lik._evaluator.fast
    r = frf_direct(model, theta, sub.omega)[lik.rows] - sub.H
    var = data.noise_g**2 / 2
    expect = -0.5 * np.sum(np.abs(r) ** 2) / var - r.size * np.log(2 * np.pi * var)
    assert_allclose(lik(theta), expect, rtol=0, atol=LOGL_ROUTES_ATOL)
    assert_allclose(lik.predict(theta), frf_direct(model, theta, sub.omega)[lik.rows], rtol=1e-9, atol=0)


def test_fine_grids_use_the_pole_residue_route(model):
    """Above 600 lines the likelihood evaluates as frf(method='auto') does: poles, not the modal evaluator."""
    from bayespelvis.frf.synthesis import frf

    theta = specimen(model, 7, seed=3)
    data = simulate(model, theta, "modal", noise=True, rng=np.random.default_rng(3))
    lik = FRFLikelihood(model, data, model.parameters.names)
    assert lik._evaluator is None
    assert_allclose(lik.predict(theta), frf(model, theta, data.omega, method="poles"), rtol=0, atol=0)


@pytest.mark.parametrize(
    ("theta", "message"),
    [
        (np.ones(19), r"parameter vector has shape \(19,\), expected \(20,\) or \(n_batch, 20\)"),
        (np.ones((2, 3, 20)), r"parameter vector has shape \(2, 3, 20\)"),
        (np.r_[np.ones(2), np.nan, np.ones(17)], r"parameter 'm_sac' is not finite: nan"),
    ],
)
def test_bad_parameter_vectors(model, case7_updating, theta, message):
    data, _ = case7_updating
    lik = FRFLikelihood(model, data, model.parameters.names)
    with pytest.raises(ParameterError, match=message):
        lik(theta)


def test_at_the_truth_the_standardised_residuals_are_chi_square(model, case7_updating):
    """sum |r|^2 / (g^2/2) has mean 2N and, for Eq. 8 noise, variance 8N (kurtosis of the half-normal modulus)."""
    data, theta = case7_updating
    lik = FRFLikelihood(model, data, model.parameters.names)
    r = lik.residuals(theta)
    t = np.sum(np.abs(r) ** 2) / (data.noise_g**2 / 2)
    n = r.size
    assert abs(t - 2 * n) < 4 * np.sqrt(8 * n)


@pytest.mark.parametrize("noise", ["gaussian", "jeffreys", "eq6", "eq8"])
def test_batch_equals_single_evaluations(model, case7_updating, noise):
    data, theta = case7_updating
    lik = FRFLikelihood(model, data, model.parameters.names, noise=noise)
    batch = theta * np.random.default_rng(0).normal(1.0, 1e-5, (4, theta.size))
    values = lik(batch)
    assert values.shape == (4,)
    # batched BLAS paths round differently: agree to 1e-4 nats (MCMC acceptance is insensitive below ~1e-2)
    assert_allclose(values, [lik(b) for b in batch], rtol=0, atol=1e-4)
    assert lik.pointwise(batch).shape == (4, data.frequency_hz.size)


def test_jeffreys_marginal_is_the_integral_over_g(model):
    """exp(log L_jeffreys) = integral of the Gaussian likelihood times 1/g dg (one FRF, 3 lines)."""
    theta = specimen(model, 2, seed=4)
    data = simulate(model, theta, "screening", noise=True, rng=np.random.default_rng(3)).select([27]).band(50, 150)
    lik = FRFLikelihood(model, data, model.parameters.names, noise="jeffreys", require_all_outputs=False)
    r = lik.residuals(theta * 1.0001)
    s = np.sum(np.abs(r) ** 2)
    n = 2 * r.size

    def integrand(log_g):
        var = np.exp(2 * log_g) / 2
        return np.exp(-0.5 * s / var - 0.5 * n * np.log(2 * np.pi * var) - lik(theta * 1.0001))

    g0 = np.sqrt(2 * s / n)
    value, _ = integrate.quad(integrand, np.log(g0) - 5, np.log(g0) + 5, limit=200)
    assert_allclose(value, 1.0, rtol=1e-8)  # d(log g) = dg / g: the Jeffreys prior


def test_eq6_weights_the_imaginary_part_tenfold(model, case7_updating):
    data, theta = case7_updating
    eq6 = FRFLikelihood(model, data, model.parameters.names, noise="eq6")
    r = eq6.residuals(theta * 1.0001)
    s = np.sum(r.real**2 + 10 * r.imag**2)
    jef = FRFLikelihood(model, data, model.parameters.names, noise="jeffreys")
    s_jef = np.sum(np.abs(r) ** 2)
    n = 2 * r.size
    assert_allclose(
        eq6(theta * 1.0001) - jef(theta * 1.0001), -0.5 * n * np.log(s / s_jef) + 0.5 * r.size * np.log(10), rtol=1e-10
    )


def test_eq8_exact_density_integrates_to_one_and_matches_samples(rng):
    g = 0.7

    def density(rho):  # per complex residual, times the polar area element 2 pi rho
        return 2 * np.pi * rho * np.exp(-(rho**2) / (2 * g**2)) / (np.pi * np.sqrt(2 * np.pi) * g * rho)

    total, _ = integrate.quad(density, 0, np.inf)
    assert_allclose(total, 1.0, rtol=1e-10)
    # the modulus of Eq. 8 draws follows this radial density (half-normal)
    from bayespelvis.frf.noise import eq8_noise

    e = eq8_noise((20000,), g, rng)
    cdf = lambda x: integrate.quad(density, 0, x)[0]  # noqa: E731
    assert stats.kstest(np.abs(e), np.vectorize(cdf)).pvalue > 0.001


def test_version_free_parameters(model):
    assert len(model.free_parameters("A")) == 18
    assert model.free_parameters("B") == model.parameters.names
    with pytest.raises(ParameterError, match=r"version 'C' is not in the model file; its versions: \['A', 'B'\]"):
        model.free_parameters("C")


def test_missing_outputs_are_a_clear_error(model, case7_updating):
    data, _ = case7_updating
    partial = data.select(list(range(20)))
    with pytest.raises(DataError, match=r"data lack 8 of the model's 28 outputs: sacrum\.p1\.z, sacrum\.p2\.x"):
        FRFLikelihood(model, partial, model.parameters.names)
    assert match_outputs(model, partial, require_all=False).tolist() == list(range(20))


@pytest.mark.parametrize(
    ("kwargs", "exc", "message"),
    [
        ({"noise": "cauchy"}, ParameterError, r"noise 'cauchy' must be one of"),
        ({"free": ()}, ParameterError, r"free: at least one parameter must be free"),
        ({"g": -1.0}, ParameterError, r"noise amplitude g must be positive, got -1\.0"),
        ({"free": ("m_sac", "zeta")}, ParameterError, r"unknown parameter 'zeta'"),
    ],
)
def test_bad_likelihood_options(model, case7_updating, kwargs, exc, message):
    data, _ = case7_updating
    args = {"free": model.parameters.names, **kwargs}
    with pytest.raises(exc, match=message):
        FRFLikelihood(model, data, **args)


def test_gaussian_needs_g(model):
    from dataclasses import replace

    data = replace(simulate(model, model.parameters.nominal, "screening"), noise_g=None)
    with pytest.raises(DataError, match=r"noise 'gaussian' needs the noise amplitude g .* use noise='jeffreys'"):
        FRFLikelihood(model, data, model.parameters.names)


def test_unknown_channel_label(model, case7_updating):
    from dataclasses import replace

    data, _ = case7_updating
    bad = replace(data, labels=("hip.x", *data.labels[1:]))
    with pytest.raises(DataError, match=r"data FRF 'hip\.x' is not an output of model"):
        FRFLikelihood(model, bad, model.parameters.names)
