"""Eq. 8 noise: its level, its per-component variance g^2/2 and its half-normal modulus."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import stats

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import simulate
from bayespelvis.frf.noise import add_eq8_noise, component_variance, eq8_noise, noise_scale
from bayespelvis.model.cases import CASES


def test_noise_level_is_5e6_of_the_largest_frf_magnitude(model, rng):
    data = simulate(model, CASES[7].theta(model), "updating")
    noisy = add_eq8_noise(data.H, rng)
    assert noisy.g == pytest.approx(5e-6 * np.abs(data.H).max(), rel=1e-15)
    assert noisy.variance == pytest.approx(noisy.g**2 / 2)


def test_noise_moments_match_the_stated_variance(rng):
    g = 2.0
    e = eq8_noise((400_000,), g, rng)
    n = e.size
    # mean 0, variance g^2/2 per component, uncorrelated components
    for part in (e.real, e.imag):
        assert abs(part.mean()) < 5 * np.sqrt(component_variance(g) / n)
        # the sample variance of n draws has sd ~ sqrt((mu4 - s^4)/n); mu4 of g n cos(phi) is 9 g^4 / 8
        sd_var = np.sqrt((9 / 8 * g**4 - component_variance(g) ** 2) / n)
        assert abs(part.var() - component_variance(g)) < 5 * sd_var
    assert abs(np.corrcoef(e.real, e.imag)[0, 1]) < 5 / np.sqrt(n)
    # E|e|^4 = 3 g^4 (half-normal modulus), not 2 g^4 (complex Gaussian)
    assert_allclose(np.mean(np.abs(e) ** 4), 3 * g**4, rtol=0.03)


def test_noise_modulus_is_half_normal_and_phase_uniform(rng):
    g = 0.5
    e = eq8_noise((50_000,), g, rng)
    assert stats.kstest(np.abs(e) / g, stats.halfnorm.cdf).pvalue > 0.001
    # a complex Gaussian of the same variance would have a Rayleigh modulus: clearly rejected
    assert stats.kstest(np.abs(e) / g, stats.rayleigh(scale=np.sqrt(0.5)).cdf).pvalue < 1e-6
    phase = np.angle(e * np.sign(np.real(np.exp(0j))))
    # the phase of n_n exp(j 2 pi u) is uniform (a sign flip of n_n adds pi)
    assert stats.kstest((phase + np.pi) / (2 * np.pi), stats.uniform.cdf).pvalue > 0.001


def test_noise_is_reproducible_with_the_same_seed(model):
    theta = CASES[3].theta(model)
    a = simulate(model, theta, "screening", noise=True, rng=np.random.default_rng(7))
    b = simulate(model, theta, "screening", noise=True, rng=np.random.default_rng(7))
    c = simulate(model, theta, "screening", noise=True, rng=np.random.default_rng(8))
    assert np.array_equal(a.H, b.H) and not np.array_equal(a.H, c.H)


@pytest.mark.parametrize(
    ("call", "exc", "message"),
    [
        (lambda r: eq8_noise((3,), -1.0, r), ParameterError, r"noise amplitude g must be finite and >= 0, got -1\.0"),
        (lambda r: eq8_noise((3,), 1.0, 42), ParameterError, r"rng must be a numpy\.random\.Generator, got int"),
        (lambda r: noise_scale(np.array([1.0, np.nan])), DataError, r"must be non-empty and finite"),
        (lambda r: noise_scale(np.ones(3), factor=-1.0), ParameterError, r"noise factor must be >= 0"),
    ],
)
def test_bad_noise_arguments(rng, call, exc, message):
    with pytest.raises(exc, match=message):
        call(rng)


def test_simulate_needs_an_rng_for_noise(model):
    with pytest.raises(DataError, match=r"noise=True needs an explicit rng"):
        simulate(model, model.parameters.nominal, "screening", noise=True)
