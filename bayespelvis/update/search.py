"""A global search for the minimum of Eq. 6 that does not rely on luck, and :func:`fit` for callers.

Why random multistart fails (see :mod:`bayespelvis.update.landscape`): on the
10 Hz grid the lightly damped modes (0.02-7 % damping) have half-power
bandwidths of 0.01-2 Hz, so a model mode can only cross a grid line by passing
its resonance peak through that line, which raises the cost by the square of
the peak; each of the upper modes must start in the right 10 Hz interval, and
from a +-10 % start most do not. The search therefore starts from a point that
needs no luck:

1. the equation-error estimate (:mod:`bayespelvis.update.equation_error`):
   the force balance ``Z(omega; p, q) T^+ (H / F(omega; r)) = b`` is linear in
   the matrix parameters ``p`` (for fixed law parameters ``q`` and output-law
   parameters ``r``, which a profile finds), so its minimum is unique and no
   resonance is ever crossed; one trust-region fit of Eq. 6 on the full grid
   polishes it. The equation error is then repeated, whitened with the
   latest optimum (iterative equation error), and polished again while that
   lowers the cost (with large noise the first estimate can miss the basin);
2. ``n_starts`` Latin-hypercube starts within ``+-start_range`` of a centre
   (the polished optimum by default, or the nominal parameters), each
   followed by one full fit (:func:`start_box`: parameters scaled by their
   nominal get ``centre (1 +- start_range)``, absolute ones such as factors or
   a delay ``+-start_range`` of their own range, the prior's support within the
   updating box, or that whole range about the nominal). They map the
   secondary basins (for a posterior sampler's multimodality study) and are a
   safety net: if one ends lower than the equation-error optimum, it wins;
3. end points closer than ``cluster_tol`` (infinity norm of the dimensionless
   parameters) are merged into one :class:`~bayespelvis.update.result.Optimum`.

When the outputs do not observe every dof, the equation-error start is not
available and the search is a Latin-hypercube multistart about the nominal
parameters.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ParameterError
from bayespelvis.frf.data import FRFData
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.update.cost import UpdateCost, version_label
from bayespelvis.update.equation_error import equation_error_applicable, equation_error_estimate, search_range
from bayespelvis.update.local import LocalFit, local_fit
from bayespelvis.update.result import Optimum, Trial, UpdateResult

__all__ = ["cluster_optima", "finish", "fit", "global_search", "latin_hypercube", "noise_floor", "start_box"]

_CENTRES = ("optimum", "nominal")
# Eq. 6 below this fraction of the data's own weighted energy is round-off (noise-free data fitted exactly).
_NUMERICAL_ZERO = 1e-20


def latin_hypercube(n: int, lower: ArrayLike, upper: ArrayLike, rng: np.random.Generator) -> NDArray[np.float64]:
    """``n`` Latin-hypercube points in the box ``[lower, upper]`` (n, d).

    Parameters
    ----------
    n : int
    lower, upper : (d,) array_like
    rng : numpy.random.Generator
    """
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    if lo.shape != hi.shape or lo.ndim != 1 or np.any(hi < lo):
        raise ParameterError(f"box bounds must be 1-d, of equal shape and lower <= upper, got {lo} and {hi}")
    if not isinstance(rng, np.random.Generator):
        raise ParameterError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    d = lo.size
    u = (np.argsort(rng.random((n, d)), axis=0) + rng.random((n, d))) / max(n, 1)
    return np.asarray(lo + u * (hi - lo), dtype=float)


def noise_floor(cost: UpdateCost) -> float | None:
    """Expected Eq. 6 of the true parameters under Eq. 8 noise, ``n_out n_freq (a + b) (g u)^2 / 2`` ((m/N)^2).

    ``u`` is :attr:`UpdateCost.noise_unit` (1 for noise of one amplitude in the receptances; for another noise
    kind, the receptance amplitude of unit noise at the highest line, where the cost's line weights are 1).
    ``None`` if the data do not carry their noise amplitude ``noise_g``.

    Parameters
    ----------
    cost : UpdateCost
    """
    g = cost.data.noise_g
    if g is None:
        return None
    a, b = cost.weights
    gu = g * cost.noise_unit
    return float(cost.data.H.size * (a + b) * gu * gu / 2.0)


def cluster_optima(fits: Sequence[tuple[int, LocalFit]], tol: float) -> tuple[Optimum, ...]:
    """Merge end points closer than ``tol`` (infinity norm, dimensionless) into optima, best first.

    Parameters
    ----------
    fits : sequence of (trial index, LocalFit)
    tol : float
    """
    order = sorted(fits, key=lambda t: t[1].cost)
    groups: list[list[tuple[int, LocalFit]]] = []
    for item in order:
        for g in groups:
            if np.max(np.abs(item[1].x - g[0][1].x)) <= tol:
                g.append(item)
                break
        else:
            groups.append([item])
    return tuple(
        Optimum(
            theta=g[0][1].theta,
            x=g[0][1].x,
            cost=g[0][1].cost,
            trials=tuple(sorted(i for i, _ in g)),
            converged=any(f.success for _, f in g),
        )
        for g in groups
    )


def finish(
    cost: UpdateCost,
    version: str,
    method: str,
    best: LocalFit | None,
    optima: tuple[Optimum, ...],
    trials: Sequence[Trial],
    t0: float,
    counts: tuple[int, int],
    success: bool,
    threshold: float | None = None,
    fallback_x: NDArray[np.float64] | None = None,
) -> UpdateResult:
    """Assemble an :class:`UpdateResult`: residuals and Jacobian at the best point.

    Parameters
    ----------
    cost : UpdateCost
        The full-grid cost.
    version, method : str
    best : LocalFit or None
        The fit of the best optimum (None: no full fit was made, ``fallback_x`` is reported).
    optima : tuple of Optimum
    trials : sequence of Trial
    t0 : float
        ``time.perf_counter()`` at the start of the search.
    counts : (int, int)
        Residual and Jacobian evaluations of other costs (screening) to add.
    success : bool
    threshold : float, optional
    fallback_x : (n_free,) ndarray, optional
    """
    x = best.x if best is not None else fallback_x
    if x is None:
        raise ParameterError("finish needs a best fit or a fallback point")
    r, jac = cost.residuals_jacobian(x)
    j = cost.cost_of_residuals(r)
    return UpdateResult(
        version=version,
        method=method,
        names=cost.names,
        parameter_names=cost.model.parameters.names,
        theta=cost.theta(x),
        x=np.asarray(x, dtype=float),
        scale=cost.scale.copy(),
        cost=j,
        residual_norm=float(np.sqrt(j)),
        residuals=r,
        jacobian=jac,
        residual_scale=cost.residual_scale,
        weights=cost.weights,
        noise_floor=noise_floor(cost),
        success=success,
        status=best.status if best is not None else 0,
        message=best.message if best is not None else "no full fit was made",
        optima=optima,
        trials=tuple(trials),
        n_local_fits=sum(t.local_fits for t in trials),
        n_evaluations=cost.n_evaluations + counts[0],
        n_jacobians=cost.n_jacobians + counts[1],
        wall_time=time.perf_counter() - t0,
        threshold=threshold,
    )


def start_box(
    cost: UpdateCost, start_range: float, optimum: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Box of the Latin-hypercube starts, dimensionless (in the units of ``cost.x_of``).

    Parameters scaled by their nominal get ``c (1 +- start_range)`` about the centre ``c``;
    absolute ones (``cost.is_factor``: dimensionless factors, a delay) ``c +- start_range (hi - lo)``
    within their own range ``[lo, hi]`` (:func:`~bayespelvis.update.equation_error.search_range`), or
    the whole range about the nominal. Everything stays within the cost's bounds.

    Parameters
    ----------
    cost : UpdateCost
    start_range : float
        Relative half-width, in (0, 1).
    optimum : (n_free,) ndarray, optional
        The centre (dimensionless); default: the nominal parameters (with ``cost.fixed`` for the others).

    Returns
    -------
    lower, upper : (n_free,) ndarray
    """
    span = np.array([search_range(cost.model, n) for n in cost.names]).reshape(-1, 2) / cost.scale[:, None]
    lo_abs, hi_abs = np.maximum(span[:, 0], cost.lower), np.minimum(span[:, 1], cost.upper)
    if optimum is None:
        c = cost.x_of(cost.fixed)
        lower = np.where(cost.is_factor, lo_abs, c * (1 - start_range))
        upper = np.where(cost.is_factor, hi_abs, c * (1 + start_range))
    else:
        c = np.asarray(optimum, dtype=float)
        # an optimum outside an absolute parameter's range (f_k = 2.9 against [0, 2]) centres the box on its edge
        c = np.where(cost.is_factor, np.clip(c, lo_abs, hi_abs), c)
        half = np.where(cost.is_factor, start_range * (hi_abs - lo_abs), start_range * np.abs(c))
        lower = np.where(cost.is_factor, np.maximum(c - half, lo_abs), c - half)
        upper = np.where(cost.is_factor, np.minimum(c + half, hi_abs), c + half)
    return np.maximum(lower, cost.lower), np.minimum(upper, cost.upper)


def global_search(
    model: PelvisModel,
    data: FRFData,
    version: str | Sequence[str] | None = None,
    *,
    n_starts: int = 8,
    start_range: float = 0.1,
    centre: str = "optimum",
    equation_error: bool = True,
    fixed: ArrayLike | None = None,
    rng: np.random.Generator | None = None,
    max_nfev: int = 400,
    cluster_tol: float = 1e-3,
    weights: tuple[float, float] | None = None,
    refine: int = 4,
    within_prior: bool = False,
) -> UpdateResult:
    """Global minimum of Eq. 6 and the distinct local optima around it.

    Parameters
    ----------
    model : PelvisModel
    data : FRFData
        Receptances on the updating grid (any grid works), one per model output.
    version : str or sequence of str, optional
        A version of the model file (default: its default version) or free parameter names.
        Free parameters (Section 3.3.1).
    n_starts : int
        Latin-hypercube starts after the equation-error start (one full fit each).
    start_range : float
        Half-width of the start box, relative to the centre (0.1: +-10 %); absolute
        parameters (factors, delays) get ``+-start_range`` of their range (:func:`start_box`).
    centre : {"optimum", "nominal"}
        Centre of the Latin-hypercube box: the equation-error optimum, or the
        nominal parameters of the model file (always used without the equation-error start).
    equation_error : bool
        Use the equation-error start (when the outputs observe every dof).
    fixed : (n_param,) array_like, optional
        Values of the parameters that are not free (default: nominal).
    rng : numpy.random.Generator, optional
        For the Latin hypercube (default: fresh entropy).
    max_nfev : int
        Budget of each local fit.
    cluster_tol : float
        End points closer than this (dimensionless, infinity norm) are one optimum.
    weights : (float, float), optional
        ``(a, b)`` of Eq. 6 (default: the model file's ``cost_weights``).
    refine : int
        At most this many iterations of the equation error whitened with the latest
        optimum (one full fit each), made while the previous one lowered the cost by
        more than 0.1 % and the cost is above round-off (1e-20 of the data's weighted
        energy: noise-free data fitted exactly). At the paper's noise the first one
        confirms the optimum; with 20-100 times more noise the basins lie within a few
        tens of % of each other and the iterations move between them.
    within_prior : bool
        Search within the priors' supports too (:class:`~bayespelvis.update.cost.UpdateCost`).

    Returns
    -------
    UpdateResult
        ``method="global"``; ``optima`` holds every distinct end point with its cost.
    """
    if not (isinstance(n_starts, int) and n_starts >= 0):
        raise ParameterError(f"n_starts must be an integer >= 0, got {n_starts!r}")
    if not 0 < start_range < 1:
        raise ParameterError(f"start_range must lie in (0, 1), got {start_range}")
    if centre not in _CENTRES:
        raise ParameterError(f"centre {centre!r} must be one of {_CENTRES}")
    if not (np.isfinite(cluster_tol) and cluster_tol > 0):
        raise ParameterError(f"cluster_tol must be a positive number, got {cluster_tol}")
    if not (isinstance(refine, int) and refine >= 0):
        raise ParameterError(f"refine must be an integer >= 0, got {refine!r}")
    use_ee = equation_error and equation_error_applicable(model)
    if not use_ee and n_starts == 0:
        raise ParameterError("n_starts is 0 and no equation-error start is available: nothing to search from")
    rng = np.random.default_rng() if rng is None else rng
    t0 = time.perf_counter()
    cost = UpdateCost(model, data, version, fixed=fixed, weights=weights, within_prior=within_prior)
    trials: list[Trial] = []
    fits: list[tuple[int, LocalFit]] = []
    if use_ee:
        est = equation_error_estimate(model, data, version, fixed=cost.fixed)
        x0 = cost.clip(cost.x_of(est.theta))
        f = local_fit(cost, x0, max_nfev=max_nfev)
        trials.append(Trial(0, "equation-error", x0, None, None, f))
        fits.append((0, f))
        zero = _NUMERICAL_ZERO * cost.data_cost
        best_ee = f
        for _ in range(refine):
            if best_ee.cost <= zero:
                break  # noise-free data fitted to round-off
            est = equation_error_estimate(model, data, version, fixed=cost.fixed, reference=best_ee.theta)
            x0 = cost.clip(cost.x_of(est.theta))
            f = local_fit(cost, x0, max_nfev=max_nfev)
            trials.append(Trial(len(trials), "equation-error (refined)", x0, None, None, f))
            fits.append((len(trials) - 1, f))
            improved = f.cost < best_ee.cost * (1 - 1e-3)
            best_ee = f if f.cost < best_ee.cost else best_ee
            if not improved:
                break
    if n_starts:
        about = min((f for _, f in fits), key=lambda f: f.cost).x if use_ee and centre == "optimum" else None
        for x0 in latin_hypercube(n_starts, *start_box(cost, start_range, about), rng):
            i = len(trials)
            f = local_fit(cost, x0, max_nfev=max_nfev)
            trials.append(Trial(i, "latin-hypercube", cost.clip(x0), None, None, f))
            fits.append((i, f))
    optima = cluster_optima(fits, cluster_tol)
    best = min((f for _, f in fits), key=lambda f: f.cost)
    return finish(cost, version_label(model, version), "global", best, optima, trials, t0, (0, 0), best.success)


def fit(
    model: PelvisModel,
    data: FRFData,
    version: str | Sequence[str] | None = None,
    *,
    n_starts: int = 4,
    rng: np.random.Generator | None = None,
    **options: object,
) -> UpdateResult:
    """The updated parameters of one data set: :func:`global_search` with a small safety net.

    Parameters
    ----------
    model : PelvisModel
    data : FRFData
    version : str or sequence of str, optional
        A version of the model file (default: its default version) or free parameter names.
    n_starts : int
        Latin-hypercube starts about the equation-error optimum (default 4).
    rng : numpy.random.Generator, optional
    **options
        Passed to :func:`global_search`.

    Returns
    -------
    UpdateResult
    """
    return global_search(model, data, version, n_starts=n_starts, rng=rng, **options)  # type: ignore[arg-type]
