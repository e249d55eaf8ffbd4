"""The posterior's FRFs between the lines it was computed from: model bands on a fine grid.

A run computed on the 56 lines of the updating grid says nothing, in its
stored predictive draws, about the resonance peaks between those lines. This
module pushes posterior draws of a run (:class:`~bayespelvis.bayes.runs.RunData`)
through the model on a fine grid (default the 0.05 Hz lines of the modal grid
up to the model's ``f_max_hz`` or the run's last line: 0-550 Hz for the pelvis)
and keeps the 5, 50 and 95 % quantiles of ``|H|`` per output, for the report's
figure of the model over the fine-grid FRFs (with the recording's own lines
when its file is at hand).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.bayes.runs import RunData
from bayespelvis.errors import ParameterError
from bayespelvis.frf.grids import MODAL_GRID
from bayespelvis.frf.synthesis import frf
from bayespelvis.model.assembly import PelvisModel

__all__ = ["FineGridBands", "fine_grid_bands"]


@dataclass(frozen=True)
class FineGridBands:
    """Quantiles of the model's ``|H|`` over posterior draws on a fine grid.

    Attributes
    ----------
    frequency_hz : (n_freq,) ndarray, Hz
    outputs : tuple of str
        Output labels (rows).
    levels : (3,) ndarray
        Quantile levels (0.05, 0.5, 0.95).
    bands : (3, n_out, n_freq) ndarray, m/N
        ``|H|`` at each level.
    n_draws : int
        Posterior draws used.
    """

    frequency_hz: NDArray[np.float64]
    outputs: tuple[str, ...]
    levels: NDArray[np.float64]
    bands: NDArray[np.float64]
    n_draws: int


def fine_grid_bands(
    model: PelvisModel,
    run: RunData,
    outputs: tuple[str, ...] | list[str] = ("drive",),
    frequency_hz: ArrayLike | None = None,
    n_draws: int = 40,
    rng: np.random.Generator | None = None,
) -> FineGridBands:
    """The 5-50-95 % bands of the model's ``|H|`` on a fine grid, over ``n_draws`` posterior draws of ``run``.

    Parameters
    ----------
    model : PelvisModel
        The run's model (its parameters must be those of the run).
    run : RunData
    outputs : sequence of str
        Output labels of the model.
    frequency_hz : (n,) array_like, Hz, optional
        Default: the 0.05 Hz lines of the modal grid from 0 Hz to the model's ``f_max_hz`` or the
        run's last line, whichever is higher (0-550 Hz for the pelvis: the modal grid itself).
    n_draws : int
    rng : numpy.random.Generator, optional
        Which draws (default seeded 0).

    Raises
    ------
    ParameterError
        If the run's parameters are not the model's, an output is not the model's, or ``n_draws < 1``.
    """
    missing = [n for n in run.names if n not in model.parameters.names]
    if missing:
        raise ParameterError(f"the run's parameters {missing} are not parameters of model {model.spec.name!r}")
    labels = [c.label for c in model.outputs]
    bad = [o for o in outputs if o not in labels]
    if bad:
        raise ParameterError(f"outputs {bad} are not outputs of model {model.spec.name!r}")
    if n_draws < 1:
        raise ParameterError(f"n_draws {n_draws}: must be >= 1")
    f = _default_grid(model, run) if frequency_hz is None else np.asarray(frequency_hz, dtype=float)
    rng = np.random.default_rng(0) if rng is None else rng
    flat = run.flat()
    pick = rng.choice(flat.shape[0], size=min(n_draws, flat.shape[0]), replace=False)
    fixed = run.attrs.get("fixed_theta")
    base = np.asarray(fixed, dtype=float) if fixed is not None else model.parameters.nominal
    if base.shape != model.parameters.nominal.shape:
        base = model.parameters.nominal
    theta = np.repeat(base[None, :], pick.size, axis=0)
    theta[:, model.parameters.indices(run.names)] = flat[pick]
    rows = [labels.index(o) for o in outputs]
    mags = np.stack([np.abs(frf(model, t, 2 * np.pi * f)[rows]) for t in theta])
    levels = np.array([0.05, 0.5, 0.95])
    return FineGridBands(f.copy(), tuple(outputs), levels, np.quantile(mags, levels, axis=0), int(pick.size))


def _default_grid(model: PelvisModel, run: RunData) -> NDArray[np.float64]:
    """The modal grid's 0.05 Hz lines from 0 Hz to the model's ``f_max_hz`` or the run's last line."""
    top = max(float(model.spec.f_max_hz), float(np.max(run.frequency_hz)))
    step = float(MODAL_GRID.frequency_hz[1])
    n = int(np.ceil(top / step - 1e-9)) + 1
    if n == MODAL_GRID.frequency_hz.size:
        return MODAL_GRID.frequency_hz
    return np.round(np.arange(n) * step, 10)
