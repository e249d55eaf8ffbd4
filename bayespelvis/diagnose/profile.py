"""Profile intervals of a refit's added parameters, where the Laplace Gaussian is not the posterior.

The Laplace SD of an added parameter is the width of the posterior's Gaussian at the MAP. Where the posterior
is skewed or curved (a resonator's frequency and damping trade along a bent ridge) it is not an interval: a 3.4 g
resonator at 121.2 Hz refitted at 40 x the paper's noise had ``f_res = 130.6 +- 2.25`` Hz (the truth -4.2 SD),
while its log posterior, maximised over the other 20 parameters at ``f_res = 121.2`` Hz, was only 2.1 nats below
the MAP (docs/diagnose.md, sixteenth session).

For each added parameter ``psi`` (index ``i``):

1. **Path check** (two evaluations of the log posterior): the Laplace Gaussian's own profile path, the MAP moved
   by ``t`` SDs of ``psi`` and the others along their regression on it, ``x(t) = x_hat + t C[:, i] / sqrt(C_ii)``,
   drops the Gaussian by ``t^2 / 2``. At ``t = +-PROFILE_SD`` the posterior's drop is compared with
   ``PROFILE_SD^2 / 2``; within the factor ``_PATH_TOLERANCE`` on both sides (a width within ~10 %) the Laplace
   interval ``psi_hat +- PROFILE_SD sd`` stands.
2. Otherwise the **profile of the log posterior** ``p(psi) = max over the others of log p(theta | D)``: on each side,
   steps of ``PROFILE_SD`` SDs (doubled each time, up to the prior's bound) until the drop exceeds
   ``PROFILE_SD^2 / 2`` nats, then the crossing by regula falsi in the root ``sqrt(2 drop)`` (linear in ``psi``
   for a Gaussian), to within ``_ROOT_TOL``. Each step is a local fit of the other parameters, warm-started from
   the last.
   ``PROFILE_SD = 3``: the interval of the likelihood-ratio test at 99.73 %, ``chi2_1 = 9``.
3. For a parameter the screen held on a grid (a resonator's frequency), the profile is also evaluated at the
   grid's values past each end, outward, warm-started from the last (:func:`_scan`): its posterior has a basin
   near each structural mode the resonator can couple to, and past the first crossing another can be inside
   again. The interval is then the hull of the basins inside (a 12.6 g resonator at 121 Hz, 40 x noise: MAP on the
   prior's 550 Hz bound, a basin at 113 Hz 4.2 nats below it).

A profile point above the MAP by more than ``BETTER_NATS`` is a better basin that the refit missed; it is returned
(:attr:`Profile.better`), for the caller to refit from it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bayespelvis.bayes.posterior import MapResult, Posterior
from bayespelvis.diagnose.select import ParameterInterval, Refit, map_fit
from bayespelvis.errors import BayespelvisError
from bayespelvis.frf.data import FRFData

__all__ = ["BETTER_NATS", "PROFILE_SD", "Profile", "profile_intervals"]

#: Interval half-width in SD equivalents (the likelihood-ratio interval of ``chi2_1 = PROFILE_SD^2``: 99.73 %).
PROFILE_SD = 3.0
#: A profile point this far above the MAP (nats) is a better basin.
BETTER_NATS = 1.0
#: The path check's drop may differ from the Gaussian's ``PROFILE_SD^2 / 2`` by this factor (width: its root).
_PATH_TOLERANCE = 1.21
#: Steps of a side before it is given up as unbracketed (its last point is then the interval's end).
_MAX_STEPS = 6
#: Refinements of a crossing, and the tolerance on its root ``sqrt(2 drop)`` (0.1: the drop within 0.3 nats).
_MAX_REFINE = 6
_ROOT_TOL = 0.1
_FIT_ERRORS = (BayespelvisError, np.linalg.LinAlgError, ValueError, FloatingPointError)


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
    """

    intervals: dict[str, ParameterInterval]
    better: NDArray[np.float64] | None = None
    better_log_prob: float = float("nan")
    n_fits: int = 0


class _Stopped(Exception):
    """The time budget was spent before a profile's fit."""


class _Profiler:
    """The profile of one refit's posterior: ``drop(name, value, start)`` by a local fit of the other parameters."""

    def __init__(self, refit: Refit, data: FRFData, g: float, stop: Callable[[], bool] | None = None) -> None:
        assert refit.posterior is not None and refit.posterior.prior is not None
        self.refit, self.data, self.g, self.stop = refit, data, g, stop
        self.post: Posterior = refit.posterior
        self.idx = refit.model.parameters.indices(refit.names)
        self.n_fits = 0
        self.better: NDArray[np.float64] | None = None
        self.better_lp = float("nan")

    def drop(self, name: str, value: float, start: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        """MAP log posterior minus the profile's at ``name = value``, and the full vector there.

        Raises ``_Stopped`` instead of fitting once ``stop()`` is true.
        """
        if self.stop is not None and self.stop():
            raise _Stopped
        r = self.refit
        t = start.copy()
        t[r.model.parameters.index(name)] = value
        others = tuple(n for n in r.names if n != name)
        _, _, full = map_fit(r.model, self.data, others, t, self.g)
        self.n_fits += 1
        lp = float(self.post.log_prob(self.post.to_x(full[self.idx])))
        if lp > r.map.log_prob + BETTER_NATS and not lp <= self.better_lp:
            self.better, self.better_lp = full, lp
        return r.map.log_prob - lp, full


def _path_drops(post: Posterior, res: MapResult, i: int) -> tuple[float, float]:
    """The posterior's drop (nats) at ``-+PROFILE_SD`` SDs of parameter ``i`` along the Laplace profile path."""
    c = res.covariance[:, i] / np.sqrt(res.covariance[i, i])
    pts = np.array([res.x - PROFILE_SD * c, res.x + PROFILE_SD * c])
    with np.errstate(invalid="ignore"):
        drops = res.log_prob - np.asarray(post.log_prob(pts), dtype=float)
    return float(drops[0]), float(drops[1])


def _gaussian(drops: tuple[float, float]) -> bool:
    target = 0.5 * PROFILE_SD**2
    return all(np.isfinite(d) and target / _PATH_TOLERANCE <= d <= target * _PATH_TOLERANCE for d in drops)


def _root(drop: float) -> float:
    return float(np.sqrt(2.0 * max(drop, 0.0)))


_Point = tuple[float, float, NDArray[np.float64]]  # value, root sqrt(2 drop), full vector at the profile there


def _side(
    prof: _Profiler, name: str, sign: float, sd: float, bounds: tuple[float, float], start: NDArray[np.float64]
) -> _Point:
    """The end of the interval on one side (``sign`` -1: below the MAP): where ``sqrt(2 drop)`` reaches
    ``PROFILE_SD``, or the prior's bound; with the last profile point inside (the next fit's warm start)."""
    lo, hi = bounds
    v0 = float(start[prof.refit.model.parameters.index(name)])
    bound = lo if sign < 0 else hi
    if not np.isfinite(sd) or sd <= 0 or (np.isfinite(bound) and abs(bound - v0) < 3 * sd):
        sd = abs(bound - v0) / PROFILE_SD if np.isfinite(bound) and bound != v0 else abs(v0) + 1.0
    inner: _Point = (v0, 0.0, start)
    if v0 == bound:
        return inner
    step = PROFILE_SD * sd
    for _ in range(_MAX_STEPS):
        v = float(np.clip(inner[0] + sign * step, lo, hi))
        d, t = prof.drop(name, v, inner[2])
        if _root(d) >= PROFILE_SD:
            return _crossing(prof, name, inner, (v, _root(d)))
        inner = (v, _root(d), t)
        if v == bound:
            return inner
        step *= 2.0
    return inner


def _crossing(prof: _Profiler, name: str, inner: _Point, outer: tuple[float, float]) -> _Point:
    """The crossing of ``sqrt(2 drop) = PROFILE_SD`` between a point inside and one outside: regula falsi in the
    root (Illinois), to within ``_ROOT_TOL`` of it or ``_MAX_REFINE`` fits; the point found (or the last inside)."""
    (v_in, r_in, t_in), (v_out, r_out) = inner, outer
    side = 0  # which end was kept last (Illinois: halve the other end's excess when one end is kept twice)
    for _ in range(_MAX_REFINE):
        v = v_in + (v_out - v_in) * (PROFILE_SD - r_in) / (r_out - r_in)
        d, t = prof.drop(name, v, t_in)
        r = _root(d)
        if abs(r - PROFILE_SD) <= _ROOT_TOL:
            return v, r, t
        if r > PROFILE_SD:
            v_out, r_out = v, r
            if side == -1:
                r_in = PROFILE_SD - 0.5 * (PROFILE_SD - r_in)
            side = -1
        else:
            v_in, r_in, t_in = v, r, t
            if side == 1:
                r_out = PROFILE_SD + 0.5 * (r_out - PROFILE_SD)
            side = 1
    return v_in, r_in, t_in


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
        if _root(d) < PROFILE_SD:
            last, after = (v, _root(d), t), None
        elif last is not None and after is None:
            after = (v, _root(d))
    if last is None:
        return end[0]
    return last[0] if after is None else _crossing(prof, name, last, after)[0]


def _beyond(grid: tuple[float, ...], end: float, bound: float, sign: float) -> list[float]:
    """Grid values past ``end`` on the side ``sign``, outward, and the bound (where the grid does not reach it)."""
    out = sorted((v for v in grid if sign * (v - end) > 0), key=lambda v: sign * v)
    if np.isfinite(bound) and sign * (bound - end) > 0 and bound not in out:
        out.append(bound)
    return out


def profile_intervals(
    refit: Refit,
    data: FRFData,
    g: float,
    names: tuple[str, ...] | None = None,
    stop: Callable[[], bool] | None = None,
    grids: Mapping[str, tuple[float, ...]] | None = None,
) -> Profile:
    """The ``PROFILE_SD``-SD intervals of the refit's added parameters (module docstring).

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
        Asked before each of the profiles' fits; once true, the parameter being profiled and the rest keep their
        Laplace intervals (the time budget of ``workflows.diagnose``).
    grids : mapping of str to tuple of float, optional
        Values of a parameter (the screen's held grid: a resonator's frequencies) at which its profile is also
        evaluated past the ends the walk found (:func:`_scan`), for a profile with several basins; the interval is
        then the hull of the values inside.

    Returns
    -------
    Profile
        ``method`` of each interval: ``"laplace"`` (the path check held, or not profiled) or ``"profile"``.
    """
    if refit.posterior is None or refit.posterior.prior is None:
        return Profile(dict(refit.intervals))
    prof = _Profiler(refit, data, g, stop)
    post, res, prior = refit.posterior, refit.map, refit.posterior.prior
    out: dict[str, ParameterInterval] = {}
    grids = {} if grids is None else grids
    for name in refit.added if names is None else names:
        i = refit.names.index(name)
        m, sd = refit.added[name]
        bounds = (float(prior.lower[i]), float(prior.upper[i]))
        laplace = ParameterInterval.laplace(m, sd, bounds, PROFILE_SD)
        if _gaussian(_path_drops(post, res, i)):
            out[name] = laplace
            continue
        try:
            ends = [_side(prof, name, sign, sd, bounds, refit.theta) for sign in (-1.0, 1.0)]
        except (_Stopped, *_FIT_ERRORS):  # out of time, or a profile the fits cannot follow: Laplace, as before
            out[name] = laplace
            continue
        lower, upper = ends[0][0], ends[1][0]
        if name in grids:
            try:
                lower = _scan(prof, name, ends[0], _beyond(grids[name], lower, bounds[0], -1.0))
                upper = _scan(prof, name, ends[1], _beyond(grids[name], upper, bounds[1], 1.0))
            except (_Stopped, *_FIT_ERRORS):  # the walk's interval, without the basins beyond it
                pass
        out[name] = ParameterInterval(m, sd, min(lower, m), max(upper, m), "profile")
    return Profile(out, prof.better, prof.better_lp, prof.n_fits)
