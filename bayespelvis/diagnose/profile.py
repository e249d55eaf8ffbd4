"""Profile intervals of a refit's added parameters, where the Laplace Gaussian is not the posterior.

The Laplace SD of an added parameter is the width of the posterior's Gaussian at the MAP. Where the posterior
is skewed or curved (a resonator's frequency and damping trade along a bent ridge) it is not an interval: a 3.4 g
resonator at 121.2 Hz refitted at 40 x the paper's noise had ``f_res = 130.6 +- 2.25`` Hz (the truth -4.2 SD),
while its log posterior, maximised over the other 20 parameters at ``f_res = 121.2`` Hz, was only 2.1 nats below
the MAP (docs/diagnose.md, sixteenth session).

For each added parameter ``psi``, the **profile of the log posterior** ``p(psi) = max over the others of
log p(theta | D)`` (each value a local fit of the other parameters):

1. **Check** (one fit a side): the profile's drop at ``psi_hat -+ INTERVAL_SD`` Laplace SDs, each fit started on
   the Laplace Gaussian's own profile path (the others moved along their regression on ``psi``). Where the root
   ``sqrt(2 drop)`` is in ``[INTERVAL_SD - _ROOT_TOL, _GAUSSIAN_WIDTH INTERVAL_SD]`` on both sides (the crossing
   at most 10 % inside the Laplace end, or 3 % past it), the Laplace interval ``psi_hat -+ INTERVAL_SD sd``
   stands. (The drop along the path alone cannot tell: it bounds the profile's drop from above only.) A profile
   that is Gaussian to 3 SDs and then levels off passes: no finite set of fits rules that out.
2. Otherwise a **walk** on each side: steps of ``INTERVAL_SD`` SDs (doubled each time, up to the prior's bound)
   until the drop exceeds ``INTERVAL_SD^2 / 2`` nats, then the crossing by regula falsi in the root (linear in
   ``psi`` for a Gaussian), to within ``_ROOT_TOL``; by bisection where the posterior is ``-inf`` (or its fit
   fails), to the last point inside. A side not bracketed in ``_MAX_STEPS`` steps ends at its last point (a lower
   bound on its extent).
   ``INTERVAL_SD = 3``: the interval of the likelihood-ratio test at 99.73 %, ``chi2_1 = 9``.
3. For a parameter the screen held on a grid (a resonator's frequency), the profile is also evaluated at the
   grid's values past each end, outward, warm-started from the last (:func:`_scan`), whatever the check says: its
   posterior has a basin near each structural mode the resonator can couple to, and past the first crossing
   another can be inside again. The interval is then the hull of the basins inside (a 12.6 g resonator at 121 Hz,
   40 x noise: MAP on the prior's 550 Hz bound, a basin at 113 Hz 4.2 nats below it).

A profile point above the MAP by more than ``BETTER_NATS`` is a better basin that the refit missed; it is returned
(:attr:`Profile.better`), for the caller to refit from it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bayespelvis.bayes.posterior import Posterior
from bayespelvis.diagnose.select import INTERVAL_SD, ParameterInterval, Refit, map_fit
from bayespelvis.errors import BayespelvisError
from bayespelvis.frf.data import FRFData

__all__ = ["BETTER_NATS", "Profile", "profile_intervals"]

#: A profile point this far above the MAP (nats) is a better basin.
BETTER_NATS = 1.0
#: The check's root may exceed ``INTERVAL_SD`` by this factor (the crossing is then inside the Laplace end, the
#: interval at most 10 % too wide); below, by ``_ROOT_TOL`` only (an end past the Laplace one is not bounded).
_GAUSSIAN_WIDTH = 1.1
#: Steps of a side before it is given up as unbracketed (its last point is then the interval's end).
_MAX_STEPS = 6
#: Refinements of a crossing, and the tolerance on its root ``sqrt(2 drop)`` (0.1: the drop within 0.3 nats).
_MAX_REFINE = 6
_ROOT_TOL = 0.1
#: What a local fit or the posterior can raise on a point the model cannot take (a NaN likelihood, a singular
#: system, a solver's refusal): that profile keeps its Laplace interval.
_FIT_ERRORS = (BayespelvisError, np.linalg.LinAlgError, ValueError, FloatingPointError)

_Point = tuple[float, float, NDArray[np.float64]]  # value, root sqrt(2 drop), full vector at the profile there


@dataclass(frozen=True)
class Profile:
    """Intervals of a refit's added parameters.

    Attributes
    ----------
    intervals : dict of str to ParameterInterval
    better : (n_param,) ndarray or None
        Full parameter vector of a profile point above the MAP by more than ``BETTER_NATS`` (the best one).
    better_log_prob : float
        Its log posterior (NaN: none).
    n_fits : int
        Local fits the profiles took.
    fit_s : float
        The longest of them (seconds).
    """

    intervals: dict[str, ParameterInterval]
    better: NDArray[np.float64] | None = None
    better_log_prob: float = float("nan")
    n_fits: int = 0
    fit_s: float = 0.0


class _Stopped(Exception):
    """The time budget was spent before a profile's fit."""


class _Profiler:
    """The profile of one refit's posterior: ``drop(name, value, start)`` by a local fit of the other parameters."""

    def __init__(
        self, refit: Refit, data: FRFData, g: float, stop: Callable[[float], bool] | None, fit_s: float
    ) -> None:
        assert refit.posterior is not None and refit.posterior.prior is not None
        self.refit, self.data, self.g, self.stop = refit, data, g, stop
        self.post: Posterior = refit.posterior
        self.idx = refit.model.parameters.indices(refit.names)
        self.n_fits = 0
        self.fit_s = fit_s
        self.better: NDArray[np.float64] | None = None
        self.better_lp = float("nan")

    def drop(self, name: str, value: float, start: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        """MAP log posterior minus the profile's at ``name = value`` (``inf`` outside the posterior's support, or
        where the fit fails), and the full vector there.

        Raises ``_Stopped`` instead of fitting once ``stop(s)`` is true, ``s`` the longest fit so far (seconds).
        """
        if self.stop is not None and self.stop(self.fit_s):
            raise _Stopped
        r = self.refit
        t = start.copy()
        t[r.model.parameters.index(name)] = value
        others = tuple(n for n in r.names if n != name)
        started = time.monotonic()
        try:
            _, _, full = map_fit(r.model, self.data, others, t, self.g)
            lp = float(self.post.log_prob(self.post.to_x(full[self.idx])))
        except _FIT_ERRORS:  # a point the model cannot take (a NaN likelihood, a singular system): outside
            full, lp = start, -np.inf
        finally:
            self.fit_s = max(self.fit_s, time.monotonic() - started)
            self.n_fits += 1
        if lp > r.map.log_prob + BETTER_NATS and not lp <= self.better_lp:
            self.better, self.better_lp = full, lp
        return (r.map.log_prob - lp if np.isfinite(lp) else np.inf), full

    def path_start(self, i: int, t: float) -> NDArray[np.float64]:
        """The full vector ``t`` Laplace SDs of free parameter ``i`` along the Gaussian's profile path (the others
        on their regression on it), where a fit there starts."""
        res = self.refit.map
        cov = res.covariance
        full = self.refit.theta.copy()
        if np.isfinite(cov[i, i]) and cov[i, i] > 0 and np.all(np.isfinite(cov[:, i])):
            full[self.idx] = self.post.to_theta(res.x + t * cov[:, i] / np.sqrt(cov[i, i]))
        return full


def _root(drop: float) -> float:
    """``sqrt(2 drop)``: ``INTERVAL_SD`` at the interval's ends, linear in the parameter for a Gaussian."""
    return float(np.sqrt(2.0 * max(drop, 0.0)))


def _side(prof: _Profiler, name: str, sign: float, sd: float, bounds: tuple[float, float]) -> tuple[_Point, bool]:
    """The end of the interval on one side (``sign`` -1: below the MAP): where ``sqrt(2 drop)`` reaches
    ``INTERVAL_SD``, or the prior's bound; with the last profile point inside (a later fit's warm start). Or, when
    the first step (the check, ``INTERVAL_SD`` Laplace SDs out) finds the Gaussian's drop, that step, and True:
    the Laplace end stands on this side."""
    r0 = prof.refit
    i = r0.names.index(name)
    v0 = float(r0.theta[r0.model.parameters.index(name)])
    bound = bounds[0] if sign < 0 else bounds[1]
    inner: _Point = (v0, 0.0, r0.theta)
    if v0 == bound:
        return inner, False
    laplace_step = np.isfinite(sd) and sd > 0 and not abs(bound - v0) <= INTERVAL_SD * sd
    if laplace_step:
        step = INTERVAL_SD * sd
    elif np.isfinite(bound):
        step = abs(bound - v0)
    else:
        step = INTERVAL_SD * max(abs(v0), float(r0.posterior.scale[i]) if r0.posterior is not None else 1.0)
    start = prof.path_start(i, sign * INTERVAL_SD) if laplace_step else r0.theta
    for k in range(_MAX_STEPS):
        v = bound if abs(bound - inner[0]) <= step else inner[0] + sign * step
        d, t = prof.drop(name, v, start)
        r = _root(d)
        if k == 0 and laplace_step and INTERVAL_SD - _ROOT_TOL <= r <= INTERVAL_SD * _GAUSSIAN_WIDTH:
            return (v, r, t), True  # the Laplace end stands on this side
        if abs(r - INTERVAL_SD) <= _ROOT_TOL:
            return (v, r, t), False
        if r > INTERVAL_SD:
            return _crossing(prof, name, inner, (v, r)), False
        inner = (v, r, t)
        if v == bound:
            return inner, False
        start, step = t, 2.0 * step
    return inner, False


def _crossing(prof: _Profiler, name: str, inner: _Point, outer: tuple[float, float]) -> _Point:
    """The crossing of ``sqrt(2 drop) = INTERVAL_SD`` between a point inside and one outside: regula falsi in the
    root (Illinois), to within ``_ROOT_TOL`` of it or ``_MAX_REFINE`` fits (the last estimate then, the last point
    inside as its warm start). Where the outer root is infinite (the posterior's support ends, or the fits fail),
    bisection, and the last point inside (the bracket halved ``_MAX_REFINE`` times)."""
    (v_in, r_in, t_in), (v_out, r_out) = inner, outer
    side = 0  # which end was kept last (Illinois: halve the other end's excess when one end is kept twice)
    for _ in range(_MAX_REFINE):
        if np.isfinite(r_out):
            v = v_in + (v_out - v_in) * (INTERVAL_SD - r_in) / (r_out - r_in)
        else:
            v = 0.5 * (v_in + v_out)
        d, t = prof.drop(name, v, t_in)
        r = _root(d)
        if abs(r - INTERVAL_SD) <= _ROOT_TOL:
            return v, r, t
        if r > INTERVAL_SD:
            v_out, r_out = v, r
            if side == -1 and np.isfinite(r_out):
                r_in = INTERVAL_SD - 0.5 * (INTERVAL_SD - r_in)
            side = -1
        else:
            v_in, r_in, t_in = v, r, t
            if side == 1 and np.isfinite(r_out):
                r_out = INTERVAL_SD + 0.5 * (r_out - INTERVAL_SD)
            side = 1
    if not np.isfinite(r_out):  # an edge of the posterior's support: the last point inside
        return v_in, r_in, t_in
    return float(v_in + (v_out - v_in) * (INTERVAL_SD - r_in) / (r_out - r_in)), INTERVAL_SD, t_in


def _scan(prof: _Profiler, name: str, end: _Point, beyond: list[float]) -> float:
    """The side's end moved out to the last of the values ``beyond`` it (ordered outward, the prior's bound last)
    whose profile is inside, the crossing after it refined; ``end[0]`` when none is.

    The profile of a held-grid parameter is multimodal (a resonator couples to one structural mode or another):
    past the first crossing another basin can be inside again.
    """
    last: _Point | None = None
    after: tuple[float, float] | None = None
    t = end[2]
    for v in beyond:
        d, t = prof.drop(name, v, t)
        if _root(d) < INTERVAL_SD:
            last, after = (v, _root(d), t), None
        elif last is not None and after is None:
            after = (v, _root(d))
    if last is None:
        return end[0]
    return last[0] if after is None else _crossing(prof, name, last, after)[0]


def _beyond(grid: tuple[float, ...], end: float, bounds: tuple[float, float], sign: float) -> list[float]:
    """Grid values within the prior past ``end`` on the side ``sign``, outward, and the bound (where the grid does
    not reach it)."""
    bound = bounds[0] if sign < 0 else bounds[1]
    out = sorted((v for v in grid if sign * (v - end) > 0 and bounds[0] <= v <= bounds[1]), key=lambda v: sign * v)
    if np.isfinite(bound) and sign * (bound - end) > 0 and bound not in out:
        out.append(bound)
    return out


def _interval(
    prof: _Profiler, name: str, bounds: tuple[float, float], grid: tuple[float, ...] | None
) -> ParameterInterval:
    """One parameter's interval (module docstring): Laplace where the check holds on both sides and there is no
    held grid, else the walks' ends (the Laplace end on a side the check held), moved out over the grid's basins."""
    m, sd = prof.refit.added[name]
    laplace = ParameterInterval.laplace(m, sd, bounds)
    (lo, lo_gauss), (hi, hi_gauss) = (_side(prof, name, sign, sd, bounds) for sign in (-1.0, 1.0))
    if lo_gauss and hi_gauss and grid is None:
        return laplace
    lower = laplace.lower if lo_gauss else lo[0]
    upper = laplace.upper if hi_gauss else hi[0]
    if grid is not None:
        try:
            lower = _scan(prof, name, lo, _beyond(grid, lower, bounds, -1.0))
            upper = _scan(prof, name, hi, _beyond(grid, upper, bounds, 1.0))
        except _Stopped:  # the walks' interval, without the basins beyond it
            pass
    if (lower, upper) == (laplace.lower, laplace.upper):  # the check held and the grid added nothing
        return laplace
    return ParameterInterval(m, sd, min(lower, m), max(upper, m), "profile")


def profile_intervals(
    refit: Refit,
    data: FRFData,
    g: float,
    names: tuple[str, ...] | None = None,
    stop: Callable[[float], bool] | None = None,
    grids: Mapping[str, tuple[float, ...]] | None = None,
    fit_s: float = 0.0,
) -> Profile:
    """The ``INTERVAL_SD``-SD intervals of the refit's added parameters (module docstring).

    Parameters
    ----------
    refit : Refit
        A refit with its posterior (on ``data``).
    data : FRFData
        The refit's lines (the diagnosis lines).
    g : float
        Eq. 8's noise level of the refit.
    names : tuple of str, optional
        Parameters to take (default: every added one).
    stop : callable, optional
        ``stop(seconds)``, asked before each of the profiles' fits with the longest fit so far (what the next is
        expected to take); once true, the parameter being profiled and the rest keep their Laplace intervals (the
        time budget of ``workflows.diagnose``).
    grids : mapping of str to tuple of float, optional
        Values of a parameter (the screen's held grid: a resonator's frequencies) at which its profile is also
        evaluated past the ends the walk found (:func:`_scan`), for a profile with several basins; the interval is
        then the hull of the values inside.
    fit_s : float
        What the first fit is expected to take (seconds; ``stop``'s argument until a longer fit is measured).

    Returns
    -------
    Profile
        ``method`` of each interval: ``"laplace"`` (the check held, or the profile could not be taken) or
        ``"profile"``.
    """
    if refit.posterior is None or refit.posterior.prior is None:
        return Profile(dict(refit.intervals))
    prof = _Profiler(refit, data, g, stop, fit_s)
    out: dict[str, ParameterInterval] = {}
    for name in refit.added if names is None else names:
        bounds = refit.bounds(name)
        try:
            out[name] = _interval(prof, name, bounds, None if grids is None else grids.get(name))
        except (_Stopped, *_FIT_ERRORS):  # out of time, or a profile the fits cannot follow: Laplace, as before
            out[name] = ParameterInterval.laplace(*refit.added[name], bounds)
    return Profile(out, prof.better, prof.better_lp, prof.n_fits, prof.fit_s)
