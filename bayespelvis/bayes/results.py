"""A sampling run as an ArviZ ``DataTree`` (netCDF): posterior, pointwise log-likelihood, predictive draws.

Groups:

* ``posterior``: the kept draws of the free parameters (SI units), ``chain``
  = walkers of all ensembles, ``draw`` = kept steps;
* ``sample_stats``: ``lp`` (log posterior) and ``ensemble`` of each chain;
* ``log_likelihood``: ``frf``, the log-likelihood of each frequency line (all
  outputs of a line together), for PSIS-LOO; left out on request
  (``pointwise=False``: 8000 draws x 11001 lines would be 700 MB);
* ``observed_data``: ``frf_re``, ``frf_im`` (output, frequency);
* ``posterior_predictive``: ``frf_re``, ``frf_im`` of replicated data
  (model FRF of a posterior draw plus Eq. 8 noise with the run's ``g``) for
  ``n_predictive`` random draws (one pooled chain), fewer on many lines so that
  the group stays within ``predictive_mb`` (at least 20 draws);
* attributes: the run's settings, the noise model, ``g``, the MAP, the
  convergence record and any provenance passed in ``meta`` (JSON strings).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict
from typing import Any

import numpy as np
import xarray as xr
from arviz_base import from_dict

from bayespelvis.bayes.modal_posterior import ModalPosterior
from bayespelvis.bayes.posterior import Posterior
from bayespelvis.bayes.sampler import SamplingResult
from bayespelvis.modal.fixed_point import ModalResult

__all__ = ["add_modal_posterior", "modal_posterior_from_dataset", "pointwise_log_likelihood", "to_datatree"]


_MIN_PREDICTIVE = 20  # predictive draws kept whatever the budget (the 5-95 % bands of the report)


def pointwise_log_likelihood(posterior: Posterior, draws: np.ndarray, batch: int = 256) -> np.ndarray:
    """Per-line log-likelihood of draws (..., n) in SI units -> (..., n_lines)."""
    flat = draws.reshape(-1, draws.shape[-1])
    out = np.empty((flat.shape[0], posterior.likelihood.n_lines))
    for i in range(0, flat.shape[0], batch):
        out[i : i + batch] = posterior.likelihood.pointwise(flat[i : i + batch])
    return out.reshape(*draws.shape[:-1], -1)


def _json(obj: Any) -> str:
    def default(o: Any) -> Any:
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        raise TypeError(type(o).__name__)

    return json.dumps(obj, default=default)


def to_datatree(
    result: SamplingResult,
    posterior: Posterior,
    rng: np.random.Generator,
    n_predictive: int = 200,
    meta: Mapping[str, Any] | None = None,
    max_draws: int = 8000,
    pointwise: bool = True,
    predictive_mb: float = 32.0,
) -> xr.DataTree:
    """Build the run's DataTree (module docstring).

    Parameters
    ----------
    result : SamplingResult
    posterior : Posterior
        The posterior that was sampled (for the likelihood and the data).
    rng : numpy.random.Generator
        For the choice of predictive draws and their noise.
    n_predictive : int
    meta : mapping, optional
        Provenance (case, version, truth, seed, ...), stored as JSON attributes.
    max_draws : int
        The stored posterior is the kept draws thinned further (every chain
        alike) to at most this many in all; the convergence diagnostics stored as
        attributes are those of all kept draws.
    pointwise : bool
        Store the per-line log-likelihood (group ``log_likelihood``; needed by PSIS-LOO).
    predictive_mb : float
        Size budget of the posterior-predictive draws, MB (``n_predictive`` is
        reduced to fit, to no fewer than 20 draws).
    """
    lik = posterior.likelihood
    names = result.names
    n_chains, n_kept = result.draws.shape[:2]
    step = max(1, int(np.ceil(n_chains * n_kept / max_draws)))
    draws = result.draws[:, ::step]
    posterior_vars = {n: draws[..., i] for i, n in enumerate(names)}
    labels = [lik.model.outputs[i].label for i in lik.rows]
    freq = lik.data.frequency_hz
    flat = draws.reshape(-1, draws.shape[-1])
    per_draw = 16 * lik.observed.size  # bytes of one replicated data set (real and imaginary float64)
    n_pred = min(n_predictive, max(_MIN_PREDICTIVE, int(predictive_mb * 2**20 // per_draw)), flat.shape[0])
    pick = rng.choice(flat.shape[0], size=n_pred, replace=False)
    pred = lik.predict(flat[pick])
    if lik.g is not None:
        pred = pred + lik.draw_noise(pred.shape, rng)
    groups: dict[str, Any] = {
        "posterior": posterior_vars,
        "sample_stats": {
            "lp": result.log_prob[:, ::step],
            "ensemble": np.broadcast_to(result.ensemble[:, None], result.log_prob[:, ::step].shape),
        },
        "observed_data": {"frf_re": lik.observed.real, "frf_im": lik.observed.imag},
        "posterior_predictive": {"frf_re": pred.real[None], "frf_im": pred.imag[None]},
    }
    if pointwise:
        groups["log_likelihood"] = {"frf": pointwise_log_likelihood(posterior, draws)}
    dt = from_dict(
        groups,
        dims={"frf": ["frequency"], "frf_re": ["output", "frequency"], "frf_im": ["output", "frequency"]},
        coords={"output": labels, "frequency": freq},
        check_conventions=False,  # an ensemble sampler has more chains (walkers) than kept draws per chain
    )
    attrs = {
        "bayespelvis": f"posterior of the parameters of model {lik.model.spec.name!r}",
        "parameters": _json(list(names)),
        "units": _json(list(lik.space.units())),
        "noise_model": lik.noise,
        "noise_g": float(lik.g) if lik.g is not None else float("nan"),
        "noise_kind": lik.model.spec.noise_kind,  # g is the amplitude in FRFs of this kind
        "fixed_theta": _json(lik.fixed),
        "settings": _json(asdict(result.settings)),
        "n_steps": int(result.n_steps),
        "burn": int(result.burn),
        "thin": int(result.thin * step),
        "tau": _json(result.tau),
        "converged": int(result.converged),
        "interrupted": int(result.interrupted),
        "acceptance": float(result.acceptance),
        "pointwise_log_likelihood": int(pointwise),
        "n_predictive": int(n_pred),
        "history": _json(result.history),
        "diagnostics": _json(result.diagnostics.table()),
        "model": lik.model.spec.name,
        "model_path": lik.model.spec.path,
    }
    if result.map is not None:
        attrs["map_theta"] = _json(result.map.theta)
        attrs["map_log_prob"] = float(result.map.log_prob)
    for key, value in (meta or {}).items():
        attrs[f"meta_{key}"] = _json(value)
    dt.attrs.update(attrs)
    return dt


def add_modal_posterior(dt: xr.DataTree, modal: ModalPosterior) -> xr.DataTree:
    """Attach a modal posterior as group ``modal_posterior`` (draw, mode) with its reference modes."""
    ref = modal.reference
    ds = xr.Dataset(
        {
            "frequency_hz": (("draw", "mode"), modal.frequency_hz),
            "damping_ratio": (("draw", "mode"), modal.damping_ratio),
            "exact_frequency_hz": (("draw", "mode"), modal.exact_frequency_hz),
            "exact_damping_ratio": (("draw", "mode"), modal.exact_damping_ratio),
            "mac": (("draw", "mode"), modal.mac),
            "swaps": (("draw",), modal.swaps.astype(np.int8)),
            "theta": (("draw", "parameter"), modal.theta),
            "reference_pole_re": (("mode",), ref.poles.real),
            "reference_pole_im": (("mode",), ref.poles.imag),
            "reference_shape_re": (("dof", "mode"), ref.shapes.real),
            "reference_shape_im": (("dof", "mode"), ref.shapes.imag),
            "reference_shape_out_re": (("output_dof", "mode"), ref.shapes_out.real),
            "reference_shape_out_im": (("output_dof", "mode"), ref.shapes_out.imag),
            "reference_iterations": (("mode",), ref.iterations),
            "reference_converged": (("mode",), ref.converged.astype(np.int8)),
        },
        coords={"mode": np.arange(1, ref.n_modes + 1)},
        attrs={"tolerance": ref.tolerance, "method": modal.method},
    )
    dt["modal_posterior"] = xr.DataTree(ds)
    return dt


def modal_posterior_from_dataset(ds: xr.Dataset) -> ModalPosterior:
    """Rebuild a :class:`ModalPosterior` from its stored group."""
    poles = ds["reference_pole_re"].values + 1j * ds["reference_pole_im"].values
    ref = ModalResult(
        poles=poles,
        frequency_hz=np.abs(poles.imag) / (2 * np.pi),
        damping_ratio=-poles.real / np.abs(poles),
        iterations=ds["reference_iterations"].values,
        converged=ds["reference_converged"].values.astype(bool),
        shapes=ds["reference_shape_re"].values + 1j * ds["reference_shape_im"].values,
        shapes_out=ds["reference_shape_out_re"].values + 1j * ds["reference_shape_out_im"].values,
        fallbacks=np.zeros(poles.size, dtype=int),
        tolerance=float(ds.attrs.get("tolerance", 1e-6)),
    )
    return ModalPosterior(
        theta=ds["theta"].values,
        frequency_hz=ds["frequency_hz"].values,
        damping_ratio=ds["damping_ratio"].values,
        exact_frequency_hz=ds["exact_frequency_hz"].values,
        exact_damping_ratio=ds["exact_damping_ratio"].values,
        mac=ds["mac"].values,
        swaps=ds["swaps"].values.astype(bool),
        reference=ref,
        method=str(ds.attrs.get("method", "fixed point")),
    )
