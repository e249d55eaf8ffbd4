"""Regressions found in review: a second round after an accepted support, a degenerate refit, off-support values."""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.cli.main import main
from bayespelvis.diagnose import select
from bayespelvis.diagnose.candidates import library
from bayespelvis.diagnose.localize import benjamini_hochberg
from bayespelvis.diagnose.screen import extended_model, screen
from bayespelvis.errors import ParameterError
from bayespelvis.frf.data import simulate
from tests.conftest import specimen
from tests.diagnose.test_statistics import LINES, _linearised_baseline


def test_library_leaves_out_candidates_whose_parameters_the_model_declares(model):
    """After a support of one bone is accepted, the next round's library cannot re-declare (and double) it."""
    first = next(c for c in library(model) if c.family == "support_stiffness")
    grown = extended_model(model, first)
    again = library(grown)
    assert not any(c.parameter == first.parameter for c in again)
    assert {c.label for c in again if c.family == "support_stiffness"} == {
        c.label for c in library(model) if c.family == "support_stiffness"
    } - {first.label}
    for c in again:  # every remaining candidate still builds on the grown model (no duplicated term names)
        if c.family == "support_stiffness":
            extended_model(grown, c)


def test_a_refit_without_a_laplace_evidence_is_not_supported(monkeypatch, model):
    """A singular Hessian at the refit's MAP (an unidentified held parameter) gives log B = -inf, not a crash."""

    def singular(post, res):
        raise ParameterError("Laplace covariance is not positive definite")

    monkeypatch.setattr(select, "laplace_log_evidence", singular)
    # the refit from its null (the starts' search is tested in test_statistics.py)
    monkeypatch.setattr(
        select,
        "_start",
        lambda base, scr, i, model, names, search=None: select._one_step_starts(base, scr, i, model)[-1],
    )
    theta = specimen(model, 7, seed=12)
    data = simulate(model, theta, LINES, noise=True, rng=np.random.default_rng(1))
    base = _linearised_baseline(model, data, theta)
    cands = [c for c in library(model) if c.family == "structural_damping"]
    scr = screen(base, cands)
    r = select.refit_candidate(base, scr, 0, 0.0)
    assert r.log_bayes_factor == -np.inf


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [("--fix", "m_ili_L=-1", "m_ili_L is a mass and must be >= 0"), ("--set", "f_k=-0.5", "f_k is a factor")],
)
def test_held_or_set_values_off_the_kinds_support_are_one_line_exit_2(capsys, option, value, message):
    code = main(["update", "--case", "1", option, value])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1


def test_benjamini_hochberg_steps_up_past_a_p_value_above_its_threshold():
    """p_(2) = 0.04 > 2 q / 3 but p_(3) = 0.045 <= q: step-up keeps all three (step-down would keep one)."""
    assert benjamini_hochberg(np.array([0.045, 0.01, 0.04]), 0.05).tolist() == [True, True, True]


def test_extended_model_cache_never_returns_another_base_s_extension(monkeypatch):
    """Two bases that share an id (a freed one's address reused) get their own extensions."""
    from bayespelvis.diagnose import screen as screen_module
    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.spec import load_model

    monkeypatch.setattr(screen_module, "_MODEL_CACHE", {})
    monkeypatch.setattr(screen_module, "id", lambda _obj: 1, raising=False)
    delayed, plain = build_model(load_model("pelvis-delay.toml")), build_model(load_model("pelvis.toml"))
    cand = next(c for c in library(plain) if c.family == "structural_damping")
    assert extended_model(delayed, cand).output_laws  # the delay file's extension keeps its delay
    assert not extended_model(plain, cand).output_laws


def test_a_model_whose_fixed_point_has_no_solution_gets_one_band_not_a_crash(monkeypatch, model):
    """An extended model with a mode overdamped (benchmark clean_033: 'expected 18 underdamped modes, found 17')."""
    from bayespelvis.diagnose import localize
    from bayespelvis.errors import ModelError
    from bayespelvis.modal import fixed_point

    resonator = next(c for c in library(model) if c.family == "attached_resonator")
    grown = extended_model(model, resonator)
    assert not grown.polynomial

    def overdamped(*_args, **_kwargs):
        raise ModelError("expected 18 underdamped modes, found 17")

    monkeypatch.setattr(fixed_point, "fixed_point_modes", overdamped)
    theta = grown.parameters.nominal.copy()
    bands = localize.modal_bands(grown, theta, LINES.frequency_hz)
    assert bands.labels == ("gap",) or list(bands.labels) == ["gap"]


def test_later_rounds_keep_the_first_round_s_map_cells(monkeypatch, model):
    """Every round's map uses the first round's bands: ``_round`` given bands never computes modes."""
    from bayespelvis.workflows import diagnose as wf
    from tests.conftest import specimen

    theta = specimen(model, 7, seed=5)
    data = simulate(model, theta, LINES, noise=True, rng=np.random.default_rng(2))
    names = model.free_parameters()
    fast = wf.DiagnoseSettings(n_boot=50, identify=False)
    first = wf._round(model, data, theta, names, data.noise_g, fast)

    def no_modes(*_args, **_kwargs):
        raise AssertionError("modes computed again")

    monkeypatch.setattr(wf, "modal_bands", no_modes)
    again = wf._round(model, data, theta, names, data.noise_g, fast, 0.0, first.map.bands)
    assert again.map.bands is first.map.bands


@pytest.fixture(scope="module")
def sensor_round(model):
    """Round 1 of a 0.5 Hz recording with a concealed sensor mass, the fit at the truth, two leading families
    whose refits start from their own search; and the diagnosis lines plus the peak lines."""
    from dataclasses import replace

    from bayespelvis.diagnose.screen import extended_theta
    from bayespelvis.frf.grids import FrequencyGrid
    from bayespelvis.workflows.diagnose import DiagnoseSettings, _peak_data, _round, select_lines

    cand = next(c for c in library(model) if c.family == "sensor_mass")
    ext = extended_model(model, cand)
    truth = extended_theta(ext, specimen(model, 7, seed=13), model, cand)
    truth[ext.parameters.index(cand.parameter)] = 3e-4
    grid = FrequencyGrid.from_array(np.arange(0.0, 551.0, 0.5))
    rec = simulate(ext, truth, grid, noise=True, rng=np.random.default_rng(2))
    s = DiagnoseSettings(max_lines=140, n_boot=400, n_refit=2, identify=False)
    data = select_lines(rec, s.max_lines)
    rd = _round(model, data, truth[: len(model.parameters.names)], model.free_parameters(), rec.noise_g, s)
    rd = replace(rd, family_p={f: rd.family_p[f] for f in ("sensor_mass", "time_delay")})
    lines = _peak_data(model, rec, data, rec.noise_g)
    assert lines is not None
    alone, peak = lines  # the second chance searches the peak lines with the diagnosis lines
    assert np.array_equal(peak.frequency_hz, np.union1d(data.frequency_hz, alone.frequency_hz))
    assert peak.frequency_hz.size > data.frequency_hz.size
    return rd, data, peak, s


def test_a_refit_that_leaves_misfit_gets_one_second_chance_on_the_peak_and_diagnosis_lines(monkeypatch, sensor_round):
    """The leading refit passes the Bayes factor but (here, forced) not the misfit: it is refitted once more, its
    start searched on the diagnosis lines plus the peak lines; no other refit of the round gets one."""
    import bayespelvis.update.search as search
    import bayespelvis.workflows.diagnose as workflow
    from bayespelvis.workflows.diagnose import _select

    rd, data, peak, s = sensor_round
    searched = []

    def start_search(model, data, names, **kwargs):  # the refit start's own search, recorded, not run
        searched.append(data.frequency_hz.size)
        return type("Fit", (), {"theta": kwargs["fixed"]})()

    monkeypatch.setattr(search, "fit", start_search)
    monkeypatch.setattr(workflow, "_explains", lambda *args: (False, None))
    out, accepted, better = _select(rd, data, rd.baseline.g, s, restart=False, peak=peak)
    assert accepted is None and better is None and out.accepted is None
    assert searched.count(peak.frequency_hz.size) == 1  # one second chance, on the peak lines
    assert all(n in (data.frequency_hz.size, peak.frequency_hz.size) for n in searched)
    assert set(out.rejected) == {"sensor_mass", "time_delay"}
    assert "the misfit is not back to the noise with it" in out.rejected.values()


def test_a_second_chance_that_fits_better_replaces_the_refit_and_can_be_accepted(monkeypatch, sensor_round):
    from dataclasses import replace

    import bayespelvis.update.search as search
    import bayespelvis.workflows.diagnose as workflow
    from bayespelvis.workflows.diagnose import _select

    rd, data, peak, s = sensor_round
    real = workflow.refit_candidate
    again: list[float] = []

    def refit(base, scr, index, log_z, search=None):  # the second chance: 10 nats better than the first refit
        r = real(base, scr, index, log_z)
        if search is None:
            return r
        again.append(r.map.log_prob + 10.0)
        return replace(r, map=replace(r.map, log_prob=again[-1]))

    monkeypatch.setattr(workflow, "refit_candidate", refit)
    monkeypatch.setattr(
        search, "fit", lambda model, data, names, **kwargs: type("Fit", (), {"theta": kwargs["fixed"]})()
    )
    # the misfit is explained by the second chance only
    monkeypatch.setattr(
        workflow, "_explains", lambda r, *args: (bool(again) and r.map.log_prob == again[-1], rd.baseline)
    )
    out, accepted, better = _select(rd, data, rd.baseline.g, s, restart=False, peak=peak)
    assert len(again) == 1 and better is None and accepted is rd.baseline
    assert out.accepted is not None and out.accepted.map.log_prob == again[0] and out.accepted in out.refits
    assert out.accepted.candidate.family not in out.rejected


def test_a_refit_whose_modes_hop_to_a_better_fit_is_replaced_by_it(monkeypatch, sensor_round):
    """A refit judged with a passing Bayes factor has its modes hopped first; a refit from the hop that fits better by
    more than a nat (here, forced: 10 nats) replaces it and is the one accepted."""
    from dataclasses import replace

    import bayespelvis.workflows.diagnose as workflow

    rd, data, peak, s = sensor_round
    real = workflow.refit_candidate
    hopped_from: list[str] = []
    better: list[float] = []

    def refit(base, scr, index, log_z, search=None, start=None):
        r = real(base, scr, index, log_z, search=search, start=start)
        if start is None:
            return r
        better.append(r.map.log_prob + 10.0)
        return replace(r, map=replace(r.map, log_prob=better[-1]))

    def hops(r):  # a hop ends where the refit is: the refit from it is the forced better one
        hopped_from.append(r.candidate.family)
        return r.theta

    monkeypatch.setattr(workflow, "refit_candidate", refit)
    monkeypatch.setattr(workflow, "_explains", lambda r, *args: (True, rd.baseline))
    out, accepted, found = workflow._select(rd, data, rd.baseline.g, s, restart=False, peak=peak, hops=hops)
    assert found is None and accepted is rd.baseline
    assert 1 <= len(hopped_from) <= len(out.refits)
    assert out.accepted is not None and out.accepted.map.log_prob == better[0] and out.accepted in out.refits
    assert out.accepted.candidate.family == hopped_from[0]


def test_the_first_passing_refit_and_those_short_of_their_score_are_hopped(monkeypatch, sensor_round):
    """With no refit explaining the misfit, the hops go to the first refit whose Bayes factor passes and to every
    refit whose likelihood gain falls ``_SHORTFALL_NATS`` short of half its score statistic, once each."""
    import bayespelvis.workflows.diagnose as workflow

    rd, data, _peak, s = sensor_round
    hopped_from: list[str] = []

    def hops(r):
        hopped_from.append(r.candidate.label)

    monkeypatch.setattr(workflow, "_explains", lambda r, *args: (False, None))
    out, _accepted, _ = workflow._select(rd, data, rd.baseline.g, s, restart=False, peak=None, hops=hops)
    ranked = sorted(out.refits, key=lambda r: -r.log_bayes_factor_decision)
    passing = [r for r in ranked if r.log_bayes_factor_decision > workflow.LOG_BF_THRESHOLD]
    assert out.accepted is None and passing
    base = rd.baseline
    post, res, _ = workflow.map_fit(base.model, base.data, base.names, base.theta, base.g)
    base_ll = float(post.likelihood(res.theta))
    expected = []
    for r in ranked:  # the gain against the score's promise, computed here from the refit and the screen
        i = next(i for i, c in enumerate(rd.screen.candidates) if c is r.candidate)
        gain = float(r.posterior.likelihood(r.map.theta)) - base_ll
        if r is passing[0] or gain < 0.5 * rd.screen.statistic[i] - workflow._SHORTFALL_NATS:
            expected.append(r.candidate.label)
    assert hopped_from == expected


def test_a_refit_short_of_its_score_is_hopped_even_when_its_bayes_factor_fails(monkeypatch, sensor_round):
    """A refit far below its score's gain (forced: its fit lowered by 1e9 nats, far below the refit's real
    gain) is hopped whatever its Bayes factor, and replaced by the refit from its hop when that fits better."""
    from dataclasses import replace

    import bayespelvis.workflows.diagnose as workflow

    forced_nats = 1e9
    rd, data, _peak, s = sensor_round
    real = workflow.refit_family
    starts: list = []
    real_refit = workflow.refit_candidate

    class Worse:  # the posterior of a refit whose likelihood is forced_nats below the real one
        def __init__(self, post):
            self.post = post

        def likelihood(self, theta):
            return self.post.likelihood(theta) - forced_nats

    def refit_family(base, scr, family, log_z, **kwargs):
        r = real(base, scr, family, log_z, **kwargs)
        if family != "sensor_mass":
            return r
        worse = replace(r.map, log_prob=r.map.log_prob - forced_nats)
        return replace(r, posterior=Worse(r.posterior), map=worse, log_bayes_factor=-50.0)

    def refit(base, scr, index, log_z, search=None, start=None):
        if start is not None:
            starts.append(scr.candidates[index].family)
        return real_refit(base, scr, index, log_z, search=search, start=start)

    monkeypatch.setattr(workflow, "refit_family", refit_family)
    monkeypatch.setattr(workflow, "refit_candidate", refit)
    monkeypatch.setattr(workflow, "_explains", lambda r, *args: (False, None))
    out, _, _ = workflow._select(rd, data, rd.baseline.g, s, restart=False, peak=None, hops=lambda r: r.theta)
    assert "sensor_mass" in starts
    sensor = next(r for r in out.refits if r.candidate.family == "sensor_mass")
    assert sensor.log_bayes_factor > -50.0  # the refit from the hop (the real fit) replaced the forced one


def test_a_basin_credited_to_the_candidate_is_not_named(monkeypatch, sensor_round):
    """When the baseline refitted from the refit's basin fits as well as the refit (forced here), the candidate is
    refused by its likelihood ratio even with the restarts spent (``restart=False``) and its misfit explained."""
    import bayespelvis.workflows.diagnose as workflow

    rd, data, _peak, s = sensor_round

    def null_as_good(base, r, g):
        ll = float(r.posterior.likelihood(r.map.theta))
        return workflow._NullFit(base.theta, float(r.map.log_prob), ll)

    monkeypatch.setattr(workflow, "_null_fit", null_as_good)
    monkeypatch.setattr(workflow, "_explains", lambda r, *args: (True, rd.baseline))
    out, accepted, found = workflow._select(rd, data, rd.baseline.g, s, restart=False, peak=None)
    assert out.accepted is None and accepted is None and found is None
    assert workflow._NOT_SUPPORTED in out.rejected.values()


@pytest.mark.parametrize(
    ("gain_nats", "n_added", "at_bound", "supported"),
    [
        (2.1, 1, False, True),  # 2 x 2.1 = 4.2 > chi2_1(0.9545) = 4.0: the 2 SD of one Gaussian parameter
        (1.9, 1, False, False),
        (4.1, 3, False, True),  # 8.2 > chi2_3(0.9545) = 8.03 (a resonator's mass, frequency and damping)
        (3.5, 3, False, False),
        (50.0, 1, True, False),  # on a bound of its prior: no interval, never named
    ],
)
def test_support_is_the_likelihood_ratio_against_the_null_fit(model, gain_nats, n_added, at_bound, supported):
    from dataclasses import replace
    from types import SimpleNamespace

    from bayespelvis.diagnose.select import Refit
    from bayespelvis.workflows.diagnose import _supported

    cand = next(c for c in library(model) if c.family == "sensor_mass")
    null_ll = -100.0
    post = SimpleNamespace(likelihood=lambda theta: null_ll + gain_nats)
    r = Refit(
        cand,
        model,
        (),
        SimpleNamespace(theta=np.zeros(1)),
        np.zeros(1),
        0.0,
        0.0,
        {cand.parameter: (1e-3, 1.0)},  # a Laplace SD far larger than the value: the ratio decides, not the SD
        n_added,
        at_prior_bound=(cand.parameter,) if at_bound else (),
        posterior=post,
    )
    assert _supported(r, null_ll) is supported
    assert _supported(replace(r, posterior=None), null_ll) is False  # no posterior: nothing to weigh


def test_a_held_grid_family_is_refitted_from_its_best_sub_candidates_of_distinct_held_values(monkeypatch, model):
    """The resonator with ``n_held=3``: the three best-scoring frequencies (each at its best point), the best refit
    kept; a family without held values (the loss factor) is refitted once."""
    from types import SimpleNamespace

    from bayespelvis.diagnose.screen import Screen

    cands = tuple(c for c in library(model) if c.family in ("attached_resonator", "structural_damping"))
    stat = np.random.default_rng(5).uniform(0.0, 50.0, len(cands))
    n = len(cands)
    scr = Screen(cands, np.sqrt(stat), stat, np.zeros((1, n)), np.ones(n), np.zeros(n))
    fitted: list[int] = []

    def fake_refit(base, screen_, i, log_z):
        fitted.append(i)
        return SimpleNamespace(map=SimpleNamespace(log_prob=float(-abs(i - 40))), candidate=cands[i])

    monkeypatch.setattr(select, "refit_candidate", fake_refit)
    best = select.refit_family(None, scr, "attached_resonator", 0.0, n_held=3)
    res = [i for i, c in enumerate(cands) if c.family == "attached_resonator"]
    freqs = [cands[i].held["f_res"] for i in fitted]
    assert len(fitted) == 3 and len(set(freqs)) == 3
    by_score = sorted(res, key=lambda i: -stat[i])
    first_of = {}
    for i in by_score:  # the best-scoring sub-candidate of each frequency, in score order
        first_of.setdefault(cands[i].held["f_res"], i)
    assert fitted == list(first_of.values())[:3]
    assert best.map.log_prob == max(-abs(i - 40) for i in fitted)
    fitted.clear()
    select.refit_family(None, scr, "structural_damping", 0.0, n_held=3)
    assert len(fitted) == 1
    fitted.clear()
    select.refit_family(None, scr, "attached_resonator", 0.0)  # the default: the best-scoring one alone
    assert fitted == [by_score[0]]


@pytest.mark.parametrize(
    ("refits", "passing", "named"),
    [
        # (family, added parameters, log B): the accepted resonator within a nat of a support -> the support
        ([("attached_resonator", 3, 7.23), ("support_stiffness", 1, 6.71)], {"support_stiffness"}, "support_stiffness"),
        # more than a nat apart: the Bayes factor decides
        ([("attached_resonator", 3, 8.0), ("support_stiffness", 1, 6.71)], {"support_stiffness"}, None),
        # within a nat but the simpler one fails its verdict
        ([("attached_resonator", 3, 7.23), ("support_stiffness", 1, 6.71)], set(), None),
        # two simpler ones within a nat: the fewest added parameters, then the larger Bayes factor
        (
            [("attached_resonator", 3, 7.0), ("stiffness_frequency_law", 2, 6.9), ("sensor_mass", 1, 6.2)],
            {"stiffness_frequency_law", "sensor_mass"},
            "sensor_mass",
        ),
        # as many added parameters: no tie-break
        ([("sensor_mass", 1, 7.0), ("support_stiffness", 1, 6.9)], {"support_stiffness"}, None),
        # a simpler one judged already and refused (in ``why``) is not judged again
        ([("attached_resonator", 3, 7.23), ("channel_gain", 1, 6.8)], {"channel_gain"}, None),
    ],
)
def test_a_simpler_candidate_within_a_nat_is_named(refits, passing, named) -> None:
    """``_simpler_tie``: a refit with fewer added parameters whose Bayes factor is within ``_TIE_NATS`` of the
    accepted one's, and that passes its own verdict, is named instead; a refused one enters ``why``."""
    from types import SimpleNamespace

    import bayespelvis.workflows.diagnose as workflow

    fake = [
        SimpleNamespace(candidate=SimpleNamespace(family=f), n_added=k, log_bayes_factor_decision=b)
        for f, k, b in refits
    ]
    judged: list[str] = []

    def judge(x):
        judged.append(x.candidate.family)
        return (None if x.candidate.family in passing else "fails", None)

    why = {"channel_gain": "judged before"}
    out = workflow._simpler_tie(fake[0], fake, judge, why)
    assert (out[0].candidate.family if out else None) == named
    assert fake[0].candidate.family not in judged and "channel_gain" not in judged
    refused = {x.candidate.family for x in fake[1:]} - passing - {"channel_gain"}
    tied = {f for f, k, b in refits[1:] if k < refits[0][1] and b > refits[0][2] - workflow._TIE_NATS}
    assert {f for f in why if f != "channel_gain"} == refused & tied


def test_the_accepted_refit_carries_its_intervals_and_a_better_profile_point_is_refitted(monkeypatch, sensor_round):
    """The accepted refit gets the intervals of its added parameters (:func:`profile_intervals`); a profile point
    above its MAP (here, forced) is refitted from, and that refit (10 nats better, forced) is the one accepted,
    with its own intervals."""
    from dataclasses import replace

    import bayespelvis.workflows.diagnose as workflow
    from bayespelvis.diagnose.profile import Profile

    rd, data, peak, s = sensor_round
    real = workflow.refit_candidate
    starts: list[np.ndarray] = []
    profiled: list[float] = []

    def refit(base, scr, index, log_z, search=None, start=None):
        r = real(base, scr, index, log_z, search=search, start=start)
        if start is None:
            return r
        starts.append(start)
        return replace(r, map=replace(r.map, log_prob=r.map.log_prob + 10.0))

    def profiles(r, data_, g, stop=None, grids=None, fit_s=0.0):
        profiled.append(r.map.log_prob)
        iv = {n: select.ParameterInterval(m, sd, m - 4 * sd, m + 5 * sd, "profile") for n, (m, sd) in r.added.items()}
        return Profile(iv, r.theta if len(profiled) == 1 else None, r.map.log_prob + 5.0, 4)

    monkeypatch.setattr(workflow, "refit_candidate", refit)
    monkeypatch.setattr(workflow, "profile_intervals", profiles)
    monkeypatch.setattr(workflow, "_explains", lambda r, *args: (True, rd.baseline))
    out, accepted, found = workflow._select(rd, data, rd.baseline.g, s, restart=False, peak=peak)
    assert found is None and accepted is rd.baseline and out.accepted is not None
    assert len(starts) == 1 and len(profiled) == 2 and profiled[1] == pytest.approx(profiled[0] + 10.0)
    assert out.accepted.map.log_prob == profiled[1] and out.accepted in out.refits
    name, (m, sd) = next(iter(out.accepted.added.items()))
    assert out.accepted.interval(name).upper == pytest.approx(m + 5 * sd)


def test_a_spent_time_budget_leaves_the_laplace_intervals(monkeypatch, sensor_round):
    """No time left: the profiles do not run, the accepted refit's interval is the Laplace one."""
    import bayespelvis.workflows.diagnose as workflow

    rd, data, peak, s = sensor_round
    monkeypatch.setattr(workflow, "profile_intervals", lambda *a, **k: pytest.fail("profiled with no time left"))
    monkeypatch.setattr(workflow, "_explains", lambda r, *args: (True, rd.baseline))
    budget = workflow._Budget(0.0)
    out, _, _ = workflow._select(rd, data, rd.baseline.g, s, restart=False, peak=peak, budget=budget)
    assert out.accepted is not None and not out.accepted.intervals
    assert workflow.PROFILES in budget.skipped
