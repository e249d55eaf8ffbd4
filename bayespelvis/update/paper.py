"""The paper's updating procedure (Section 3.3.2), reproduced as published.

1. Draw one start set uniformly within ``+-start_range`` (10 %) of the centre
   ("nominal") parameters;
2. fit it on the 12-line screening grid (every 50 Hz) -- a cheap
   least-squares search;
3. accept the start when the screening cost (Eq. 6 on those lines) falls
   below ``1e-13`` (version B, where the model that made the data is in the
   search space, so "a zero-value optimum exists") or below its value at the
   nominal parameters (version A); otherwise go back to 1 (at most
   ``max_trials`` times; the paper gave up after 2000);
4. fit the accepted screening end point on the full 56-line grid until an
   accepted step lowers the cost by less than ``1e-17`` (absolute).

The thresholds are absolute numbers in (m/N)^2. The zero-value optimum exists
only for noise-free data: with Eq. 8 noise the screening cost of the true
parameters is ``n_out n_freq (a + b) g^2 / 2`` on its own (8.8e-13 on 12 lines
with ``g = 5e-6 max|alpha|`` of the 56-line data, whose maximum is the static
line), so the paper's ``1e-13`` can never be met. ``threshold="noise"`` uses
``1e-13`` plus 1.5 times that floor instead (see the notes of the report).

Factors ``f_k, f_c`` (version B) are drawn like the other parameters,
``centre (1 +- start_range)``, unless ``factor_range`` gives an absolute range
(for them only: another absolute parameter, such as a delay, is drawn about
its centre like the others).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from bayespelvis.errors import ParameterError
from bayespelvis.frf.data import FRFData
from bayespelvis.frf.grids import SCREENING_GRID, FrequencyGrid
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.update.cost import UpdateCost, on_grid, version_label, version_parameters
from bayespelvis.update.local import PAPER_COST_TOL, local_fit
from bayespelvis.update.result import Optimum, Trial, UpdateResult
from bayespelvis.update.search import finish, noise_floor

__all__ = ["PAPER_MAX_TRIALS", "PAPER_THRESHOLD_B", "paper_procedure", "screening_threshold"]

#: Section 3.3.2: screening acceptance of version B, (m/N)^2.
PAPER_THRESHOLD_B = 1e-13
#: Section 5.4: the screening was interrupted after 2000 unsuccessful trials.
PAPER_MAX_TRIALS = 2000
#: The paper's frequency-dependence factors (Eqs. 2-3).
PAPER_FACTORS = ("f_k", "f_c")
#: ``threshold="noise"``: accept below PAPER_THRESHOLD_B + this times the screening noise floor.
NOISE_MARGIN = 1.5


def screening_threshold(
    screening: UpdateCost, version: str, threshold: float | str | None, centre_x: np.ndarray
) -> float:
    """Acceptance threshold of a screening fit, (m/N)^2.

    Parameters
    ----------
    screening : UpdateCost
        The screening-grid cost.
    version : str
        ``"A"`` or ``"B"`` (or ``"custom"``, treated as B).
    threshold : float, "paper", "noise" or None
        A number; ``"paper"``/None: 1e-13 (B) or the screening cost at the centre (A);
        ``"noise"``: 1e-13 plus 1.5 times the screening noise floor (B) or as "paper" (A).
    centre_x : (n_free,) ndarray
        The centre ("nominal") parameters, dimensionless.
    """
    if threshold is None or threshold == "paper" or (threshold == "noise" and version == "A"):
        return PAPER_THRESHOLD_B if version != "A" else screening.cost(centre_x)
    if threshold == "noise":
        floor = noise_floor(screening)
        if floor is None:
            raise ParameterError("threshold='noise' needs data that carry their Eq. 8 noise amplitude (noise_g)")
        return PAPER_THRESHOLD_B + NOISE_MARGIN * floor
    if isinstance(threshold, str):
        raise ParameterError(f"threshold {threshold!r} must be a number, 'paper' or 'noise'")
    value = float(threshold)
    if not (np.isfinite(value) and value > 0):
        raise ParameterError(f"threshold must be a positive number, got {threshold}")
    return value


def paper_procedure(
    model: PelvisModel,
    data: FRFData,
    version: str | Sequence[str] | None = None,
    *,
    screening_grid: FrequencyGrid | ArrayLike = SCREENING_GRID,
    screening_data: FRFData | None = None,
    centre: ArrayLike | None = None,
    start_range: float = 0.1,
    factor_range: tuple[float, float] | None = None,
    threshold: float | str | None = None,
    max_trials: int = PAPER_MAX_TRIALS,
    cost_tol: float = PAPER_COST_TOL,
    screening_max_nfev: int = 200,
    max_nfev: int = 400,
    step: float = 0.01,
    rng: np.random.Generator | None = None,
    weights: tuple[float, float] | None = None,
) -> UpdateResult:
    """Random multistart with a screening fit and an acceptance test (Section 3.3.2).

    Parameters
    ----------
    model : PelvisModel
    data : FRFData
        Receptances on the full (56-line) grid.
    version : str or sequence of str, optional
        A version of the model file (default: its default version) or free parameter names.
    screening_grid : FrequencyGrid or (n,) array_like, Hz
        Lines of ``data`` used for screening (default: every 50 Hz, 12 lines).
    screening_data : FRFData, optional
        Separate screening data (e.g. synthesised on their own grid) instead of a subset of ``data``.
    centre : (n_param,) array_like, optional
        The "nominal" parameters the start sets scatter about (default: the
        model's nominal, ``f_k = f_c = 0``; the paper's nominal values were the
        true ones, Table 1).
    start_range : float
        Half-width of the start range, relative (paper: 0.1; its retries: 0.01).
    factor_range : (float, float), optional
        Absolute uniform range of the start ``f_k, f_c`` instead of ``centre (1 +- start_range)``.
    threshold : float, "paper", "noise" or None
        Screening acceptance (:func:`screening_threshold`).
    max_trials : int
        Start sets before giving up (paper: 2000).
    cost_tol : float, (m/N)^2
        Termination tolerance of the full fit on the decrease of Eq. 6 (paper: 1e-17).
    screening_max_nfev, max_nfev : int
        Evaluation budgets of a screening fit and of the full fit.
    step : float
        First trust-region radius of every fit (dimensionless, :func:`~bayespelvis.update.local.local_fit`).
    rng : numpy.random.Generator, optional
    weights : (float, float), optional
        ``(a, b)`` of Eq. 6 (default: the model file's ``cost_weights``, the paper's ``(1, 10)``).

    Returns
    -------
    UpdateResult
        ``method="paper"``; ``success`` when a screening was accepted and its full
        fit met a tolerance; ``trials`` logs every screening; without acceptance,
        ``theta`` is the best screening end point (no full fit).
    """
    if not 0 < start_range < 1:
        raise ParameterError(f"start_range must lie in (0, 1), got {start_range}")
    if not (isinstance(max_trials, int) and max_trials >= 1):
        raise ParameterError(f"max_trials must be a positive integer, got {max_trials!r}")
    if factor_range is not None and not 0 <= factor_range[0] < factor_range[1]:
        raise ParameterError(f"factor_range must satisfy 0 <= lower < upper, got {factor_range}")
    names = version_parameters(model, version)
    label = version_label(model, version)
    rng = np.random.default_rng() if rng is None else rng
    t0 = time.perf_counter()
    full = UpdateCost(model, data, names, weights=weights)
    sdata = on_grid(data, screening_grid) if screening_data is None else screening_data
    screen = UpdateCost(model, sdata, names, weights=weights, residual_scale=full.residual_scale)
    space = model.parameters
    c_theta = space.nominal.copy() if centre is None else space.check(centre).astype(float)
    if c_theta.ndim != 1:
        raise ParameterError(f"centre must be one full parameter vector, got shape {c_theta.shape}")
    c_x = full.x_of(c_theta)
    if label == "A":  # version A's fixed factors are 0 whatever the centre says
        c_theta = c_theta.copy()
        c_theta[space.indices(PAPER_FACTORS)] = 0.0
    thr = screening_threshold(screen, label, threshold, screen.x_of(c_theta))
    factors = np.isin(full.names, PAPER_FACTORS)  # factor_range is for f_k, f_c only (not, e.g., a delay)
    trials: list[Trial] = []
    accepted = None
    best_screen = None
    for i in range(max_trials):
        x0 = c_x * rng.uniform(1 - start_range, 1 + start_range, c_x.size)
        if factor_range is not None and np.any(factors):
            x0[factors] = rng.uniform(*factor_range, int(np.sum(factors)))
        s = local_fit(screen, x0, step=step, max_nfev=screening_max_nfev, stop_below=thr)
        ok = s.cost < thr
        if best_screen is None or s.cost < best_screen.cost:
            best_screen = s
        if ok:
            f = local_fit(full, s.x, step=step, max_nfev=max_nfev, cost_tol=cost_tol)
            trials.append(Trial(i, "random", screen.clip(x0), s, True, f))
            accepted = f
            break
        trials.append(Trial(i, "random", screen.clip(x0), s, False, None))
    counts = (screen.n_evaluations, screen.n_jacobians)
    if accepted is not None:
        optima = (Optimum(accepted.theta, accepted.x, accepted.cost, (len(trials) - 1,), accepted.success),)
        return finish(full, label, "paper", accepted, optima, trials, t0, counts, accepted.success, thr)
    assert best_screen is not None
    return finish(full, label, "paper", None, (), trials, t0, counts, False, thr, fallback_x=best_screen.x)
