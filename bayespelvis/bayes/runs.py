"""A sampling run read back from its netCDF file (:func:`load_run`), for reports and checks."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from numpy.typing import NDArray

from bayespelvis.bayes.results import modal_posterior_from_dataset
from bayespelvis.errors import DataError, first_line

__all__ = ["RunData", "load_run"]


@dataclass(frozen=True)
class RunData:
    """A sampling run read from its netCDF file (what the report needs).

    Attributes
    ----------
    names : tuple of str
    draws : (n_chains, n_draws, n) ndarray, SI units
    ensemble : (n_chains,) ndarray of int
    log_prob : (n_chains, n_draws) ndarray
    frequency_hz : (n_freq,) ndarray
    outputs : tuple of str
    observed : (n_out, n_freq) complex ndarray
    predictive : (n_pred, n_out, n_freq) complex ndarray
    log_likelihood : (n_chains, n_draws, n_freq) ndarray or None
        ``None`` when the run was stored without it (``sample --no-pointwise``, or many lines).
    attrs : dict
        Decoded attributes (JSON values decoded; ``meta_*`` keys without prefix under ``meta``).
    path : str
    """

    names: tuple[str, ...]
    draws: NDArray[np.float64]
    ensemble: NDArray[np.int_]
    log_prob: NDArray[np.float64]
    frequency_hz: NDArray[np.float64]
    outputs: tuple[str, ...]
    observed: NDArray[np.complex128]
    predictive: NDArray[np.complex128]
    log_likelihood: NDArray[np.float64] | None
    attrs: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)
    path: str = ""
    modal: Any = None  # ModalPosterior when the run carries one

    @property
    def truth(self) -> NDArray[np.float64] | None:
        """True values of the free parameters when the data were simulated (``meta_truth``)."""
        t = self.meta.get("truth")
        return None if t is None else np.asarray(t, dtype=float)

    @property
    def units(self) -> tuple[str, ...]:
        """SI unit of each parameter (from the model file; "" when the run predates units)."""
        u = self.attrs.get("units")
        return tuple(u) if isinstance(u, list) and len(u) == len(self.names) else ("",) * len(self.names)

    def flat(self) -> NDArray[np.float64]:
        """All draws (n_chains * n_draws, n)."""
        return self.draws.reshape(-1, self.draws.shape[-1])


def _decode(value: Any) -> Any:
    if isinstance(value, str):
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value
    if isinstance(value, np.generic):
        return value.item()
    return value


def load_run(path: str | os.PathLike[str]) -> RunData:
    """Read a run written by ``bayespelvis sample``.

    Raises
    ------
    DataError
        If the file is missing, not netCDF, lacks a group or variable the report needs, or its draws, frequencies,
        observed FRFs, truth or held values are not finite (a damaged file).
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"run file {str(p)!r} does not exist" + (" as a regular file" if p.exists() else ""))
    try:
        dt = xr.open_datatree(p, engine="h5netcdf")
    except Exception as exc:
        raise DataError(f"run file {str(p)!r} is not a netCDF DataTree: {first_line(exc)}") from None
    with dt:
        for group in ("posterior", "sample_stats", "observed_data", "posterior_predictive"):
            if group not in dt.children:
                raise DataError(f"run file {str(p)!r} has no group {group!r} (not written by bayespelvis sample?)")
        try:
            run = _run_data(dt, p)
        except (KeyError, ValueError, TypeError, IndexError) as exc:
            raise DataError(
                f"run file {str(p)!r} is damaged or not written by bayespelvis sample: {first_line(exc)}"
            ) from None
    for what, values in (("draws", run.draws), ("frequencies", run.frequency_hz), ("observed FRFs", run.observed)):
        if not np.all(np.isfinite(values)):
            raise DataError(f"run file {str(p)!r}: its {what} are not all finite (a damaged file?)")
    if run.draws.ndim != 3 or run.draws.shape[0] * run.draws.shape[1] < 2 or run.draws.shape[2] != len(run.names):
        raise DataError(
            f"run file {str(p)!r}: draws of shape {run.draws.shape}, too few for a report (a damaged file?)"
        )
    g = run.attrs.get("noise_g")
    if g is not None and (isinstance(g, bool) or not isinstance(g, int | float) or (np.isfinite(g) and not g > 0)):
        raise DataError(f"run file {str(p)!r}: its noise amplitude noise_g ({g!r:.40}) is not a positive number")
    fixed = run.attrs.get("fixed_theta")
    try:
        held = None if fixed is None else np.asarray(fixed, dtype=float)
    except (TypeError, ValueError):
        held = np.array([np.nan])
    if held is not None and (held.ndim != 1 or not np.all(np.isfinite(held))):
        raise DataError(f"run file {str(p)!r}: its held values fixed_theta ({fixed!r:.60}) are not finite numbers")
    try:
        truth = run.truth
    except (TypeError, ValueError):
        truth = np.zeros(0)
    if truth is not None and (truth.shape != (len(run.names),) or not np.all(np.isfinite(truth))):
        raise DataError(
            f"run file {str(p)!r}: its truth ({run.meta.get('truth')!r:.60}) is not {len(run.names)} finite values"
        )
    return run


def _run_data(dt: Any, p: Path) -> RunData:
    """The :class:`RunData` of an open DataTree ``dt`` read from ``p`` (:func:`load_run`)."""
    attrs = {str(k): _decode(v) for k, v in dt.attrs.items()}
    names = tuple(attrs.get("parameters", list(dt["posterior"].data_vars)))
    post = dt["posterior"].dataset
    draws = np.stack([post[n].values for n in names], axis=-1)
    stats = dt["sample_stats"].dataset
    obs = dt["observed_data"].dataset
    pred = dt["posterior_predictive"].dataset
    meta = {k.removeprefix("meta_"): v for k, v in attrs.items() if k.startswith("meta_")}
    modal = None
    if "modal_posterior" in dt.children:
        modal = modal_posterior_from_dataset(dt["modal_posterior"].dataset.load())
    return RunData(
        names=names,
        draws=draws,
        ensemble=np.asarray(stats["ensemble"].values[:, 0], dtype=int),
        log_prob=stats["lp"].values,
        frequency_hz=obs["frequency"].values,
        outputs=tuple(str(x) for x in obs["output"].values),
        observed=obs["frf_re"].values + 1j * obs["frf_im"].values,
        predictive=(pred["frf_re"].values + 1j * pred["frf_im"].values).reshape(-1, *obs["frf_re"].shape),
        log_likelihood=dt["log_likelihood"].dataset["frf"].values if "log_likelihood" in dt.children else None,
        attrs=attrs,
        meta=meta,
        path=str(p),
        modal=modal,
    )
