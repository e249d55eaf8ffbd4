"""Evidence estimators against a brute-force integral of a two-parameter posterior."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import special

from bayespelvis.bayes.evidence import (
    EDGE_MASS_LIMIT,
    importance_log_evidence,
    laplace_log_evidence,
    nested_log_evidence,
    nested_log_evidence_box,
)
from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import Posterior, find_map
from bayespelvis.errors import ParameterError
from bayespelvis.frf.data import simulate
from bayespelvis.frf.noise import eq8_noise
from tests.conftest import specimen

GRID = 301  # nodes per axis of the reference integral (trapezoid; the posterior spans ~30 nodes)


@pytest.fixture(scope="module")
def small_posterior(model):
    """k_il_L and m_sac free, 6 outputs x 12 lines, noise 2 % of the peak: a posterior ~10 % of the prior box."""
    theta = specimen(model, 7, seed=21)
    clean = simulate(model, theta, "screening").select([0, 4, 8, 18, 22, 27])
    g = 0.02 * float(np.abs(clean.H).max())
    data = replace(clean, H=clean.H + eq8_noise(clean.H.shape, g, np.random.default_rng(5)), noise_g=g)
    free = ("k_il_L", "m_sac")
    lik = FRFLikelihood(model, data, free, fixed=theta, require_all_outputs=False)
    return Posterior(lik), theta[model.parameters.indices(free)]


def _brute_force_log_evidence(post: Posterior) -> float:
    lo, hi = post.prior.lower, post.prior.upper
    a = np.linspace(lo[0], hi[0], GRID)
    b = np.linspace(lo[1], hi[1], GRID)
    pts = np.stack(np.meshgrid(a, b, indexing="ij"), axis=-1).reshape(-1, 2)
    ll = np.concatenate([post.likelihood(pts[i : i + 4096]) for i in range(0, pts.shape[0], 4096)]).reshape(GRID, GRID)
    w = np.ones(GRID)
    w[[0, -1]] = 0.5
    cell = (a[1] - a[0]) * (b[1] - b[0]) / ((hi[0] - lo[0]) * (hi[1] - lo[1]))  # uniform prior density x area
    return float(special.logsumexp(ll + np.log(np.outer(w, w) * cell)))


def test_evidence_estimators_match_the_integral(small_posterior):
    post, truth = small_posterior
    reference = _brute_force_log_evidence(post)
    rng = np.random.default_rng(3)
    mapres = find_map(post, truth)
    lap = laplace_log_evidence(post, mapres)
    draws = post.to_theta(rng.multivariate_normal(mapres.x, mapres.covariance, 4000))
    imp = importance_log_evidence(post, draws[post.prior.contains(draws)], rng)
    nest = nested_log_evidence(post, rng, nlive=300, dlogz=0.05, maxcall=200_000)
    print(f"log Z: grid {reference:.3f}, Laplace {lap.log_z:.3f}, IS {imp.log_z:.3f} +- {imp.log_z_err:.3f}, "
          f"nested {nest.log_z:.3f} +- {nest.log_z_err:.3f}")  # fmt: skip
    # nested sampling is the reference estimator: within its error of the integral (measured 1203.975 +- 0.057
    # against 1203.982)
    assert abs(nest.log_z - reference) < 3 * nest.log_z_err + 0.05
    # this posterior is far from Gaussian (Laplace off by 2.7 nats): importance sampling from a Student-t fitted
    # to Laplace draws is then either right or says it is unreliable (relative ESS below 0.1)
    assert abs(imp.log_z - reference) < 3 * imp.log_z_err + 0.02 or imp.diagnostic < 0.1


def test_nested_sampling_in_a_box_about_the_map_matches_the_integral(small_posterior):
    """This posterior is far from Gaussian: +-8 Laplace SDs cut it, and the box is doubled."""
    post, truth = small_posterior
    reference = _brute_force_log_evidence(post)
    nest = nested_log_evidence_box(post, find_map(post, truth), np.random.default_rng(4), nlive=200)
    print(f"log Z: grid {reference:.3f}, nested in the box {nest.log_z:.3f} +- {nest.log_z_err:.3f}, "
          f"+-{nest.half_width:g} SD, edge mass {nest.edge_mass:.2g}, {nest.n_evaluations} calls")  # fmt: skip
    assert nest.half_width == 16.0 and nest.edge_mass <= EDGE_MASS_LIMIT
    assert abs(nest.log_z - reference) < 3 * nest.log_z_err + 0.05


def test_nested_sampling_stopped_by_its_budget_says_so(small_posterior):
    post, truth = small_posterior
    nest = nested_log_evidence_box(post, find_map(post, truth), np.random.default_rng(4), maxcall=150)
    assert nest.edge_mass == np.inf  # not converged: no box can be said to have held the posterior


def test_nested_sampling_in_a_box_too_small_says_so(small_posterior):
    post, truth = small_posterior
    nest = nested_log_evidence_box(post, find_map(post, truth), np.random.default_rng(4), half_width=2.0, widenings=0)
    assert nest.half_width == 2.0 and nest.edge_mass > EDGE_MASS_LIMIT


@pytest.mark.parametrize(("option", "value"), [("half_width", 0.5), ("half_width", np.nan), ("widenings", -1)])
def test_nested_sampling_in_a_box_rejects_bad_options(small_posterior, option, value):
    post, truth = small_posterior
    with pytest.raises(ParameterError, match=option):
        nested_log_evidence_box(post, find_map(post, truth), np.random.default_rng(0), **{option: value})
