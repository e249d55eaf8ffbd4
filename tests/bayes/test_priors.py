"""Priors from the model file: normalisation, quantiles, sampling, support."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import integrate, stats

from bayespelvis.bayes.priors import IndependentPrior, model_prior
from bayespelvis.errors import ModelError


def one(kind, a, b, lo, hi):
    return IndependentPrior(("p",), (kind,), np.array([a]), np.array([b]), np.array([lo]), np.array([hi]))


@pytest.mark.parametrize(
    ("prior", "reference"),
    [
        (one("uniform", 0.7, 1.3, 0.7, 1.3), stats.uniform(0.7, 0.6)),
        (one("lognormal", np.log(2.0), 0.3, 0.0, np.inf), stats.lognorm(0.3, scale=2.0)),
        (one("normal", 0.5, 0.4, 0.0, np.inf), stats.truncnorm((0 - 0.5) / 0.4, np.inf, loc=0.5, scale=0.4)),
    ],
    ids=["uniform", "lognormal", "normal-truncated-at-0"],
)
def test_density_and_quantiles_match_scipy(prior, reference):
    x = reference.ppf(np.linspace(0.01, 0.99, 9))
    assert_allclose(prior.log_pdf(x[:, None]), reference.logpdf(x), rtol=1e-10)
    q = np.linspace(0.01, 0.99, 7)
    assert_allclose(prior.ppf(q[:, None])[:, 0], reference.ppf(q), rtol=1e-9)
    assert_allclose(prior.cdf(x[:, None])[:, 0], reference.cdf(x), rtol=1e-9)
    lo, hi = reference.support()
    assert_allclose(prior.cdf(np.array([[lo - 1.0], [hi + 1.0]]))[:, 0], [0.0, 1.0])  # 0 below, 1 above
    total, _ = integrate.quad(lambda t: np.exp(prior.log_pdf(np.array([t]))), *reference.support(), limit=200)
    assert_allclose(total, 1.0, rtol=1e-6)


def test_default_priors_are_uniform_30_percent_and_factors_0_to_2(model, rng):
    prior = model_prior(model)
    nominal = model.parameters.nominal
    phys = np.arange(18)
    assert_allclose(prior.lower[phys], 0.7 * nominal[phys], rtol=1e-12)
    assert_allclose(prior.upper[phys], 1.3 * nominal[phys], rtol=1e-12)
    assert prior.lower[18:].tolist() == [0.0, 0.0] and prior.upper[18:].tolist() == [2.0, 2.0]
    draws = prior.sample(rng, 2000)
    assert prior.contains(draws).all()
    assert stats.kstest((draws[:, 0] - prior.lower[0]) / (prior.upper[0] - prior.lower[0]), "uniform").pvalue > 0.001
    outside = nominal.copy()
    outside[3] *= 1.31
    assert not prior.contains(outside)
    assert prior.log_pdf(outside) == -np.inf


def test_missing_prior_is_an_error(model):
    from dataclasses import replace

    spec = model.spec
    params = tuple(replace(p, prior=None) if p.name == "k_pv" else p for p in spec.parameters)
    other = replace(model, spec=replace(spec, parameters=params))
    with pytest.raises(ModelError, match=r"parameters\.k_pv\.prior: missing \(needed for sampling\)"):
        model_prior(other)
