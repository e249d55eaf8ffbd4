"""One posterior study end to end: data -> MAP -> emcee -> DataTree (+ modal posterior) -> netCDF.

Used by ``bayespelvis sample``, ``bayespelvis study`` and the tests; the
numerical steps live in the modules it calls.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike, NDArray

from bayespelvis.bayes.checks import PredictiveCheck, predictive_check
from bayespelvis.bayes.likelihood import EQ6_IMAG_WEIGHT, FRFLikelihood
from bayespelvis.bayes.modal_posterior import ModalPosterior, modal_posterior
from bayespelvis.bayes.posterior import MapResult, Posterior, find_map
from bayespelvis.bayes.prior_predictive import PriorPredictive, prior_predictive
from bayespelvis.bayes.results import add_modal_posterior, to_datatree
from bayespelvis.bayes.sampler import SamplerSettings, SamplingResult, sample_posterior
from bayespelvis.errors import ModelError, ParameterError, first_line
from bayespelvis.frf.data import FRFData
from bayespelvis.io.netcdf import save_datatree
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.update.cost import version_label

__all__ = ["POINTWISE_LINES", "StudyResult", "posterior_start", "posterior_summary", "run_study"]


@dataclass(frozen=True)
class StudyResult:
    """Everything one study produced.

    Attributes
    ----------
    posterior : Posterior
    map : MapResult
    sampling : SamplingResult
    modal : ModalPosterior or None
    datatree : xarray.DataTree
    path : Path or None
        The netCDF file written.
    check : PredictiveCheck or None
        The posterior-predictive misfit check (when the noise amplitude is known);
        also stored in the DataTree's attributes (``ppc_*``) for the report.
    prior_check : PriorPredictive or None
        Prior predictive bands on the data's grid, with the data placed in them
        (``prior_predictive_inside`` in the attributes).
    """

    posterior: Posterior
    map: MapResult
    sampling: SamplingResult
    modal: ModalPosterior | None
    datatree: xr.DataTree
    path: Path | None
    check: PredictiveCheck | None = None
    prior_check: PriorPredictive | None = None


_START_LINES = 400  # the updating start needs no more lines than this; the MAP search then uses all
_START_SEARCHES = 16  # Latin-hypercube starts of the updating search before sampling (the updating default: 4)
_START_OPTIMA = 4  # distinct updating optima a MAP search starts from; the highest log posterior wins
#: Most lines whose pointwise log-likelihood a run stores unless asked (600 lines x 8000 draws: 38 MB).
POINTWISE_LINES = 600


def _into_prior(post: Posterior, theta: NDArray[np.float64], info: dict[str, Any]) -> NDArray[np.float64]:
    """Project an updating optimum into the prior box, and say so in ``info`` when it was outside.

    The least-squares optimum knows no prior: for a misspecified model
    (version A on frequency-dependent data) it sits far outside the +-30 %
    box (c_s at +300 %, as in the paper's Fig. 11). The posterior lives inside
    the box, so its MAP search starts from the nearest interior point, and the
    run records which parameters were clipped -- itself a sign of misfit.
    """
    assert post.prior is not None
    lo, hi = post.prior.lower, post.prior.upper
    inside = (theta >= lo) & (theta <= hi)
    if np.all(inside):
        return theta
    span = np.where(np.isfinite(hi - lo), hi - lo, np.abs(theta))
    clipped = np.clip(theta, lo + 1e-6 * span, hi - 1e-6 * span)
    info["start_outside_prior"] = "; ".join(
        f"{n}={v:.6g} not in [{a:.6g}, {b:.6g}]"
        for n, v, a, b, ok in zip(post.names, theta, lo, hi, inside, strict=True)
        if not ok
    )
    return clipped


def posterior_start(
    model: PelvisModel,
    data: FRFData,
    names: Sequence[str],
    start: ArrayLike | None = None,
    fixed: Mapping[str, float] | None = None,
    noise: str = "gaussian",
    seed: int | None = None,
    info: dict[str, Any] | None = None,
) -> tuple[Posterior, MapResult]:
    """The posterior of ``names`` for the data and its MAP, from the updating optimum of the data (or ``start``).

    Parameters
    ----------
    model : PelvisModel
    data : FRFData
    names : sequence of str
        Free parameters.
    start : (n_param,) array_like, optional
        Full vector to start the MAP search from; default the updating optimum
        (:func:`bayespelvis.update.search.fit`: no knowledge of the truth),
        projected into the prior when it lies outside. The parameters that are
        not free take their nominal values (or ``fixed``) whatever ``start`` says.
    fixed : mapping of str to float, optional
        Values (SI) of parameters that are not free, instead of their nominal.
    noise : str
        Noise model of the likelihood.
    seed : int, optional
        Seed of the updating search's Latin hypercube.
    info : dict, optional
        Provenance, updated in place (``start``, ``start_outside_prior``).
    """
    info = {} if info is None else info
    names = tuple(names)
    held = model.parameters.vector(fixed or {})
    if fixed and set(fixed) & set(names):
        raise ParameterError(f"fixed names free parameters: {sorted(set(fixed) & set(names))}")
    if start is None:
        candidates = _start_candidates(model, data, names, held, noise, seed, info)
        base = candidates[0].copy()
    else:
        base = model.parameters.check(start).copy()
        info.setdefault("start", "given")
        candidates = [base]
    other = np.setdiff1d(np.arange(base.size), model.parameters.indices(names))
    base[other] = held[other]  # parameters that are not free keep their nominal (or given) values
    post = Posterior(FRFLikelihood(model, data, names, fixed=base, noise=noise))
    free = model.parameters.indices(names)
    if start is not None:
        return post, find_map(post, base[free])
    return post, _best_map(post, [c[free] for c in candidates], info)


def _start_candidates(
    model: PelvisModel,
    data: FRFData,
    names: tuple[str, ...],
    held: NDArray[np.float64],
    noise: str,
    seed: int | None,
    info: dict[str, Any],
) -> list[NDArray[np.float64]]:
    """Full vectors the MAP searches start from: the best updating optima (best first).

    The global search weighs the data as the likelihood does; when the model file's Eq. 6 weights
    differ (the paper's files: the imaginary parts 10 x), the equation-error start and its refinements
    under those weights add their optima. On lightly damped data the two weightings end in different
    basins: case 1 of the coverage study (0.01 % damping), 16 starts under (1, 1) all ended 2658 nats
    of log posterior below the truth's basin, which the (1, 10) search reached from its first start.
    """
    from bayespelvis.errors import BayespelvisError
    from bayespelvis.update.search import fit

    lines = data.thinned(_START_LINES)
    weights = (1.0, EQ6_IMAG_WEIGHT) if noise == "eq6" else (1.0, 1.0)
    upd = fit(
        model, lines, names, n_starts=_START_SEARCHES, rng=np.random.default_rng(seed), fixed=held, weights=weights
    )
    info.setdefault("start", f"updating optimum (global search, cost {upd.cost:.4g}, {upd.n_local_fits} local fits)")
    candidates = [o.theta for o in upd.optima[:_START_OPTIMA]] or [upd.theta]
    file_weights = tuple(float(v) for v in model.spec.cost_weights)
    if file_weights != weights:
        try:
            other = fit(model, lines, names, n_starts=0, fixed=held, weights=file_weights)
        except BayespelvisError as exc:  # the first search stands
            info["start_file_weights_failed"] = first_line(exc)
        else:
            candidates += [o.theta for o in other.optima[:_START_OPTIMA]] or [other.theta]
            info["start"] += f"; and under the model file's weights {file_weights} ({other.n_local_fits} local fits)"
    return candidates


def _best_map(post: Posterior, starts: Sequence[NDArray[np.float64]], info: dict[str, Any]) -> MapResult:
    """The MAP search from each distinct updating optimum (projected into the prior); the highest log posterior.

    The optima are ranked by the updating cost, which on 56 lines of noisy data is not the posterior's ranking:
    in 11 of 100 SBC replications the best optimum by cost was another basin than the truth's (the log posterior
    at the truth 36-4352 above the sampled maximum, docs/bayes.md); the posterior itself decides.
    """
    best: MapResult | None = None
    rank = 0
    for k, theta in enumerate(starts):
        trial: dict[str, Any] = {}
        try:
            m = find_map(post, _into_prior(post, theta, trial))
        except (ParameterError, ModelError, FloatingPointError) as exc:
            if k == 0 and len(starts) == 1:
                raise
            info[f"start_{k + 1}_failed"] = first_line(exc)
            continue
        if not np.isfinite(m.log_prob):
            continue
        if best is None or m.log_prob > best.log_prob:
            best, rank = m, k
            info.pop("start_outside_prior", None)
            info.update(trial)
    if best is None:
        raise ParameterError("no MAP search from the updating optima found a finite log posterior")
    if len(starts) > 1:
        info["start"] = f"{info.get('start', 'updating optimum')}; MAP from optimum {rank + 1} of {len(starts)}"
    return best


def run_study(
    model: PelvisModel,
    data: FRFData,
    version: str | Sequence[str] | None = None,
    start: ArrayLike | None = None,
    fixed: Mapping[str, float] | None = None,
    settings: SamplerSettings | None = None,
    noise: str = "gaussian",
    checkpoint: str | Path | None = None,
    netcdf: str | Path | None = None,
    truth: ArrayLike | None = None,
    modal_draws: int = 1000,
    meta: dict[str, Any] | None = None,
    progress: bool = False,
    rng: np.random.Generator | None = None,
    pointwise: bool | None = None,
) -> StudyResult:
    """Sample the posterior of version A or B for FRF data and store the run.

    Parameters
    ----------
    model : PelvisModel
    data : FRFData
    version : str or sequence of str, optional
        A version of the model file (default: its default version; the paper's
        A: the 18 constant parameters, B: all 20) or a list of free parameter names.
    start : (n_param,) array_like, optional
        Full parameter vector to start the MAP search from. Default: the
        updating optimum of the data (:func:`bayespelvis.update.search.fit`,
        the equation-error global search with Latin-hypercube starts), which
        needs no knowledge of the truth. The parameters that are not free take
        their nominal values (or ``fixed``) whatever ``start`` says.
    fixed : mapping of str to float, optional
        Values (SI) of parameters that are not free, instead of their nominal.
    settings : SamplerSettings, optional
    noise : str
        Noise model of the likelihood (:data:`~bayespelvis.bayes.likelihood.NOISE_MODELS`).
    checkpoint, netcdf : path, optional
        HDF5 checkpoint (resumed when it exists) and netCDF output.
    truth : (n_param,) array_like, optional
        Full true parameter vector (synthetic data): stored, used as mode reference.
    modal_draws : int
        Posterior draws pushed through the fixed-point solver (0: none). A model the solver
        has no fixed point for (e.g. a beam with structural damping: its high modes are
        overdamped at the low modes' frequencies) takes its exact poles when it has them
        (:func:`~bayespelvis.bayes.modal_posterior.modal_posterior`), else gets a warning and a run without it.
    meta : dict, optional
        More provenance for the netCDF attributes.
    rng : numpy.random.Generator, optional
        For predictive draws and the modal subset (default: seeded from ``settings.seed``).
    pointwise : bool, optional
        Store the per-line log-likelihood (for PSIS-LOO); default: when the data
        have at most :data:`POINTWISE_LINES` lines (8000 draws x 11001 lines would be 700 MB).
    """
    settings = SamplerSettings() if settings is None else settings
    rng = (
        np.random.default_rng(np.random.SeedSequence(settings.seed).spawn(settings.n_ensembles + 1)[-1])
        if rng is None
        else rng
    )
    names = model.free_parameters(version)
    info: dict[str, Any] = {"version": version_label(model, version), **(meta or {})}
    post, mapres = posterior_start(model, data, names, start, fixed, noise, settings.seed, info)
    lik = post.likelihood
    sampling = sample_posterior(post, mapres, settings, path=checkpoint, progress=progress)
    truth_full: NDArray[np.float64] | None = None
    if truth is not None:
        truth_full = model.parameters.check(truth)
        info["truth"] = truth_full[model.parameters.indices(names)]
        info["truth_full"] = truth_full
    if pointwise is None:
        pointwise = lik.n_lines <= POINTWISE_LINES
    dt = to_datatree(sampling, post, rng, meta=info, pointwise=pointwise)
    modal = None
    if modal_draws > 0:
        reference = truth_full if truth_full is not None else lik.full(sampling.flat().mean(axis=0))
        modal = _modal(model, lik.full(sampling.flat()), reference, modal_draws, rng, dt)
        dt = dt if modal is None else add_modal_posterior(dt, modal)
    prior_check = prior_predictive(lik, rng, n_draws=300)
    dt.attrs["prior_predictive_inside"] = prior_check.inside
    check = None
    if lik.g is not None:
        check = predictive_check(lik, sampling.flat(), rng)
        dt.attrs.update(
            {
                "ppc_p_value": check.p_value,
                "ppc_chi2_per_dof": check.chi2_per_dof,
                "ppc_excess_sd": check.excess_sd,
                "ppc_alpha": check.alpha,
                "ppc_flagged": int(check.flagged),
            }
        )
    path = None
    if netcdf is not None:
        path = save_datatree(dt, netcdf)
    return StudyResult(post, mapres, sampling, modal, dt, path, check, prior_check)


def _modal(
    model: PelvisModel,
    thetas: NDArray[np.float64],
    reference: NDArray[np.float64],
    n_draws: int,
    rng: np.random.Generator,
    dt: xr.DataTree,
) -> ModalPosterior | None:
    """The modal posterior; None, with a warning and the reason in ``dt.attrs``, when the fixed point fails on a
    model without exact poles (a polynomial model takes its exact poles then, :func:`modal_posterior`)."""
    try:
        return modal_posterior(model, thetas, reference, n_draws=min(n_draws, thetas.shape[0]), rng=rng)
    except ModelError as exc:  # the fixed point (Eqs. 9-15) has no solution for this model: keep the run
        warnings.warn(
            f"modal posterior left out: the modal solvers fail on model {model.spec.name!r} "
            f"({first_line(exc)}); the run is written without it",
            UserWarning,
            stacklevel=3,
        )
        dt.attrs["modal_posterior_skipped"] = first_line(exc)
        return None


def posterior_summary(result: StudyResult) -> dict[str, Any]:
    """The ``sample --json`` object: parameters (mean, sd, 99.7 % quantiles, R-hat, ESS), modes, converged."""
    s = result.sampling
    flat = s.flat()
    params = {}
    for i, n in enumerate(s.names):
        x = flat[:, i]
        params[n] = {
            "mean": float(x.mean()),
            "sd": float(x.std(ddof=1)),
            "q0.0015": float(np.quantile(x, 0.0015)),
            "q0.9985": float(np.quantile(x, 0.9985)),
            "r_hat": float(s.diagnostics.rhat_nested[i]),
            "r_hat_walkers": float(s.diagnostics.rhat[i]),
            "ess_bulk": float(s.diagnostics.ess_bulk[i]),
            "ess_tail": float(s.diagnostics.ess_tail[i]),
        }
    out: dict[str, Any] = {
        "parameters": params,
        "modes": result.modal.summary() if result.modal is not None else [],
        "modes_method": result.modal.method if result.modal is not None else None,
        "converged": bool(s.converged),
        "n_steps": int(s.n_steps),
        "tau_max": float(np.max(s.tau)),
    }
    if result.check is not None:
        out["predictive_check"] = {
            "p_value": result.check.p_value,
            "chi2_per_dof": result.check.chi2_per_dof,
            "flagged": bool(result.check.flagged),
        }
    if result.path is not None:
        out["netcdf"] = str(result.path)
    return out
