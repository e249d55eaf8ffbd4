"""Posterior checks against the truth: coverage (Laplace, all cases), version A's misfit flagged."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from bayespelvis.bayes.checks import coverage, predictive_check
from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import Posterior, find_map
from bayespelvis.frf.data import simulate
from tests.conftest import specimen


def test_coverage_of_a_known_gaussian(rng):
    """The checks themselves: truth drawn from the 'posterior' gives chi-square Mahalanobis distances."""
    cov = np.array([[1.0, 0.9], [0.9, 1.0]])
    m2 = []
    for _ in range(300):
        truth = rng.multivariate_normal([0, 0], cov)
        c = coverage(rng.multivariate_normal([0, 0], cov, 4000), truth, ("a", "b"))
        m2.append(c.mahalanobis2)
    assert stats.kstest(m2, stats.chi2(2).cdf).pvalue > 0.001


def _laplace_draws(post, start, rng, n=4000):
    res = find_map(post, start, max_nfev=500)
    return post.to_theta(rng.multivariate_normal(res.x, res.covariance, n)), res


def test_laplace_posterior_covers_the_truth_in_all_seven_cases(model, capsys):
    """Fast stand-in for the MCMC coverage study (slow suite): version B, specimens, Eq. 8 data, 56 lines.

    The Laplace Gaussian is a valid stand-in only where the MAP is interior. Where a case puts ``f_k`` or
    ``f_c`` at 0, the bound of the prior, and the recording's noise leaves it uncertain (case 1: SD 0.03-0.07),
    the MAP sits on the bound and the Gaussian about it is not the posterior (measured squared Mahalanobis
    2300 in case 1, 583 in case 3 for all 20 parameters; the MCMC of the slow suite samples the truncated
    posterior itself). So: the 18 physical parameters' marginal in all 7 cases, all 20 where both factors
    are interior (cases 6, 7).
    """
    from bayespelvis.bayes.coverage import correlated_p_value

    rng = np.random.default_rng(7)
    n_out, n_pairs, lines, flats = 0, 0, [], []
    for c in range(1, 8):
        theta = specimen(model, c, seed=100 + c)
        data = simulate(model, theta, "updating", noise=True, rng=np.random.default_rng(2000 + c))
        post = Posterior(FRFLikelihood(model, data, model.parameters.names))
        draws, _ = _laplace_draws(post, theta, rng)
        interior = bool(np.all(theta[-2:] > 0))
        keep = slice(None) if interior else slice(0, 18)
        cov = coverage(draws[:, keep], theta[keep], post.names[keep])
        flats.append(draws[:, keep])
        assert cov.within(0.999), (c, cov.mahalanobis2)
        n_out += int(cov.outside95.sum())
        n_pairs += cov.z.size
        lines.append(
            f"case {c} ({cov.z.size} parameters): mahal^2 {cov.mahalanobis2:5.1f} (p {cov.p_value:.3f}), "
            f"outside 95 %: {int(cov.outside95.sum())}"
        )
    p_binom = stats.binomtest(n_out, n_pairs, 0.05).pvalue
    p = correlated_p_value(n_out, flats, rng)
    with capsys.disabled():
        print(
            "\nLaplace coverage, version B:\n"
            + "\n".join(lines)
            + f"\n{n_out}/{n_pairs} outside; p = {p:.4f} with correlations (binomial as if independent: {p_binom:.2g})"
        )
    assert p > 0.001


@pytest.mark.parametrize("case", [1, 3, 7])
def test_predictive_check_flags_version_a_exactly_where_physics_is_missing(model, case):
    theta = specimen(model, case, seed=200 + case)
    data = simulate(model, theta, "updating", noise=True, rng=np.random.default_rng(3000 + case))
    rng = np.random.default_rng(case)
    fixed = theta.copy()
    fixed[-2:] = 0.0
    lik_a = FRFLikelihood(model, data, model.free_parameters("A"), fixed=fixed)
    post_a = Posterior(lik_a)
    draws_a, map_a = _laplace_draws(post_a, fixed[:18], rng, 500)
    check_a = predictive_check(lik_a, draws_a, rng)
    lik_b = FRFLikelihood(model, data, model.parameters.names)
    draws_b, _ = _laplace_draws(Posterior(lik_b), theta, rng, 500)
    check_b = predictive_check(lik_b, draws_b, rng)
    assert not check_b.flagged and 0.8 < check_b.chi2_per_dof < 1.2
    if case == 1:  # f_k = f_c = 0: version A is the true model
        assert not check_a.flagged
    else:
        print(f"case {case}: version A chi2/dof {check_a.chi2_per_dof:.3g}")
        # at the recording's noise (g = 5e-6 max|alpha| of the 0.05 Hz lines) the misfit is tens to thousands of
        # times the noise: measured chi2/dof 38 (case 3) and 236 (case 7)
        assert check_a.flagged and check_a.chi2_per_dof > 10
        # and the constant model's bias, in posterior SDs, is large for the sacroiliac damping
        sd = np.sqrt(np.diag(map_a.covariance)) * post_a.scale
        bias = (map_a.theta - theta[:18]) / sd
        print(f"case {case}: c_s_L bias {bias[post_a.names.index('c_s_L')]:.3g} SD")
        assert np.abs(bias[post_a.names.index("c_s_L")]) > 10
