"""Basin weights: the sampling-plus-importance estimator on a target with known weights."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special, stats

from bayespelvis.bayes.multimodal import Basin, locate_basins, weigh_basins
from bayespelvis.bayes.posterior import MapResult
from bayespelvis.bayes.priors import IndependentPrior
from bayespelvis.bayes.sampler import SamplerSettings
from tests.conftest import specimen

WEIGHT_ATOL = 0.03  # absolute, on weights of 0.75 / 0.25


class MixturePosterior:
    """Two separated, correlated Gaussians in 6 dimensions inside a uniform box; known weights 0.75 and 0.25.

    Sampled in scaled coordinates ``x = theta / scale`` with scales far from 1, as the pelvis parameters are,
    so that the evidence's Jacobian ``prod(scale)`` is exercised.
    """

    ndim = 6
    names = tuple(f"p{i}" for i in range(6))

    def __init__(self) -> None:
        self.scale = np.array([1e5, 1e5, 0.5, 2.0, 1e-3, 1.0])
        lo, hi = -10.0 * self.scale, 10.0 * self.scale
        self.prior = IndependentPrior(self.names, ("uniform",) * 6, lo, hi, lo, hi)
        rng = np.random.default_rng(1)
        a = rng.normal(size=(6, 6))
        self.cov = [0.01 * (a @ a.T / 6 + np.eye(6)), 0.02 * np.eye(6)]  # in x
        self.means = [np.zeros(6), np.full(6, 3.0)]  # in x
        self.log_w = np.log([0.75, 0.25])

    def to_x(self, t):
        return np.asarray(t, dtype=float) / self.scale

    def to_theta(self, x):
        return np.asarray(x, dtype=float) * self.scale

    def log_prob(self, x):
        """Mixture density in theta (normalised) times the uniform prior density in theta."""
        xb = np.atleast_2d(x)
        theta = self.to_theta(xb)
        # a density in theta: the x-space Gaussian over the Jacobian prod(scale)
        comps = [
            lw + stats.multivariate_normal(m, c).logpdf(theta / self.scale) - np.sum(np.log(self.scale))
            for lw, m, c in zip(self.log_w, self.means, self.cov, strict=True)
        ]
        out = special.logsumexp(np.stack(comps), axis=0) + self.prior.log_pdf(theta)
        return out if np.ndim(x) == 2 else out[0]


def test_weights_of_a_known_mixture():
    post = MixturePosterior()
    basins = [
        Basin(MapResult(m, post.to_theta(m), float(post.log_prob(m)), c, True, "", 0), 1)
        for m, c in zip(post.means, post.cov, strict=True)
    ]
    settings = SamplerSettings(n_walkers=24, n_ensembles=2, chunk=200, min_steps=600, max_steps=600, seed=3)
    w = weigh_basins(post, basins, np.random.default_rng(0), settings, n_importance=20000)
    assert w.stayed.all()
    # Laplace (exact for Gaussian basins) and importance sampling both recover the known weights
    np.testing.assert_allclose(w.weights, [0.75, 0.25], atol=WEIGHT_ATOL)
    np.testing.assert_allclose(w.weights_importance, [0.75, 0.25], atol=WEIGHT_ATOL)
    # and each basin's evidence is its mixture weight times the prior density (the box holds all the mass)
    log_prior_density = -np.sum(np.log(20.0 * post.scale))
    np.testing.assert_allclose([e.log_z for e in w.importance], post.log_w + log_prior_density, atol=0.1)
    np.testing.assert_allclose([e.log_z for e in w.evidence], post.log_w + log_prior_density, atol=0.1)


def test_locate_basins_clusters_end_points(model):
    from bayespelvis.bayes.likelihood import FRFLikelihood
    from bayespelvis.bayes.posterior import Posterior
    from bayespelvis.frf.data import simulate

    theta = specimen(model, 7, seed=2)
    data = simulate(model, theta, "updating", noise=True, rng=np.random.default_rng(2))
    post = Posterior(FRFLikelihood(model, data, model.parameters.names))
    starts = theta * np.array([[1.0] * 20, [1.002] * 18 + [1.0, 1.0], [0.998] * 18 + [1.0, 1.0]])
    basins = locate_basins(post, starts)
    assert len(basins) == 1 and basins[0].hits == 3
    with pytest.raises(Exception, match=r"no basins to weigh"):
        weigh_basins(post, [], np.random.default_rng(0))
