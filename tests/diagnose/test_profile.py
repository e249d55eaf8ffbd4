"""Profile intervals of added parameters (diagnose/profile.py) against posteriors whose profile is known exactly.

The posterior ``log p(a, psi) = -(a - b psi^2)^2 / (2 s_a^2) + h(psi)`` has the profile ``h`` (the other
parameter at ``a = b psi^2``), a ridge bent by ``b``. ``h`` is Gaussian in ``log psi``: the Laplace interval of
``psi`` is ``psi0 (1 -+ 3 tau)``, the profile's 99.73 % interval ``psi0 exp(-+3 tau)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from bayespelvis.bayes.posterior import MapResult
from bayespelvis.diagnose import profile
from bayespelvis.diagnose.select import ParameterInterval, Refit
from bayespelvis.workflows.diagnose import _parameter_json

PSI0, TAU, S_A = 2.0, 0.3, 0.05
#: The ends are found to within 0.1 of the root sqrt(2 drop) = 3: relative error of an end (tau = 0.3: 1 %).
END_RTOL = 0.02
#: An edge of the support is found by bisection to the last point inside: its bracket (up to 6 SDs) / 2^6.
EDGE_ABS = 6 * TAU * PSI0 / 2**6


@dataclass
class _Prior:
    lower: np.ndarray
    upper: np.ndarray


class _Params:
    names = ("a", "psi")

    def index(self, name: str) -> int:
        return self.names.index(name)

    def indices(self, names: tuple[str, ...]) -> np.ndarray:
        return np.array([self.index(n) for n in names])


@dataclass
class _Model:
    parameters: _Params


class _Posterior:
    """``log p`` of the module docstring, ``h`` Gaussian in ``log psi`` plus an optional second mode."""

    scale = np.ones(2)

    def __init__(self, b: float, upper: float = 50.0, second: tuple[float, float] | None = None) -> None:
        self.b, self.second = b, second
        self.prior = _Prior(np.array([-1e3, 0.05]), np.array([1e3, upper]))

    def h(self, psi: np.ndarray) -> np.ndarray:
        out = -0.5 * (np.log(psi / PSI0) / TAU) ** 2
        if self.second is not None:  # a second mode at psi_2, `height` nats above the first
            where, height = self.second
            out = np.maximum(out, height - 0.5 * ((psi - where) / 0.1) ** 2)
        return out

    def to_x(self, theta):
        return np.asarray(theta, dtype=float)

    def to_theta(self, x):
        return np.asarray(x, dtype=float)

    def log_prob(self, x):
        xb = np.atleast_2d(x)
        a, psi = xb[:, 0], xb[:, 1]
        inside = (psi >= self.prior.lower[1]) & (psi <= self.prior.upper[1])
        with np.errstate(invalid="ignore", divide="ignore"):
            lp = np.where(inside, -0.5 * ((a - self.b * psi**2) / S_A) ** 2 + self.h(np.abs(psi)), -np.inf)
        return lp if np.ndim(x) == 2 else lp[0]


def _refit(post: _Posterior) -> Refit:
    """The MAP at ``(b psi0^2, psi0)`` with the Laplace covariance of ``log p`` there."""
    b = post.b
    h_aa, h_ap = 1 / S_A**2, -2 * b * PSI0 / S_A**2
    h_pp = 4 * b**2 * PSI0**2 / S_A**2 + 1 / (TAU * PSI0) ** 2
    cov = np.linalg.inv([[h_aa, h_ap], [h_ap, h_pp]])
    theta = np.array([b * PSI0**2, PSI0])
    res = MapResult(theta, theta, float(post.log_prob(theta)), cov, True, "", 0)
    added = {"psi": (PSI0, float(np.sqrt(cov[1, 1])))}
    return Refit(None, _Model(_Params()), ("a", "psi"), res, theta, 0.0, 0.0, added, 1, posterior=post)  # type: ignore[arg-type]


@pytest.fixture
def exact_fit(monkeypatch):
    """``map_fit`` of the other parameter: ``a = b psi^2`` exactly."""
    calls = []

    def fit(model, data, names, theta, g):
        assert names == ("a",)
        full = theta.copy()
        full[0] = fit.post.b * full[1] ** 2
        calls.append(full[1])
        return None, None, full

    monkeypatch.setattr(profile, "map_fit", fit)
    fit.calls = calls
    return fit


def test_laplace_sd_of_the_test_posterior_is_tau_psi0(exact_fit):
    """The fixture's Laplace SD is that of ``h`` alone (the ridge's curvature does not narrow it)."""
    assert _refit(_Posterior(b=3.0)).added["psi"][1] == pytest.approx(TAU * PSI0, rel=1e-9)


@pytest.mark.parametrize("b", [0.0, 3.0])
def test_a_skewed_profile_gets_its_exact_likelihood_ratio_interval(exact_fit, b):
    """Straight (b = 0) or bent ridge: the interval is ``psi0 exp(-+3 tau)``, not Laplace's ``psi0 (1 -+ 3 tau)``."""
    post = _Posterior(b)
    exact_fit.post = post
    got = profile.profile_intervals(_refit(post), None, 1.0)  # type: ignore[arg-type]
    iv = got.intervals["psi"]
    assert iv.method == "profile"
    assert iv.lower == pytest.approx(PSI0 * np.exp(-3 * TAU), rel=END_RTOL)
    assert iv.upper == pytest.approx(PSI0 * np.exp(3 * TAU), rel=END_RTOL)
    assert iv.mean - 3 * iv.sd == pytest.approx(iv.lower) and iv.mean + 3 * iv.sd == pytest.approx(iv.upper)
    assert iv.map == PSI0 and got.better is None
    assert got.n_fits == len(exact_fit.calls) <= 2 * (profile._MAX_STEPS + profile._MAX_REFINE)


def test_a_gaussian_posterior_keeps_its_laplace_interval_after_one_check_a_side(exact_fit, monkeypatch):
    """Where the profile's drop 3 SDs out is the Gaussian's on both sides (``h`` quadratic in ``psi``), the Laplace
    interval stands after one fit a side."""
    post = _Posterior(0.0)
    monkeypatch.setattr(post, "h", lambda psi: -0.5 * ((psi - PSI0) / (TAU * PSI0)) ** 2)
    exact_fit.post = post
    got = profile.profile_intervals(_refit(post), None, 1.0)  # type: ignore[arg-type]
    iv = got.intervals["psi"]
    assert (iv.method, got.n_fits) == ("laplace", 2)
    assert (iv.lower, iv.upper) == pytest.approx((PSI0 * (1 - 3 * TAU), PSI0 * (1 + 3 * TAU)))


def test_a_ridge_whose_path_drop_looks_gaussian_is_profiled(exact_fit, monkeypatch):
    """A bent ridge (b = 0.0345) along which ``h`` levels off at 2.2 nats: the straight Laplace path drops ~4.4
    nats 3 SDs out (the penalty for leaving the ridge), as a Gaussian would, but the profile never drops 4.5
    nats: the interval is the prior's support (review of the sixteenth session)."""
    post = _Posterior(0.0345)
    level = 2.2
    monkeypatch.setattr(
        post, "h", lambda psi: -level * (1 - np.exp(-((psi - PSI0) ** 2) / (2 * level * (TAU * PSI0) ** 2)))
    )
    exact_fit.post = post
    r = _refit(post)
    c = r.map.covariance[:, 1] / np.sqrt(r.map.covariance[1, 1])
    path = r.map.log_prob - post.log_prob(np.array([r.map.x - 3 * c, r.map.x + 3 * c]))
    gaussian_drop = (4.5 / profile._GAUSSIAN_WIDTH**2, 4.5 * profile._GAUSSIAN_WIDTH**2)
    assert np.all((path > gaussian_drop[0]) & (path < gaussian_drop[1]))  # a check along the path alone would pass
    iv = profile.profile_intervals(r, None, 1.0).intervals["psi"]  # type: ignore[arg-type]
    assert iv.method == "profile" and (iv.lower, iv.upper) == (0.05, 50.0)


def test_a_posterior_that_is_minus_infinity_past_a_point_gets_its_edge_by_bisection(exact_fit, monkeypatch):
    """``log p = -inf`` above psi = 4 (inside the prior; an infinite residual): the upper end is found by
    bisection to within the root's tolerance, not stuck at the last finite point."""
    post = _Posterior(0.0)
    real = post.h
    monkeypatch.setattr(post, "h", lambda psi: np.where(np.abs(psi) > 4.0, -np.inf, real(psi)))
    exact_fit.post = post
    iv = profile.profile_intervals(_refit(post), None, 1.0).intervals["psi"]  # type: ignore[arg-type]
    assert 4.0 - EDGE_ABS <= iv.upper <= 4.0  # the last point inside


def test_an_interval_reaching_the_prior_bound_ends_on_it(exact_fit):
    """The prior's upper bound (3, inside ``psi0 exp(3 tau) = 4.9``) is the interval's upper end."""
    post = _Posterior(0.0, upper=3.0)
    exact_fit.post = post
    iv = profile.profile_intervals(_refit(post), None, 1.0).intervals["psi"]  # type: ignore[arg-type]
    assert iv.upper == 3.0
    assert iv.lower == pytest.approx(PSI0 * np.exp(-3 * TAU), rel=END_RTOL)


def test_a_profile_point_above_the_map_is_returned_as_a_better_basin(exact_fit):
    """A second mode 5 nats higher at psi = 2.5 (the first step up lands on its flank): returned for a refit."""
    post = _Posterior(0.0, second=(2.0 + 3 * TAU * PSI0 - 0.05, 5.0))
    exact_fit.post = post
    got = profile.profile_intervals(_refit(post), None, 1.0)  # type: ignore[arg-type]
    assert got.better is not None
    assert got.better_log_prob > _refit(post).map.log_prob + profile.BETTER_NATS


def test_a_second_basin_on_the_held_grid_extends_the_interval_to_it(exact_fit):
    """A second mode at psi = 20, 2 nats below the MAP (inside the 4.5-nat drop), beyond the walk's upper end
    (4.9): the grid scan finds it, and the upper end is its crossing (20 + 0.1 sqrt(5) = 20.22) or the grid point
    inside before it; without the grid the interval stops at the first crossing."""
    post = _Posterior(0.0, second=(20.0, -2.0))
    exact_fit.post = post
    alone = profile.profile_intervals(_refit(post), None, 1.0).intervals["psi"]  # type: ignore[arg-type]
    assert alone.upper == pytest.approx(PSI0 * np.exp(3 * TAU), rel=END_RTOL)
    grid = {"psi": (1.0, 5.0, 10.0, 20.0, 40.0)}
    iv = profile.profile_intervals(_refit(post), None, 1.0, grids=grid).intervals["psi"]  # type: ignore[arg-type]
    assert 20.0 <= iv.upper <= 20.0 + 0.1 * np.sqrt(5.0) * 1.01
    assert iv.lower == pytest.approx(PSI0 * np.exp(-3 * TAU), rel=END_RTOL)  # grid values below: all outside


def test_a_held_grid_is_scanned_even_where_the_check_holds(exact_fit, monkeypatch):
    """A Gaussian profile (the check holds on both sides) with a second basin at psi = 20, 2 nats below the MAP:
    the grid finds it all the same (before the review the check's Laplace interval was kept)."""
    post = _Posterior(0.0)
    monkeypatch.setattr(
        post,
        "h",
        lambda psi: np.maximum(-0.5 * ((psi - PSI0) / (TAU * PSI0)) ** 2, -2.0 - 0.5 * ((psi - 20.0) / 0.1) ** 2),
    )
    exact_fit.post = post
    grid = {"psi": (1.0, 5.0, 10.0, 20.0, 40.0)}
    iv = profile.profile_intervals(_refit(post), None, 1.0, grids=grid).intervals["psi"]  # type: ignore[arg-type]
    assert iv.method == "profile" and iv.lower == pytest.approx(PSI0 * (1 - 3 * TAU))
    assert iv.upper == pytest.approx(20.0 + 0.1 * np.sqrt(5.0), rel=END_RTOL)


def test_a_point_whose_fit_fails_is_outside(exact_fit, monkeypatch):
    """The fit fails (a ParameterError: a NaN likelihood) above psi = 4: those points are outside, the walk's
    interval below them is kept, not replaced by the Laplace one."""
    from bayespelvis.errors import ParameterError

    post = _Posterior(0.0)
    exact_fit.post = post
    inner = profile.map_fit

    def failing(model, data, names, theta, g):
        if theta[1] > 4.0:
            raise ParameterError("log-likelihood is NaN at psi=...")
        return inner(model, data, names, theta, g)

    monkeypatch.setattr(profile, "map_fit", failing)
    iv = profile.profile_intervals(_refit(post), None, 1.0).intervals["psi"]  # type: ignore[arg-type]
    assert iv.method == "profile" and 3.8 < iv.upper <= 4.0
    assert iv.lower == pytest.approx(PSI0 * np.exp(-3 * TAU), rel=END_RTOL)


@pytest.mark.parametrize("fits_before_stop", [0, 2])
def test_a_stop_leaves_the_laplace_interval(exact_fit, fits_before_stop):
    """The time budget spent (``stop(seconds)`` true) before the first fit or during the profile: no further fit,
    the Laplace interval cut to the prior."""
    post = _Posterior(3.0)
    exact_fit.post = post
    got = profile.profile_intervals(
        _refit(post),
        None,  # type: ignore[arg-type]
        1.0,
        stop=lambda expected_s: len(exact_fit.calls) >= fits_before_stop,
    )
    assert (got.intervals["psi"].method, got.n_fits) == ("laplace", fits_before_stop)
    assert got.intervals["psi"].lower == pytest.approx(max(PSI0 * (1 - 3 * TAU), 0.05))


def test_json_mean_and_sd_span_the_interval_and_carry_the_map():
    """``--json``: ``mean -+ 3 sd`` is ``interval_99_7``; the MAP and the Laplace SD are there as well."""
    post = _Posterior(0.0)
    r = _refit(post)
    iv = ParameterInterval(PSI0, 0.6, 0.8, 4.9, "profile")
    js = _parameter_json(Refit(**{**r.__dict__, "intervals": {"psi": iv}}), "psi")
    assert js["interval_99_7"] == [0.8, 4.9] and js["interval_method"] == "profile"
    assert (js["mean"] - 3 * js["sd"], js["mean"] + 3 * js["sd"]) == pytest.approx((0.8, 4.9))
    assert (js["map"], js["laplace_sd"]) == (PSI0, 0.6)
    plain = _parameter_json(r, "psi")  # no interval taken: the Laplace one, cut to the prior
    assert (plain["mean"], plain["sd"], plain["interval_method"]) == (PSI0, r.added["psi"][1], "laplace")
    assert plain["interval_99_7"][0] == pytest.approx(max(PSI0 - 3 * r.added["psi"][1], 0.05))


def test_beyond_takes_the_grid_values_inside_the_prior_outward_and_the_bound():
    grid = (0.01, 1.0, 3.0, 5.0, 20.0, 60.0)
    assert profile._beyond(grid, 2.0, (0.05, 50.0), -1.0) == [1.0, 0.05]
    assert profile._beyond(grid, 4.0, (0.05, 50.0), 1.0) == [5.0, 20.0, 50.0]
    assert profile._beyond(grid, 50.0, (0.05, 50.0), 1.0) == []


def test_held_grids_are_the_resonator_frequencies_at_its_own_point_and_direction(model):
    """A resonator's grid: the 14 screened frequencies of the same point and direction (not those of the others);
    a power law's: its two exponents; a sensor mass: none."""
    from types import SimpleNamespace

    from bayespelvis.diagnose.candidates import library
    from bayespelvis.workflows.diagnose import _held_grids

    lib = library(model)
    scr = SimpleNamespace(candidates=lib)
    res = next(c for c in lib if c.family == "attached_resonator" and c.label.startswith("ilium_L.p2.y,"))
    grid = _held_grids(scr, res)  # type: ignore[arg-type]
    assert list(grid) == ["f_res"] and len(grid["f_res"]) == 14
    assert grid["f_res"][0] == pytest.approx(5.0) and grid["f_res"][-1] == pytest.approx(500.0)
    law = next(c for c in lib if c.family == "stiffness_frequency_law")
    assert _held_grids(scr, law) == {"a_power": (0.5, 2.0)}  # type: ignore[arg-type]
    assert _held_grids(scr, next(c for c in lib if c.family == "sensor_mass")) == {}  # type: ignore[arg-type]
