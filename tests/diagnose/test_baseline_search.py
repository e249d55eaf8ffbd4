"""The baseline fit of ``diagnose``: the lines about the resonance peaks, and the basin it reaches at high noise."""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.diagnose.baseline import baseline_state, peak_lines
from bayespelvis.frf.data import FRFData, simulate
from bayespelvis.update.cost import UpdateCost
from bayespelvis.update.local import local_fit
from bayespelvis.update.search import fit
from bayespelvis.workflows.diagnose import (
    DiagnoseSettings,
    _at_prior_bound,
    _first_fit,
    _mode_hops,
    _next_move,
    _peak_data,
    _peak_fit,
    _pool,
    select_lines,
)
from tests.conftest import specimen

#: The 40 x noise of docs/diagnose.md: g = 2e-4 max|alpha|.
NOISE_40X = 2e-4
#: Eq. 6 at the baseline fit above the oracle's (relative): chi^2 ~160 of ~32000 on 579 lines at 40 x noise, under
#: half the omnibus statistic's SD (~360).
BASIN_COST_TOL = 5e-3
#: A hopped fit against the oracle's, nats (the hops keep a fit that beats the start by more than 1 nat).
HOP_NATS = 1.0


def _sdof_data(peaks_hz, heights, f):
    """Three FRFs of a sum of lightly damped single modes (one height each), 1 % damping."""
    h = sum(a / (1 - (f / p) ** 2 + 0.02j * f / p) for p, a in zip(peaks_hz, heights, strict=True))
    hh = np.vstack([h, 0.5 * h, 0.25 * h])
    n = np.arange(3)
    return FRFData(f, hh, labels=("a", "b", "c"), response_nodes=n, response_dirs=n)


def test_peak_lines_are_the_lines_about_the_most_prominent_peaks():
    f = np.arange(1.0, 200.0, 0.5)
    data = _sdof_data((20.0, 80.0, 150.0), (1.0, 1e-3, 1e-1), f)
    k = [int(np.argmin(np.abs(f - p))) for p in (20.0, 80.0, 150.0)]
    two = peak_lines(data, 2, 3)
    assert set(two) == set(range(k[0] - 3, k[0] + 4)) | set(range(k[2] - 3, k[2] + 4))
    # the noise floor leaves out a peak whose power is below twice the noise's
    floor = np.sqrt(np.sum(np.abs(data.H[:, k[2]]) ** 2) / (2 * data.n_out)) * 1.01
    assert set(peak_lines(data, 3, 0, noise=floor)) == {k[0]}
    # a peak at the edge is clipped to the data; no peak: no lines
    assert peak_lines(_sdof_data((1.5,), (1.0,), f), 5, 4).tolist() == list(range(6))
    flat = FRFData(
        f, np.ones((2, f.size), complex), labels=("a", "b"), response_nodes=np.arange(2), response_dirs=np.arange(2)
    )
    assert peak_lines(flat, 5, 4).size == 0


@pytest.mark.slow
def test_the_search_with_the_peak_lines_reaches_the_truths_basin_at_40x_noise(model):
    """docs/diagnose.md, "Two changes of 2026-12-17": recording ``clean_001`` (case 1) of the benchmark, defaults.

    The single search on every k-th line (579 lines) stops far from the optimum next to the truth (the oracle: a
    local fit started at the specimen's own values; measured +0.18, chi^2 +5970); the second search, with the
    lines about the peaks (the better of its two searches: alone, and with the diagnosis lines), reaches it
    (+0.00019; +0.0034 on the core that searched the peak lines with the diagnosis lines alone).
    """
    from bayespelvis.model.cases import get_case
    from bayespelvis.model.specimens import draw_specimen

    rng = np.random.default_rng([20261216, 1])
    truth = get_case(1).theta(model, draw_specimen(model, rng, 0.15))
    rec = simulate(model, truth, "modal", noise=True, rng=rng, noise_factor=NOISE_40X)
    s = DiagnoseSettings()
    data = select_lines(rec, s.max_lines)
    names = model.free_parameters()
    cost = UpdateCost(model, data, names, weights=(1.0, 1.0), within_prior=True)
    oracle = local_fit(cost, cost.clip(cost.x_of(truth))).cost
    first = _first_fit(model, data, names, s)
    single = cost.cost_theta(first)
    second = _peak_fit(model, _peak_data(model, rec, data, float(rec.noise_g)), data, names, float(rec.noise_g), first)
    assert second is not None  # the second search found a lower cost
    both = cost.cost_theta(second)
    print(f"Eq. 6 / oracle - 1: single search {single / oracle - 1:+.5f}, with the peak lines {both / oracle - 1:+.5f}")
    assert single / oracle - 1 > 10 * BASIN_COST_TOL  # the premise: the single search is stuck
    assert both / oracle - 1 < BASIN_COST_TOL


def test_the_second_search_runs_on_the_peak_lines_alone_and_with_the_diagnosis_lines(model, monkeypatch):
    """Two searches: on the peak lines alone (no every-k-th line between a sharp mode and its peak, ``_peak_fit``)
    and on them with the diagnosis lines; each optimum is polished on the diagnosis lines."""
    import bayespelvis.update.search as search

    calls = []
    real = search.fit

    def recorded(model, data, *args, **kwargs):
        calls.append((data.frequency_hz, kwargs.get("within_prior")))
        return real(model, data, *args, **kwargs)

    monkeypatch.setattr(search, "fit", recorded)
    truth = specimen(model, 7, seed=5)
    rec = simulate(model, truth, "modal", noise=True, rng=np.random.default_rng(6))
    s = DiagnoseSettings(max_lines=60)
    data = select_lines(rec, s.max_lines)
    names = model.free_parameters()
    first = _first_fit(model, data, names, s)
    n_first = len(calls)
    # the updating search, and the search within the priors only if it ended outside them
    assert n_first in (1, 2) and all(np.array_equal(c[0], data.frequency_hz) for c in calls)
    assert not calls[0][1] and all(c[1] for c in calls[1:])
    second = _peak_fit(model, _peak_data(model, rec, data, float(rec.noise_g)), data, names, float(rec.noise_g), first)
    peaks = rec.frequency_hz[peak_lines(rec, model.n_dof, 12, rec.noise_g)]
    assert len(calls) == n_first + 2  # one equation-error search per line set
    searched = [c[0] for c in calls[n_first:]]
    both = np.union1d(data.frequency_hz, peaks)
    assert any(np.array_equal(f, peaks) for f in searched) and any(np.array_equal(f, both) for f in searched)
    assert all(np.array_equal(f, peaks) or np.array_equal(f, both) for f in searched)
    assert not np.all(np.isin(peaks, data.frequency_hz))
    calls = calls[n_first:]
    # the second search sees each mode's peak: a few lines within the half-power band of the truth's modes
    from bayespelvis.modal.fixed_point import fixed_point_modes

    poles = fixed_point_modes(model, truth).poles
    f_r, bw = np.abs(poles) / (2 * np.pi), -poles.real / np.pi
    seen = [np.any(np.abs(calls[0][0] - f) <= max(b, 0.05)) for f, b in zip(f_r, bw, strict=True)]
    assert sum(seen) >= 16, f"modes with a line in their half-power band: {sum(seen)} of 18"
    # its answer: a lower cost on the diagnosis lines, or None
    cost = UpdateCost(model, data, names, weights=(1.0, 1.0), within_prior=True)
    assert second is None or cost.cost_theta(second) < cost.cost_theta(first)


@pytest.mark.parametrize("order", ["alone better", "with the diagnosis lines better", "neither better"])
def test_the_second_search_keeps_the_better_of_its_two_searches(model, monkeypatch, order):
    """``_peak_fit`` with both searches and the polish replaced: the lower cost on the diagnosis lines is kept
    when it beats the first fit by more than 1 nat, whichever line set found it; else None."""
    from types import SimpleNamespace

    import bayespelvis.update.local as local
    import bayespelvis.update.search as search

    truth = specimen(model, 7, seed=5)
    rec = simulate(model, truth, "modal", noise=True, rng=np.random.default_rng(6))
    data = select_lines(rec, 60)
    names = model.free_parameters()
    lines = _peak_data(model, rec, data, float(rec.noise_g))
    assert lines is not None
    stiff = [i for i, k in enumerate(model.parameters.kinds) if k == "stiffness"]
    off = truth.copy()
    off[stiff] *= 1.1  # the first fit: a worse basin
    worse = truth.copy()
    worse[stiff] *= 1.2
    found = {
        "alone better": (truth, worse),
        "with the diagnosis lines better": (worse, truth),
        "neither better": (worse, off),
    }[order]
    by_lines = {lines[0].frequency_hz.size: found[0], lines[1].frequency_hz.size: found[1]}
    monkeypatch.setattr(search, "fit", lambda m, d, n, **kw: SimpleNamespace(theta=by_lines[d.frequency_hz.size]))
    monkeypatch.setattr(local, "local_fit", lambda c, x: SimpleNamespace(theta=c.theta(x), cost=c.cost(x)))
    out = _peak_fit(model, lines, data, names, float(rec.noise_g), off)
    if order == "neither better":
        assert out is None
    else:
        np.testing.assert_allclose(out, truth, rtol=1e-12)


def test_a_fit_within_the_priors_stays_in_their_supports(model):
    """Data of a specimen far outside the priors (every stiffness at 1.6 x nominal, the priors' bound 1.3 x): the
    search within the priors ends on their bounds, the plain search beyond them."""
    from bayespelvis.bayes.priors import model_prior

    names = model.free_parameters()
    truth = specimen(model, 7, seed=8)
    stiff = [i for i, n in enumerate(model.parameters.names) if model.parameters.kinds[i] == "stiffness"]
    truth[stiff] = 1.6 * model.parameters.nominal[stiff]
    rec = select_lines(simulate(model, truth, "modal", noise=True, rng=np.random.default_rng(9)), 120)
    prior = model_prior(model, names)
    idx = model.parameters.indices(names)
    full = fit(model, rec, names, n_starts=0, weights=(1.0, 1.0), within_prior=True).theta
    inside = full[idx]
    plain = fit(model, rec, names, n_starts=0, weights=(1.0, 1.0)).theta[idx]
    assert np.all((inside >= prior.lower) & (inside <= prior.upper))
    assert np.any(plain > prior.upper)
    # the diagnosis reports the parameters its baseline holds on a bound: stiffnesses at the upper one (and masses
    # that the fit lowers instead), each at a bound of its prior
    held = _at_prior_bound(baseline_state(model, rec, full, names, float(rec.noise_g)))
    value = {n: full[model.parameters.index(n)] for n in held}
    width = {n: prior.upper[names.index(n)] - prior.lower[names.index(n)] for n in held}
    at_upper = {n for n in held if abs(value[n] - prior.upper[names.index(n)]) <= 1e-6 * width[n]}
    at_lower = {n for n in held if abs(value[n] - prior.lower[names.index(n)]) <= 1e-6 * width[n]}
    assert at_upper | at_lower == set(held)
    assert all(prior.lower[names.index(n)] != 0.0 for n in at_lower)  # a physical zero is no prior's bound
    assert any(model.parameters.kinds[model.parameters.index(n)] == "stiffness" for n in at_upper)
    cost = UpdateCost(model, rec, names, within_prior=True)
    lo, hi = cost.bounds
    assert np.allclose(np.maximum(lo * cost.scale, prior.lower), lo * cost.scale)
    assert np.all(hi * cost.scale <= prior.upper * (1 + 1e-12))


@pytest.mark.parametrize(
    ("modes", "peaks", "tried", "move"),
    [
        ([100.0, 200.0, 300.0], [210.0], [], (200.0, 210.0)),  # the nearer neighbour first
        ([100.0, 200.0, 300.0], [290.0, 210.0], [], (300.0, 290.0)),  # peaks in the order given
        ([100.0, 200.0, 300.0], [210.0], [(200.0, 210.0)], None),  # tried; 300 Hz is 43 % off: out of reach
        ([100.0, 200.0, 220.0], [210.0], [(200.0, 210.0)], (220.0, 210.0)),  # then the neighbour on the other side
        ([100.0, 200.0, 300.0], [200.1], [], None),  # within 4 lines of a mode: its local fit reaches it
        ([4.93, 200.0], [4.95], [], None),  # a low mode's peak line, 0.4 % but one line off
        ([100.0, 200.0, 300.0], [250.0], [], None),  # 20 % from both
        ([], [250.0], [], None),
        ([100.0], [], [], None),
    ],
)
def test_the_next_hop_moves_a_neighbouring_mode_onto_an_untried_peak(modes, peaks, tried, move):
    assert _next_move(np.array(modes), np.array(peaks), 0.05, list(tried)) == move


def test_mode_hops_bring_a_fit_with_an_upper_mode_in_a_wrong_basin_back_to_the_oracle(model):
    """40 x noise: the oracle's fit with mode 14 moved 5 % up and fitted again stays 95 nats above the oracle
    (a wrong basin); the hops (PolyMAX's poles, then the residual peaks) end within 1 nat of it."""
    from bayespelvis.update.hops import mode_frequencies, move_modes

    truth = specimen(model, 7, seed=5)
    rec = simulate(model, truth, "modal", noise=True, rng=np.random.default_rng(3), noise_factor=NOISE_40X)
    data = select_lines(rec, 150)
    names = model.free_parameters()
    g = float(rec.noise_g)
    cost = UpdateCost(model, data, names, weights=(1.0, 1.0), within_prior=True)
    nats = (g * cost.noise_unit) ** 2
    oracle = local_fit(cost, cost.clip(cost.x_of(truth)))
    f = mode_frequencies(model, oracle.theta)
    target = f.copy()
    target[13] *= 1.05
    wrong = local_fit(cost, move_modes(cost, oracle.x, np.arange(f.size), np.sort(target)))
    said: list[str] = []
    hopped = _mode_hops(model, _pool(model, rec), data, names, g, wrong.theta, said.append)
    print(f"nats above the oracle: wrong basin {(wrong.cost - oracle.cost) / nats:.1f}, hopped", end=" ")
    assert (wrong.cost - oracle.cost) / nats > 10  # the premise: a wrong basin
    assert hopped is not None
    print(f"{(cost.cost_theta(hopped) - oracle.cost) / nats:.3f}")
    assert cost.cost_theta(hopped) < oracle.cost + HOP_NATS * nats
    assert said == ["hopping the fit's modes to the recording's identified poles and residual peaks"]


def test_mode_hops_that_cannot_be_computed_are_dropped_not_raised(model, monkeypatch):
    """Overdamped modes (a ModelError) where the hops compute the modes or the residual peaks: no hop, no error."""
    import bayespelvis.update.hops as hops
    import bayespelvis.workflows.diagnose as workflow
    from bayespelvis.errors import ModelError

    truth = specimen(model, 7, seed=5)
    rec = simulate(model, truth, "modal", noise=True, rng=np.random.default_rng(3))
    data = select_lines(rec, 60)
    names, g = model.free_parameters(), float(rec.noise_g)

    def overdamped(*_args, **_kwargs):
        raise ModelError("expected 18 poles in the upper half-plane, found 17 (overdamped modes?)")

    with monkeypatch.context() as m:
        m.setattr(hops, "mode_frequencies", overdamped)
        assert _mode_hops(model, _pool(model, rec), data, names, g, truth) is None
    monkeypatch.setattr(workflow, "_residual_peaks_hz", overdamped)
    out = _mode_hops(model, _pool(model, rec), data, names, g, truth)
    assert out is None or np.all(np.isfinite(out))
