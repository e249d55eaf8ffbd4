"""Checks of a posterior against a known truth and against the data.

* :func:`coverage` -- where the truth falls in the posterior: z-scores, the
  truth's quantile in each marginal (central-interval coverage; quantiles also
  work for ``f_k, f_c`` piled at their lower bound 0), and the squared
  Mahalanobis distance under the posterior covariance with its chi-square
  p-value (d degrees of freedom).
* :func:`predictive_check` -- the posterior-predictive p-value of the
  discrepancy ``T(D, theta) = sum |D - H(theta)|^2 / (g^2/2)``: for each draw,
  replicated data ``D_rep = H(theta) + Eq. 8 noise`` give ``T(D_rep, theta)``;
  ``p = P(T_rep >= T_obs)``. Under the right model ``T_obs`` is a typical
  value of ``T_rep`` (mean ``2N``, SD ``sqrt(8N)`` for Eq. 8 noise); a model
  that leaves physics out (version A on frequency-dependent data) gives
  ``T_obs`` many SDs above and ``p`` ~ 0, flagged below ``alpha``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.noise import eq8_noise

__all__ = ["Coverage", "coverage", "PredictiveCheck", "predictive_check"]


@dataclass(frozen=True)
class Coverage:
    """Position of the truth in a posterior.

    Attributes
    ----------
    names : tuple of str
    z : (n,) ndarray
        ``(truth - mean) / sd``.
    quantile : (n,) ndarray
        Fraction of draws below the truth (ties at a bound split evenly).
    outside95 : (n,) ndarray of bool
        Truth outside the central 95 % interval (quantile < 0.025 or > 0.975).
    mahalanobis2 : float
        ``(truth - mean)^T Sigma^-1 (truth - mean)`` with the posterior covariance.
    p_value : float
        ``P(chi2_d >= mahalanobis2)``.
    """

    names: tuple[str, ...]
    z: NDArray[np.float64]
    quantile: NDArray[np.float64]
    outside95: NDArray[np.bool_]
    mahalanobis2: float
    p_value: float

    def within(self, level: float = 0.999) -> bool:
        """Whether the Mahalanobis distance lies inside the ``level`` quantile of chi-square."""
        return bool(self.mahalanobis2 <= stats.chi2.ppf(level, len(self.names)))


def coverage(draws: ArrayLike, truth: ArrayLike, names: tuple[str, ...]) -> Coverage:
    """Where the truth (n,) falls among posterior draws (n_draws, n)."""
    x = np.asarray(draws, dtype=float)
    t = np.asarray(truth, dtype=float)
    if x.ndim != 2 or t.shape != (x.shape[1],) or len(names) != t.size:
        raise ParameterError(f"draws {x.shape}, truth {t.shape} and {len(names)} names do not match")
    mean = x.mean(axis=0)
    cov = np.cov(x, rowvar=False)
    sd = np.sqrt(np.diag(cov))
    below = np.mean(x < t, axis=0) + 0.5 * np.mean(x == t, axis=0)
    d = t - mean
    m2 = float(d @ np.linalg.solve(cov, d))
    return Coverage(
        names=names,
        z=d / sd,
        quantile=below,
        outside95=(below < 0.025) | (below > 0.975),
        mahalanobis2=m2,
        p_value=float(stats.chi2.sf(m2, t.size)),
    )


@dataclass(frozen=True)
class PredictiveCheck:
    """Posterior-predictive check of the residual discrepancy.

    Attributes
    ----------
    t_observed, t_replicated : (n_draws,) ndarray
        ``T(D, theta)`` and ``T(D_rep, theta)`` per draw.
    p_value : float
        ``P(T_rep >= T_obs)``.
    chi2_per_dof : float
        Median of ``T_obs / 2N``: about 1 for a model that fits to the noise.
    excess_sd : float
        ``(median T_obs - 2N) / sqrt(8N)``: how many noise SDs the misfit is above the noise.
    alpha : float
    flagged : bool
        ``p_value < alpha``: the model does not explain the data.
    """

    t_observed: NDArray[np.float64]
    t_replicated: NDArray[np.float64]
    p_value: float
    chi2_per_dof: float
    excess_sd: float
    alpha: float
    flagged: bool


def predictive_check(
    likelihood: FRFLikelihood,
    draws: ArrayLike,
    rng: np.random.Generator,
    n_draws: int = 200,
    alpha: float = 0.001,
) -> PredictiveCheck:
    """Posterior-predictive p-value of ``T = sum |D - H(theta)|^2 / (g^2/2)`` (module docstring).

    Parameters
    ----------
    likelihood : FRFLikelihood
        With a known noise amplitude ``g``.
    draws : (n, n_free) array_like
        Posterior draws of the likelihood's free parameters (SI).
    rng : numpy.random.Generator
    n_draws : int
        Random subset of the draws used.
    alpha : float
        Flag threshold of the p-value.
    """
    if likelihood.g is None:
        raise DataError("the predictive check needs a known noise amplitude g")
    x = np.atleast_2d(np.asarray(draws, dtype=float))
    pick = rng.choice(x.shape[0], size=min(n_draws, x.shape[0]), replace=False)
    h = likelihood.predict(x[pick])
    var = likelihood.g**2 / 2
    t_obs = np.sum(np.abs(likelihood.observed - h) ** 2, axis=(-2, -1)) / var
    noise = eq8_noise(h.shape, likelihood.g, rng)
    t_rep = np.sum(np.abs(noise) ** 2, axis=(-2, -1)) / var
    n_complex = likelihood.observed.size
    p = float(np.mean(t_rep >= t_obs))
    med = float(np.median(t_obs))
    return PredictiveCheck(
        t_observed=t_obs,
        t_replicated=t_rep,
        p_value=p,
        chi2_per_dof=med / (2 * n_complex),
        excess_sd=(med - 2 * n_complex) / np.sqrt(8 * n_complex),
        alpha=alpha,
        flagged=p < alpha,
    )
