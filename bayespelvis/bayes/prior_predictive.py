"""Prior predictive FRF bands: what the model file's priors say the data could look like, before any data.

A check on the priors, not on the data: if the recorded FRFs fall outside the
prior predictive band at many lines, the prior (or the model) excludes what
was measured and no posterior from it can be trusted; if the band is so wide
that it says nothing, the prior is uninformative (which is the intent of the
default +-30 % box). Bands are of the receptance modulus (the likelihood's data), per output and line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.priors import model_prior
from bayespelvis.errors import ParameterError

__all__ = ["PriorPredictive", "prior_predictive"]


@dataclass(frozen=True)
class PriorPredictive:
    """Quantile bands of ``|H|`` under the prior, and where the data fall in them.

    Attributes
    ----------
    frequency_hz : (n_freq,) ndarray, Hz
    outputs : tuple of str
    levels : (n_level,) ndarray
        Probabilities of the quantiles in ``bands``.
    bands : (n_level, n_out, n_freq) ndarray, m/N
        Quantiles of ``|H + noise|`` over the prior draws.
    n_draws : int
    observed : (n_out, n_freq) complex ndarray or None
        The data, when given.
    inside : float
        Fraction of the data's (output, line) points inside the outermost band (NaN without data).
    """

    frequency_hz: NDArray[np.float64]
    outputs: tuple[str, ...]
    levels: NDArray[np.float64]
    bands: NDArray[np.float64]
    n_draws: int
    observed: NDArray[np.complex128] | None
    inside: float


def prior_predictive(
    likelihood: FRFLikelihood,
    rng: np.random.Generator,
    n_draws: int = 500,
    levels: ArrayLike = (0.0015, 0.025, 0.5, 0.975, 0.9985),
    compare: bool = True,
) -> PriorPredictive:
    """Draw the free parameters from the model file's prior and FRFs (with Eq. 8 noise) on the data's grid.

    Parameters
    ----------
    likelihood : FRFLikelihood
        Gives the model, the free parameters (the others stay at its fixed values), the data's lines and
        outputs, the noise amplitude ``g`` (none: no noise added) and the observed receptances.
    rng : numpy.random.Generator
    n_draws : int
        Prior draws (>= 20).
    levels : array_like
        Quantile probabilities, increasing in (0, 1); the outermost pair defines ``inside``.
    compare : bool
        Place the data in the bands.

    Returns
    -------
    PriorPredictive
    """
    if n_draws < 20:
        raise ParameterError(f"n_draws {n_draws}: need at least 20 prior draws for quantile bands")
    lv = np.asarray(levels, dtype=float)
    if lv.ndim != 1 or lv.size < 2 or np.any(np.diff(lv) <= 0) or lv[0] <= 0 or lv[-1] >= 1:
        raise ParameterError(f"levels {lv.tolist()}: need >= 2 increasing probabilities in (0, 1)")
    prior = model_prior(likelihood.model, likelihood.free)
    h = likelihood.predict(prior.sample(rng, n_draws))
    if likelihood.g is not None:
        h = h + likelihood.draw_noise(h.shape, rng)
    bands = np.quantile(np.abs(h), lv, axis=0)
    inside = float("nan")
    observed = None
    if compare:
        observed = likelihood.observed
        mod = np.abs(observed)
        inside = float(np.mean((mod >= bands[0]) & (mod <= bands[-1])))
    data = likelihood.data
    return PriorPredictive(data.frequency_hz.copy(), tuple(data.labels), lv, bands, n_draws, observed, inside)
