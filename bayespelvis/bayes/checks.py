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

__all__ = ["Coverage", "PredictiveCheck", "coverage", "outside_count_null", "predictive_check"]


@dataclass(frozen=True)
class Coverage:
    """Position of the truth in a posterior.

    Attributes
    ----------
    names : tuple of str
    z : (n,) ndarray
        ``(truth - mean) / sd``.
    quantile : (n,) ndarray
        Fraction of draws below the truth.
    outside95 : (n,) ndarray of bool
        Truth outside its 95 % interval: the central one (quantile < 0.025 or
        > 0.975), or, for a truth on a bound of the support (``f_k = f_c = 0``
        in case 1), the one-sided interval from that bound (quantile > 0.95
        for a lower bound).
    at_bound : (n,) ndarray of bool
        Truths on a bound of the support.
    mahalanobis2 : float
        ``(truth - mean)^T Sigma^-1 (truth - mean)`` with the posterior covariance.
    p_value : float
        ``P(chi2_d >= mahalanobis2)``.
    """

    names: tuple[str, ...]
    z: NDArray[np.float64]
    quantile: NDArray[np.float64]
    outside95: NDArray[np.bool_]
    at_bound: NDArray[np.bool_]
    mahalanobis2: float
    p_value: float

    def within(self, level: float = 0.999) -> bool:
        """Whether the Mahalanobis distance lies inside the ``level`` quantile of chi-square."""
        return bool(self.mahalanobis2 <= stats.chi2.ppf(level, len(self.names)))


def coverage(
    draws: ArrayLike,
    truth: ArrayLike,
    names: tuple[str, ...],
    lower: ArrayLike | None = None,
    upper: ArrayLike | None = None,
) -> Coverage:
    """Where the truth (n,) falls among posterior draws (n_draws, n).

    Parameters
    ----------
    draws : (n_draws, n) array_like
    truth : (n,) array_like
    names : tuple of str
    lower, upper : (n,) array_like, optional
        Support of the prior; a truth on a bound is judged by the one-sided interval.
    """
    x = np.asarray(draws, dtype=float)
    t = np.asarray(truth, dtype=float)
    if x.ndim != 2 or t.shape != (x.shape[1],) or len(names) != t.size:
        raise ParameterError(f"draws {x.shape}, truth {t.shape} and {len(names)} names do not match")
    mean = x.mean(axis=0)
    cov = np.cov(x, rowvar=False)
    sd = np.sqrt(np.diag(cov))
    below = np.mean(x < t, axis=0)
    lo = np.full(t.size, -np.inf) if lower is None else np.asarray(lower, dtype=float)
    hi = np.full(t.size, np.inf) if upper is None else np.asarray(upper, dtype=float)
    at_lo, at_hi = t <= lo, t >= hi
    outside = np.where(at_lo, below > 0.95, np.where(at_hi, below < 0.05, (below < 0.025) | (below > 0.975)))
    d = t - mean
    m2 = float(d @ np.linalg.solve(cov, d))
    return Coverage(
        names=names,
        z=d / sd,
        quantile=below,
        outside95=outside,
        at_bound=at_lo | at_hi,
        mahalanobis2=m2,
        p_value=float(stats.chi2.sf(m2, t.size)),
    )


def outside_count_null(
    draws: list[NDArray[np.float64]], rng: np.random.Generator, n_sim: int = 5000
) -> NDArray[np.int_]:
    """Null distribution of the number of truths outside their central 95 % intervals, over several posteriors.

    The marginal errors of one posterior are correlated (one data set informs
    all parameters), so the count over the parameters of a case is
    over-dispersed relative to a binomial. If the posteriors are calibrated,
    the truth is a draw from each posterior; drawing pseudo-truths from the
    draws themselves and counting their marginal quantiles outside
    ``[0.025, 0.975]`` gives the count's distribution with the correlations.

    Parameters
    ----------
    draws : list of (n_draws, n) ndarray
        One posterior per case.
    rng : numpy.random.Generator
    n_sim : int

    Returns
    -------
    (n_sim,) ndarray of int
        Simulated total counts.
    """
    total = np.zeros(n_sim, dtype=int)
    for x in draws:
        srt = np.sort(x, axis=0)
        pseudo = x[rng.integers(0, x.shape[0], n_sim)]
        q = np.stack([np.searchsorted(srt[:, j], pseudo[:, j]) for j in range(x.shape[1])], axis=1) / x.shape[0]
        total += np.sum((q < 0.025) | (q > 0.975), axis=1)
    return total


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
    var = likelihood.noise_amplitude**2 / 2  # type: ignore[operator]  # per line (g known above)
    t_obs = np.sum(np.abs(likelihood.observed - h) ** 2 / var, axis=(-2, -1))
    noise = likelihood.draw_noise(h.shape, rng)
    t_rep = np.sum(np.abs(noise) ** 2 / var, axis=(-2, -1))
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
