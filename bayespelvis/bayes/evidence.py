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
  used to validate the other two (``analysis/bayes_evidence.py``);
* :func:`nested_log_evidence_box` -- nested sampling over the prior
  restricted to a box of ``+-half_width`` Laplace SDs about the MAP (within
  the support), the box's prior mass added back: nothing assumed Gaussian
  inside the box, and affordable however narrow the posterior is against the
  prior; the posterior mass near the box's faces says whether the box held
  the posterior (else it is widened).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special, stats

from bayespelvis.bayes.posterior import MapResult, Posterior
from bayespelvis.errors import ParameterError

__all__ = [
    "Evidence",
    "importance_log_evidence",
    "laplace_log_evidence",
    "nested_log_evidence",
    "nested_log_evidence_box",
]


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
    edge_mass : float
        :func:`nested_log_evidence_box`: the posterior mass within one Laplace
        SD of the box's faces inside the support; ``inf`` when the run ended at
        its call budget (not converged); NaN for the others.
    half_width : float
        :func:`nested_log_evidence_box`: the box's half-width, Laplace SDs (NaN
        for the others).
    """

    log_z: float
    log_z_err: float
    method: str
    diagnostic: float
    n_evaluations: int
    edge_mass: float = float("nan")
    half_width: float = float("nan")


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


#: Posterior mass within one Laplace SD of the box's faces above which :func:`nested_log_evidence_box` widens it
#: (the mass outside, the error of ``log Z`` in nats, is smaller; against 0.05-0.5 nats of statistical error).
EDGE_MASS_LIMIT = 0.01


def nested_log_evidence_box(
    posterior: Posterior,
    map_result: MapResult,
    rng: np.random.Generator,
    half_width: float = 8.0,
    nlive: int = 100,
    dlogz: float = 0.5,
    widenings: int = 1,
    maxcall: int = 2_000_000,
) -> Evidence:
    """Nested sampling (dynesty) of the prior restricted to a box about the MAP, the box's prior mass added back.

    The box is ``theta_MAP +- w sd`` per parameter (``sd`` the Laplace SD), cut to the prior's support. With
    ``P`` its prior mass (the product over the parameters of the prior's distribution function's rise across
    it), ``Z = P Z_box``, and nested sampling with the prior restricted to the box (its quantile function over
    ``[F(a), F(b)]``) gives ``Z_box``. The integrand is the exact likelihood: unlike the Laplace and importance
    estimates nothing is assumed Gaussian inside the box, and a bound of the prior is a face of the box. The
    likelihood mass outside the box is the error: when the nested samples put more than ``EDGE_MASS_LIMIT`` of
    the posterior within one SD of a face that is not a bound of the prior, the box is doubled (at most
    ``widenings`` times) and the run made again.

    Parameters
    ----------
    posterior : Posterior
    map_result : MapResult
        The MAP and its Laplace covariance (scaled coordinates).
    rng : numpy.random.Generator
    half_width : float
        Half-width ``w`` of the box, Laplace SDs.
    nlive : int
        Live points (multi-ellipsoid bounds, random slices within them). The statistical error of ``log Z`` is
        about ``sqrt(H / nlive)``: 0.55 nats for 20 parameters (H ~ 30) and 100 live points.
    dlogz : float
        dynesty's stopping criterion on the evidence left, nats.
    widenings : int
        Doublings of the box allowed.
    maxcall : int
        Budget of likelihood evaluations of each run.

    Returns
    -------
    Evidence
        ``method="nested (box)"``; ``diagnostic`` the information H (nats) of the last run, ``edge_mass`` and
        ``half_width`` its own, ``n_evaluations`` those of every run.
    """
    import dynesty

    if not (np.isfinite(half_width) and half_width > 1.0):
        raise ParameterError(f"half_width must be a number > 1 (Laplace SDs), got {half_width}")
    if not (isinstance(widenings, int) and widenings >= 0):
        raise ParameterError(f"widenings must be an integer >= 0, got {widenings!r}")
    assert posterior.prior is not None
    prior, lik = posterior.prior, posterior.likelihood
    centre, sd = map_result.theta, map_result.sd * posterior.scale
    calls = 0

    def loglike(theta: NDArray[np.float64]) -> float:
        return float(lik(theta))

    for attempt in range(widenings + 1):
        w = half_width * 2.0**attempt
        lo, hi = np.maximum(centre - w * sd, prior.lower), np.minimum(centre + w * sd, prior.upper)
        c_lo, c_hi = prior.cdf(lo), prior.cdf(hi)
        if not np.all(c_hi > c_lo):  # outside the support, or a prior's far tail where F rounds to 0 or 1
            raise ParameterError("the box about the MAP has no prior mass in double precision")

        def transform(u: NDArray[np.float64], c_lo: NDArray[np.float64] = c_lo, c_hi: NDArray[np.float64] = c_hi):
            return prior.ppf(c_lo + (c_hi - c_lo) * u)

        sampler = dynesty.NestedSampler(
            loglike, transform, posterior.ndim, nlive=nlive, bound="multi", sample="rslice", rstate=rng
        )
        sampler.run_nested(dlogz=dlogz, maxcall=maxcall, print_progress=False)
        res = sampler.results
        run_calls = int(np.sum(res.ncall))
        calls += run_calls
        edge = _edge_mass(res, lo, hi, sd, prior.lower, prior.upper)
        if run_calls >= maxcall:  # stopped by the budget, not by dlogz: the evidence left is unknown
            edge = float("inf")
            break
        if edge <= EDGE_MASS_LIMIT:
            break
    log_z = float(res.logz[-1] + np.sum(np.log(c_hi - c_lo)))
    return Evidence(
        log_z, float(res.logzerr[-1]), "nested (box)", float(res.information[-1]), calls, edge_mass=edge, half_width=w
    )


def _edge_mass(
    res: object,
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    sd: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
) -> float:
    """Posterior mass of dynesty's samples within one ``sd`` of a face of the box ``[lo, hi]`` that is not a bound
    of the support ``[lower, upper]``."""
    samples = np.asarray(res.samples)  # type: ignore[attr-defined]
    weights = np.exp(np.asarray(res.logwt) - res.logz[-1])  # type: ignore[attr-defined]
    near = ((samples - lo < sd) & (lo > lower)) | ((hi - samples < sd) & (hi < upper))
    return float(np.sum(weights[np.any(near, axis=1)]) / np.sum(weights))
