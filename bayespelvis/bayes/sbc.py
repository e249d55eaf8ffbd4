"""Simulation-based calibration (Talts et al. 2018) of the version-B posterior.

Each replication draws a truth from the prior, simulates the data from the
likelihood's own generative model (complex Gaussian noise with per-component
variance ``g^2/2``, ``g = 5e-6 max|H|`` over the 0.05 Hz recording, of which the
grid's lines are a subset; ``noise="eq8"`` uses the paper's Eq. 8 noise
instead, a robustness variant), samples the posterior with emcee from the
MAP found from the updating optimum of the data (the sampler knows only the
model file, as a user's run: :func:`bayespelvis.bayes.workflow.posterior_start`)
until the run's own convergence rule is met (``max_steps`` bounds it), picks
``n_ranks`` draws at random among the kept ones, and records the rank of the
truth among them. If the computed posteriors are right, each parameter's
ranks are uniform on ``0..n_ranks``.

Test: per parameter, a chi-square test of the ranks in ``bins`` equal bins;
the parameters pass together if the smallest p-value times the number of
parameters (Bonferroni) exceeds ``alpha`` (0.01).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from bayespelvis.bayes.priors import model_prior
from bayespelvis.bayes.sampler import SamplerSettings, sample_posterior
from bayespelvis.bayes.workflow import posterior_start
from bayespelvis.errors import ParameterError
from bayespelvis.frf.data import recording_grid, simulate
from bayespelvis.frf.noise import eq8_noise, noise_scale
from bayespelvis.frf.synthesis import frf
from bayespelvis.model.assembly import default_model
from bayespelvis.model.spec import ModelSpec, load_model

__all__ = ["SBCResult", "rank_uniformity", "sbc"]

#: Sampler settings of one replication: the default convergence rule, at most ``max_steps``.
SBC_SETTINGS = SamplerSettings(n_walkers=48, n_ensembles=2, chunk=400, min_steps=800, max_steps=12000)


@dataclass(frozen=True)
class SBCResult:
    """Ranks of the truths among posterior draws.

    Attributes
    ----------
    names : tuple of str
    ranks : (n_replications, n) ndarray of int, in ``0..n_ranks``
    truths : (n_replications, n) ndarray
    max_rhat : (n_replications,) ndarray
    min_ess : (n_replications,) ndarray
    converged : (n_replications,) ndarray of bool
        Whether each replication met the run's convergence rule within ``max_steps``.
    n_ranks : int
    p_values : (n,) ndarray
        Chi-square uniformity p-value per parameter.
    bins : int
    """

    names: tuple[str, ...]
    ranks: NDArray[np.int_]
    truths: NDArray[np.float64]
    max_rhat: NDArray[np.float64]
    min_ess: NDArray[np.float64]
    converged: NDArray[np.bool_]
    n_ranks: int
    p_values: NDArray[np.float64]
    bins: int

    def passes(self, alpha: float = 0.01) -> bool:
        """Bonferroni-corrected: ``min p * n_parameters > alpha``."""
        return bool(np.min(self.p_values) * len(self.names) > alpha)


def rank_uniformity(ranks: NDArray[np.int_], n_ranks: int, bins: int) -> NDArray[np.float64]:
    """Chi-square p-value of each column of ranks (in ``0..n_ranks``) being uniform, ``bins`` equal bins."""
    if (n_ranks + 1) % bins:
        raise ParameterError(f"n_ranks + 1 = {n_ranks + 1} must be a multiple of bins = {bins}")
    counts = np.stack([np.bincount(r * bins // (n_ranks + 1), minlength=bins) for r in ranks.T])
    return np.asarray(stats.chisquare(counts, axis=1).pvalue)


def _replication(
    args: tuple[int, int, str, str, int, ModelSpec],
) -> tuple[NDArray[np.int_], NDArray[np.float64], float, float, bool]:
    seed, n_ranks, grid, noise, steps, spec = args
    from bayespelvis.model.assembly import build_model

    model = build_model(spec)  # the spec read once by sbc(): a file edited during the run changes nothing
    rng = np.random.default_rng(seed)
    prior = model_prior(model)
    truth = prior.sample(rng, 1)[0]
    clean = simulate(model, truth, grid)
    g = noise_scale(frf(model, truth, recording_grid(model).omega))  # the recording's g (0.05 Hz lines to f_max)
    if noise == "gaussian":
        e = (rng.standard_normal(clean.H.shape) + 1j * rng.standard_normal(clean.H.shape)) * (g / np.sqrt(2))
    else:
        e = eq8_noise(clean.H.shape, g, rng)
    data = replace(clean, H=clean.H + e, noise_g=g)
    sampler_seed = int(rng.integers(2**31))
    post, start = posterior_start(model, data, model.parameters.names, seed=sampler_seed)
    settings = replace(SBC_SETTINGS, seed=sampler_seed, max_steps=steps)
    res = sample_posterior(post, start, settings)
    flat = res.flat()
    if flat.shape[0] < n_ranks:
        raise ParameterError(f"only {flat.shape[0]} kept draws for {n_ranks} ranks; raise steps")
    # a random subset of the kept draws (thinned by tau/4, over 80 walkers): close to independent draws
    ranks = np.sum(flat[rng.choice(flat.shape[0], size=n_ranks, replace=False)] < truth, axis=0)
    d = res.diagnostics
    return ranks.astype(int), truth, d.max_rhat_between, min(d.min_ess_bulk, d.min_ess_tail), bool(res.converged)


def sbc(
    n_replications: int = 100,
    seed: int = 0,
    n_ranks: int = 99,
    bins: int = 10,
    grid: str = "updating",
    noise: str = "gaussian",
    steps: int = 12000,
    n_workers: int = 1,
    model_path: str | None = None,
) -> SBCResult:
    """Run SBC (module docstring); replications in ``n_workers`` processes."""
    if noise not in ("gaussian", "eq8"):
        raise ParameterError(f"noise {noise!r} must be 'gaussian' or 'eq8'")
    if n_replications < 1:
        raise ParameterError(f"n_replications must be >= 1, got {n_replications}")
    spec = default_model().spec if model_path is None else load_model(model_path)
    if spec.noise_kind != "receptance":
        raise ParameterError(f"SBC simulates Eq. 8 noise in the receptances; {model_path} declares {spec.noise_kind!r}")
    seeds = [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(n_replications)]
    jobs = [(s, n_ranks, grid, noise, steps, spec) for s in seeds]
    if n_workers > 1:
        with ProcessPoolExecutor(max_workers=n_workers) as pool:
            out = list(pool.map(_replication, jobs))
    else:
        out = [_replication(j) for j in jobs]
    ranks = np.array([o[0] for o in out])
    return SBCResult(
        names=tuple(p.name for p in spec.parameters),
        ranks=ranks,
        truths=np.array([o[1] for o in out]),
        max_rhat=np.array([o[2] for o in out]),
        min_ess=np.array([o[3] for o in out]),
        converged=np.array([o[4] for o in out]),
        n_ranks=n_ranks,
        p_values=rank_uniformity(ranks, n_ranks, bins),
        bins=bins,
    )
