"""Fixtures of the updating tests: simulated data of the cases on the 56-line grid (noise-free and Eq. 8)."""

from __future__ import annotations

from functools import cache

import numpy as np

from bayespelvis.frf.data import FRFData, simulate
from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import get_case

#: Relative accuracy of the recovery from noise-free data (the issue's check).
NOISE_FREE_RTOL = 1e-6
#: The paper's criterion on physical parameters with noisy data (Section 4.1).
PHYSICAL_RTOL = 0.01
#: Absolute accuracy of f_k, f_c with noisy data (the issue's check).
FACTOR_ATOL = 0.01


@cache
def case_data(case: int, seed: int | None = None) -> FRFData:
    """Case ``case`` on the updating grid; Eq. 8 noise (``g = 5e-6 max|alpha|`` of these lines) when seeded."""
    model = default_model()
    theta = get_case(case).theta(model)
    rng = None if seed is None else np.random.default_rng(seed)
    return simulate(model, theta, "updating", noise=seed is not None, rng=rng, meta={"case": case, "seed": seed})


def recovery_errors(theta: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(largest relative error of the 18 physical parameters, largest absolute error of f_k, f_c)."""
    return float(np.max(np.abs(theta[:18] / truth[:18] - 1))), float(np.max(np.abs(theta[18:] - truth[18:])))
