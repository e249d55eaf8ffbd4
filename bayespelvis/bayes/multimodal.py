"""Multimodal posteriors: locate the basins of the cost, sample each, weigh them, sweep the noise level.

The Eq. 6 cost of the pelvis model has local minima (the paper's Fig. 12;
``bayespelvis.update`` finds them by multistart). Whether they carry
posterior mass depends on the noise: the log-likelihood gap between a basin
and the global one scales as ``1/g^2``, while the basin widths scale as ``g``.

* :func:`locate_basins` -- local MAP searches from given starts, end points
  clustered (same basin when within ``tol`` standard deviations of each other);
* :func:`weigh_basins` -- each basin's evidence by the Laplace approximation
  at its mode (with the half-Gaussian correction at a bound) and, as a check,
  by importance sampling from a Student-t fitted to the basin's MCMC draws,
  normalised to posterior weights. The Laplace evidence agreed with dynesty's
  nested sampling within 0.3 nats on cases 1 and 7 at 30 times the paper's
  noise (``analysis/bayes_evidence.py``); importance sampling recovers known
  mixture weights (tests) but fell 1-2 nats short of nested sampling there,
  when its proposal was fitted to short chains;
* :func:`noise_sweep` -- the same data realisation with its noise scaled by
  each factor; basins re-located from the previous level's optima, sampled and
  weighed; each basin's draws pushed through the fixed-point solver give the
  damping-ratio spread that the multimodality induces.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from bayespelvis.bayes.evidence import Evidence, importance_log_evidence, laplace_log_evidence
from bayespelvis.bayes.modal_posterior import ModalPosterior, modal_posterior
from bayespelvis.bayes.posterior import MapResult, Posterior, find_map
from bayespelvis.bayes.sampler import SamplerSettings, SamplingResult, sample_posterior
from bayespelvis.errors import ParameterError
from bayespelvis.frf.data import FRFData

__all__ = ["Basin", "BasinWeights", "SweepLevel", "locate_basins", "noise_sweep", "weigh_basins"]


@dataclass(frozen=True)
class Basin:
    """A local maximum of the posterior (minimum of the cost) and how often the starts reached it."""

    map: MapResult
    hits: int

    @property
    def log_prob(self) -> float:
        """Log posterior at the basin's mode."""
        return self.map.log_prob


def locate_basins(posterior: Posterior, starts: ArrayLike, tol: float = 5.0, max_nfev: int = 300) -> list[Basin]:
    """Local MAP searches from each start (SI, (n_starts, n)), clustered into distinct basins, best first.

    Two end points are one basin when they differ by less than ``tol`` Laplace
    standard deviations in every parameter.
    """
    st = np.atleast_2d(np.asarray(starts, dtype=float))
    basins: list[Basin] = []
    for s in st:
        try:
            r = find_map(posterior, s, max_nfev=max_nfev)
        except ParameterError:
            continue  # a start outside the prior
        for i, b in enumerate(basins):
            if np.all(np.abs(r.x - b.map.x) <= tol * np.maximum(b.map.sd, r.sd)):
                if r.log_prob > b.map.log_prob:
                    basins[i] = Basin(r, b.hits + 1)
                else:
                    basins[i] = Basin(b.map, b.hits + 1)
                break
        else:
            basins.append(Basin(r, 1))
    return sorted(basins, key=lambda b: -b.log_prob)


@dataclass(frozen=True)
class BasinWeights:
    """Posterior weights of the basins.

    Attributes
    ----------
    basins : tuple of Basin
    runs : tuple of SamplingResult
        MCMC of each basin (started at its mode).
    evidence : tuple of Evidence
        Each basin's evidence (Laplace).
    importance : tuple of Evidence
        Each basin's evidence by importance sampling (a check).
    weights : (n_basins,) ndarray
        ``Z_k / sum Z`` with the Laplace evidences.
    weights_importance : (n_basins,) ndarray
        The same with the importance-sampling evidences.
    stayed : (n_basins,) ndarray of bool
        Whether the basin's chains stayed in it (did not fall into a better basin).
    """

    basins: tuple[Basin, ...]
    runs: tuple[SamplingResult, ...]
    evidence: tuple[Evidence, ...]
    importance: tuple[Evidence, ...]
    weights: NDArray[np.float64]
    weights_importance: NDArray[np.float64]
    stayed: NDArray[np.bool_]


def weigh_basins(
    posterior: Posterior,
    basins: Sequence[Basin],
    rng: np.random.Generator,
    settings: SamplerSettings | None = None,
    n_importance: int = 20000,
) -> BasinWeights:
    """Sample each basin from its mode and weigh the basins by their evidences."""
    if not basins:
        raise ParameterError("no basins to weigh")
    settings = (
        settings
        if settings is not None
        else SamplerSettings(n_walkers=48, n_ensembles=2, chunk=250, min_steps=500, max_steps=3000)
    )
    runs, evidence, importance, stayed = [], [], [], []
    for k, b in enumerate(basins):
        run = sample_posterior(posterior, b.map, replace(settings, seed=settings.seed + k))
        flat = run.flat()
        pick = rng.choice(flat.shape[0], min(5000, flat.shape[0]), replace=False)
        importance.append(importance_log_evidence(posterior, flat[pick], rng, n=n_importance))
        ev = laplace_log_evidence(posterior, b.map)
        # the chains left the basin if their best draw beats the basin's mode by more than the Laplace scale
        stayed.append(bool(np.max(run.log_prob) <= b.map.log_prob + 2.0 * posterior.ndim))
        runs.append(run)
        evidence.append(ev)

    def normalise(values: list[Evidence]) -> NDArray[np.float64]:
        log_z = np.array([e.log_z for e in values])
        return np.asarray(np.exp(log_z - special.logsumexp(log_z)))

    return BasinWeights(
        tuple(basins),
        tuple(runs),
        tuple(evidence),
        tuple(importance),
        normalise(evidence),
        normalise(importance),
        np.array(stayed),
    )


@dataclass(frozen=True)
class SweepLevel:
    """One noise level of the sweep."""

    factor: float
    g: float
    weights: BasinWeights
    modal: tuple[ModalPosterior, ...]


def noise_sweep(
    make_posterior: object,
    data: FRFData,
    truth: ArrayLike,
    starts: ArrayLike,
    factors: Sequence[float],
    rng: np.random.Generator,
    settings: SamplerSettings | None = None,
    modal_draws: int = 200,
    basin_tol: float = 5.0,
) -> list[SweepLevel]:
    """Weigh the basins at increasing noise (module docstring).

    Parameters
    ----------
    make_posterior : callable
        ``make_posterior(data) -> Posterior`` (fixes version, noise model and prior).
    data : FRFData
        Noisy data at factor 1 (with ``noise_g``); ``truth`` is its noise-free parameter vector.
    truth : (n_param,) array_like
        Full true parameter vector (for the noise-free FRFs and as the modal reference).
    starts : (n_starts, n_free) array_like
        Starts that reach the basins (e.g. the updating multistart optima).
    factors : sequence of float
        Noise multipliers (1 = the paper's 5e-6).
    settings : SamplerSettings, optional
    modal_draws : int
        Draws of each basin through the fixed-point solver.
    basin_tol : float
        Clustering tolerance of :func:`locate_basins`, in Laplace SDs.

    Each level searches from the given ``starts`` and from the previous level's
    optima, so that a basin is not lost because one level merged it.
    """
    if data.noise_g is None:
        raise ParameterError("the sweep needs data with a known noise amplitude g")
    post0: Posterior = make_posterior(data)  # type: ignore[operator]
    clean = post0.likelihood.predict(np.asarray(truth)[post0.likelihood.model.parameters.indices(post0.names)])
    noise = data.H - clean
    levels = []
    st = np.atleast_2d(np.asarray(starts, dtype=float))
    for f in factors:
        scaled = replace(data, H=clean + f * noise, noise_g=f * data.noise_g)
        post: Posterior = make_posterior(scaled)  # type: ignore[operator]
        basins = locate_basins(post, st, tol=basin_tol)
        weights = weigh_basins(post, basins, rng, settings)
        modal = tuple(
            modal_posterior(
                post.likelihood.model,
                post.likelihood.full(run.flat()),
                truth,
                n_draws=min(modal_draws, run.flat().shape[0]),
                rng=rng,
            )
            for run in weights.runs
        )
        levels.append(SweepLevel(float(f), float(f * data.noise_g), weights, modal))
        # the next level starts from these optima and from the original starts
        st = np.concatenate([np.array([b.map.theta for b in basins]), np.atleast_2d(np.asarray(starts, dtype=float))])
    return levels
