"""Fixtures of the updating tests: simulated data of the cases on the 56-line grid (noise-free and Eq. 8).

The truths are specimens (issue 9, "Specimens, not book values"): case N is simulated on specimen 1000 + N, the
18 physical parameters nominal x U(0.85, 1.15) with the case's f_k, f_c; the fit knows only the model file.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np

from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import Posterior, find_map
from bayespelvis.frf.data import FRFData, simulate
from bayespelvis.model.assembly import PelvisModel, build_model, default_model
from bayespelvis.model.cases import get_case
from bayespelvis.model.spec import load_model
from bayespelvis.model.specimens import draw_specimen
from bayespelvis.update.cost import UpdateCost

#: Relative accuracy of the recovery from noise-free data (the issue's check).
NOISE_FREE_RTOL = 1e-6
#: The paper's criterion on physical parameters with noisy data (Section 4.1); met at the old per-grid noise only.
PHYSICAL_RTOL = 0.01
#: Absolute accuracy of f_k, f_c with noisy data (the issue's check; at the old per-grid noise).
FACTOR_ATOL = 0.01
#: With the recording's noise, an estimate is consistent with the truth when every parameter is within this many
#: posterior SDs (Laplace, Eq. 8 likelihood) of it. The optimiser minimises Eq. 6, whose weights (1, 10) are not the
#: noise's (equal variances of the real and imaginary parts): its own scatter is 1.1-1.7 posterior SDs (measured,
#: cases 1, 2, 7), so 5 posterior SDs are ~3-4.5 of the estimator's; largest errors seen: 4.7 (slow suite).
NOISE_SDS = 5.0
#: The global minimum: the optimum's Eq. 6 cost is at or below the truth's (a noisy truth is never a minimum).
GLOBAL_MIN_RTOL = 1e-9
#: Seed of the specimen of case ``N`` in :func:`case_data`: ``SPECIMEN_SEED + N``.
SPECIMEN_SEED = 1000


def case_truth(case: int) -> np.ndarray:
    """The truth of :func:`case_data`: specimen ``SPECIMEN_SEED + case`` (+-15 %) with the case's factors (a copy)."""
    return specimen_truth(default_model(), case, SPECIMEN_SEED + case)


@cache
def case_data(case: int, seed: int | None = None, noise_reference: str = "recording") -> FRFData:
    """Case ``case``'s specimen (:func:`case_truth`) on the updating grid; Eq. 8 noise when seeded.

    The noise amplitude is the recording's (``g = 5e-6 max|alpha|`` over the 0.05 Hz lines, the default) or, with
    ``noise_reference="grid"``, the old one of the 56 lines themselves (23-124 times less).
    """
    model = default_model()
    rng = None if seed is None else np.random.default_rng(seed)
    meta = {"case": case, "specimen": SPECIMEN_SEED + case, "seed": seed}
    return simulate(
        model, case_truth(case), "updating", noise=seed is not None, rng=rng, meta=meta, noise_reference=noise_reference
    )


def recovery_errors(theta: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(largest relative error of the 18 physical parameters, largest absolute error of f_k, f_c)."""
    return float(np.max(np.abs(theta[:18] / truth[:18] - 1))), float(np.max(np.abs(theta[18:] - truth[18:])))


def posterior_sd(model: PelvisModel, data: FRFData, names: tuple[str, ...], fixed: np.ndarray, start: np.ndarray):
    """Laplace SDs (SI) of ``names`` about the MAP found from the full vector ``start`` (the others at ``fixed``)."""
    post = Posterior(FRFLikelihood(model, data, names, fixed=fixed))
    assert post.prior is not None
    x0 = np.clip(start[model.parameters.indices(names)], post.prior.lower, post.prior.upper)
    return find_map(post, x0).sd * post.scale


def errors_in_sds(model: PelvisModel, data: FRFData, names: tuple[str, ...], theta: np.ndarray, truth: np.ndarray):
    """{name: |estimate - truth| / posterior SD} of the free parameters ``names``.

    The SDs are the Laplace approximation's about the posterior's mode nearest the truth (found from the truth, the
    parameters that are not free held at the estimate's values), so an estimate in another basin is measured by the
    posterior's width, not by the curvature where it ended.
    """
    idx = model.parameters.indices(names)
    z = np.abs(theta[idx] - truth[idx]) / posterior_sd(model, data, names, theta, truth)
    return dict(zip(names, z.tolist(), strict=True))


def assert_consistent_with_the_noise(model, data, result, truth) -> dict[str, float]:
    """What the optimiser answers for on noisy data: the global minimum, and every parameter within 5 SDs.

    Returns the errors in posterior SDs.
    """
    at_truth = UpdateCost(model, data, result.names).cost_theta(truth)
    assert result.cost <= at_truth * (1 + GLOBAL_MIN_RTOL), (result.cost, at_truth)
    z = errors_in_sds(model, data, result.names, result.theta, truth)
    assert max(z.values()) <= NOISE_SDS, z
    return z


ROOT = Path(__file__).parents[2]
#: The added parameter of each example model file and the value its specimens get (a 4 g sensor, a 0.2 ms delay).
ADDED = {"pelvis-sensors.toml": ("m_sensor", 0.004), "pelvis-delay.toml": ("tau", 2e-4)}
#: Spread of the specimens about the nominal values (the issue's +-15 %).
SPECIMEN_SPREAD = 0.15


@cache
def example_model(name: str) -> PelvisModel:
    """A model file of ``models/``."""
    return build_model(load_model(ROOT / "models" / name))


def specimen_truth(model: PelvisModel, case: int, seed: int, added: tuple[str, float] | None = None) -> np.ndarray:
    """A specimen (physical parameters nominal x U(0.85, 1.15)) with the factors of a case and an added value."""
    theta = get_case(case).theta(model, draw_specimen(model, np.random.default_rng(seed), SPECIMEN_SPREAD))
    if added is not None:
        theta[model.parameters.index(added[0])] = added[1]
    return theta


def specimen_errors(model: PelvisModel, theta: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Error of each parameter: relative where the truth is > 0, else absolute over its prior's width (the file's)."""
    out = {}
    for i, name in enumerate(model.parameters.names):
        if truth[i] > 0:
            out[name] = abs(theta[i] / truth[i] - 1)
        else:
            prior = model.spec.parameter(name).prior
            assert prior is not None, f"{name} has no prior to measure its error by"
            lo, hi = prior.support()
            out[name] = abs(theta[i] - truth[i]) / (hi - lo)
    return out
