"""Prior predictive FRF bands: what the model file's priors say the data could look like, before any data.

A check on the priors, not on the data: if the recorded FRFs fall outside the
prior predictive band at many lines, the prior (or the model) excludes what
was measured and no posterior from it can be trusted; if the band is so wide
that it says nothing, the prior is uninformative (which is the intent of the
default +-30 % box). Bands are of the FRF modulus (of the data's kind), per output and line.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.bayes.likelihood import match_outputs
from bayespelvis.bayes.priors import model_prior
from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import KIND_POWER, FRFData
from bayespelvis.frf.noise import eq8_noise
from bayespelvis.frf.synthesis import frf
from bayespelvis.model.assembly import PelvisModel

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
    model: PelvisModel,
    data: FRFData,
    rng: np.random.Generator,
    n_draws: int = 500,
    names: Sequence[str] | None = None,
    levels: ArrayLike = (0.0015, 0.025, 0.5, 0.975, 0.9985),
    compare: bool = True,
) -> PriorPredictive:
    """Draw parameters from the model file's prior and FRFs (with the data's Eq. 8 noise) on the data's grid.

    Parameters
    ----------
    model : PelvisModel
    data : FRFData
        Gives the frequency lines, the outputs, the noise amplitude ``g`` (none: no noise added) and, with
        ``compare``, the observed FRFs placed in the bands.
    rng : numpy.random.Generator
    n_draws : int
        Prior draws (>= 20).
    names : sequence of str, optional
        Parameters drawn from their prior (default all 20); the others stay at their nominal values.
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
    if data.kind not in KIND_POWER:
        raise DataError(f"data FRF kind {data.kind!r} is not one of {sorted(KIND_POWER)}")
    names = tuple(model.parameters.names if names is None else names)
    prior = model_prior(model, names)
    theta = np.tile(model.parameters.nominal, (n_draws, 1))
    theta[:, model.parameters.indices(names)] = prior.sample(rng, n_draws)
    rows = match_outputs(model, data, require_all=False)
    h = frf(model, theta, data.omega)[:, rows, :] * (1j * data.omega) ** KIND_POWER[data.kind]
    if data.noise_g is not None:
        h = h + eq8_noise(h.shape, data.noise_g, rng)
    bands = np.quantile(np.abs(h), lv, axis=0)
    inside = float("nan")
    observed = None
    if compare:
        observed = data.H
        mod = np.abs(data.H)
        inside = float(np.mean((mod >= bands[0]) & (mod <= bands[-1])))
    return PriorPredictive(data.frequency_hz.copy(), tuple(data.labels), lv, bands, n_draws, observed, inside)
