"""Marginal likelihood (evidence) ``Z = integral p(D | theta) p(theta) d theta`` of a posterior.

Three estimators, from cheap to reference:

* :func:`laplace_log_evidence` -- Gaussian around the MAP,
  ``log Z = log L + log p + (d/2) log 2 pi + (1/2) log |Sigma|``; a parameter
  whose MAP sits on a bound of its support (``f_k = f_c = 0`` in case 1) loses
  the half of the Gaussian outside (``- log 2`` each);
* :func:`importance_log_evidence` -- importance sampling from a multivariate
  Student-t (5 degrees of freedom) fitted to posterior draws, with the
  relative ESS of the weights as its diagnostic (reliable above ~0.1);
* :func:`nested_log_evidence` -- dynesty's nested sampling with the model
  file's prior as prior transform: the reference, affordable when the
  posterior is not too much narrower than the prior (at high noise). It is
  used to validate the other two (``analysis/bayes_evidence.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special, stats

from bayespelvis.bayes.posterior import MapResult, Posterior
from bayespelvis.errors import ParameterError

__all__ = ["Evidence", "importance_log_evidence", "laplace_log_evidence", "nested_log_evidence"]


@dataclass(frozen=True)
class Evidence:
    """An evidence estimate.

    Attributes
    ----------
    log_z : float
        Natural log of the evidence.
    log_z_err : float
        Standard error of ``log_z`` (0 for Laplace).
    method : str
    diagnostic : float
        Relative ESS of the weights (importance sampling), information H in
        nats (nested sampling), number of parameters at a bound (Laplace).
    n_evaluations : int
    """

    log_z: float
    log_z_err: float
    method: str
    diagnostic: float
    n_evaluations: int


def _at(theta: NDArray[np.float64], bound: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Where ``theta`` sits on a finite ``bound`` (to 1e-9 of its size); an infinite bound is never reached."""
    finite = np.isfinite(bound)
    b = np.where(finite, bound, 0.0)
    return np.asarray(finite & (np.abs(theta - b) <= 1e-9 * np.maximum(1.0, np.abs(b))))


def laplace_log_evidence(posterior: Posterior, map_result: MapResult) -> Evidence:
    """Laplace approximation at the MAP (module docstring), in physical units."""
    assert posterior.prior is not None
    d = posterior.ndim
    sign, logdet = np.linalg.slogdet(map_result.covariance)
    if sign <= 0:
        raise ParameterError("Laplace covariance is not positive definite")
    logdet += 2 * np.sum(np.log(posterior.scale))  # x = theta / scale
    lo, hi = posterior.prior.lower, posterior.prior.upper
    at_bound = _at(map_result.theta, lo) | _at(map_result.theta, hi)
    log_z = map_result.log_prob + 0.5 * d * np.log(2 * np.pi) + 0.5 * logdet - np.log(2.0) * np.sum(at_bound)
    return Evidence(float(log_z), 0.0, "laplace", float(np.sum(at_bound)), 0)


def importance_log_evidence(
    posterior: Posterior,
    draws: ArrayLike,
    rng: np.random.Generator,
    n: int = 20000,
    df: float = 5.0,
    inflate: float = 1.2,
    batch: int = 500,
) -> Evidence:
    """Importance-sampling evidence with a Student-t proposal fitted to posterior draws (SI units, (m, d))."""
    theta = np.asarray(draws, dtype=float)
    x = posterior.to_x(theta)
    if x.ndim != 2 or x.shape[0] <= x.shape[1]:
        raise ParameterError(f"importance sampling needs more draws than parameters, got shape {x.shape}")
    mean = x.mean(axis=0)
    sd = x.std(axis=0, ddof=1)
    if np.any(sd <= 0):
        raise ParameterError("importance sampling needs draws that vary in every parameter")
    # the proposal lives in standardised coordinates (the SDs differ by orders of magnitude); draws piled on a
    # bound can still make the correlation matrix near-singular: floor its eigenvalues
    corr = np.corrcoef((x - mean) / sd, rowvar=False) * inflate**2
    w_eig, v_eig = np.linalg.eigh(0.5 * (corr + corr.T))
    corr = (v_eig * np.maximum(w_eig, 1e-6 * w_eig.max())) @ v_eig.T
    q = stats.multivariate_t(loc=np.zeros(x.shape[1]), shape=corr, df=df, seed=rng)
    zs = np.atleast_2d(q.rvs(size=n))
    xs = mean + zs * sd
    log_q = q.logpdf(zs) - np.sum(np.log(sd))
    log_p = np.concatenate([posterior.log_prob(xs[i : i + batch]) for i in range(0, n, batch)])
    # Z = int L p(theta) d theta = int L p(theta(x)) prod(scale) dx: the weights of draws x ~ q carry the Jacobian
    log_w = log_p - log_q + np.sum(np.log(posterior.scale))
    finite = np.isfinite(log_w)
    if not finite.any():  # every draw outside the support or the likelihood's domain: no estimate
        return Evidence(float("-inf"), float("inf"), "importance", 0.0, n)
    lw = np.where(finite, log_w, -np.inf)
    log_z = special.logsumexp(lw) - np.log(n)
    w = np.exp(lw - lw.max())
    rel_ess = float(w.sum() ** 2 / np.sum(w**2) / n)
    # delta method: var(Z_hat)/Z^2 = var(w)/(n mean(w)^2)
    err = float(np.sqrt(np.var(w) / (n * np.mean(w) ** 2)))
    return Evidence(float(log_z), err, "importance", rel_ess, n)


def nested_log_evidence(
    posterior: Posterior,
    rng: np.random.Generator,
    nlive: int = 500,
    dlogz: float = 0.1,
    maxcall: int | None = 3_000_000,
) -> Evidence:
    """dynesty nested sampling over the model file's prior (the reference estimator)."""
    import dynesty

    assert posterior.prior is not None
    prior = posterior.prior
    lik = posterior.likelihood

    def loglike(theta: NDArray[np.float64]) -> float:
        return float(lik(theta))

    def transform(u: NDArray[np.float64]) -> NDArray[np.float64]:
        return prior.ppf(u)

    sampler = dynesty.NestedSampler(
        loglike, transform, posterior.ndim, nlive=nlive, sample="rslice", bound="multi", rstate=rng
    )
    sampler.run_nested(dlogz=dlogz, maxcall=maxcall, print_progress=False)
    res = sampler.results
    return Evidence(
        float(res.logz[-1]), float(res.logzerr[-1]), "nested", float(res.information[-1]), int(np.sum(res.ncall))
    )
