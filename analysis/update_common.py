"""Shared helpers of the ``analysis/update_*.py`` scripts (data of a case and seed, error summaries)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from bayespelvis.frf.data import FRFData, simulate
from bayespelvis.frf.grids import MODAL_GRID
from bayespelvis.frf.synthesis import frf
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.cases import get_case

__all__ = ["case_data", "errors", "save_json"]


def case_data(model: PelvisModel, case: int, seed: int | None, noise_grid: str = "updating") -> FRFData:
    """Case data on the 56-line grid; Eq. 8 noise when seeded, ``g`` from ``noise_grid`` (updating or modal)."""
    theta = get_case(case).theta(model)
    if seed is None:
        return simulate(model, theta, "updating", meta={"case": case})
    g = None
    if noise_grid == "modal":
        g = 5e-6 * float(np.abs(frf(model, theta, MODAL_GRID.omega)).max())
    return simulate(
        model, theta, "updating", noise=True, rng=np.random.default_rng(seed), noise_g=g, meta={"case": case}
    )


def errors(theta: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Largest relative error of the 18 physical parameters and largest absolute error of f_k, f_c."""
    return {
        "max_physical_rel": float(np.max(np.abs(theta[:18] / truth[:18] - 1))),
        "max_factor_abs": float(np.max(np.abs(theta[18:] - truth[18:]))),
    }


def save_json(path: Path, obj: Any) -> None:
    """Write JSON (NumPy scalars and arrays converted)."""

    def default(o: Any) -> Any:
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        raise TypeError(type(o).__name__)

    path.write_text(json.dumps(obj, indent=1, default=default))
