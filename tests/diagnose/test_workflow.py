"""diagnose end to end on specimens with concealed effects: named, estimated, the misfit explained; clean is clean."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bayespelvis.bayes.evidence import EDGE_MASS_LIMIT
from bayespelvis.bayes.priors import model_prior
from bayespelvis.diagnose.baseline import baseline_state
from bayespelvis.diagnose.candidates import library
from bayespelvis.diagnose.detect import null_draws
from bayespelvis.diagnose.localize import cell_index, modal_bands
from bayespelvis.diagnose.screen import extended_model, extended_theta, screen
from bayespelvis.diagnose.select import MIN_RELATIVE_ESS
from bayespelvis.frf.data import simulate
from bayespelvis.frf.noise import eq8_noise, noise_scale
from bayespelvis.workflows.diagnose import DiagnoseSettings, diagnose, select_lines
from bayespelvis.workflows.diagnose_report import verdict_paragraph
from tests.conftest import specimen

#: Laplace and importance-sampling log Bayes factors agree within this (nats).
LOG_BF_AGREEMENT = 1.0
# a fast subset (the second baseline search: tests/diagnose/test_baseline_search.py); the defaults: docs/diagnose.md
FAST = DiagnoseSettings(max_lines=120, n_boot=400, identify=False, peak_search=False)


@pytest.fixture(scope="module")
def truth(model):
    return specimen(model, 7, seed=41)


def _threshold(model, truth, family: str) -> tuple[object, float]:
    """The family's best sub-candidate at a clean recording and its detection threshold z_crit / norm."""
    rec = select_lines(simulate(model, truth, "modal", noise=True, rng=np.random.default_rng(77)), FAST.max_lines)
    base = baseline_state(model, rec, truth, model.free_parameters(), rec.noise_g)
    base = type(base)(**{**base.__dict__, "residual": base.project_out(base.residual)})
    subs = [c for c in library(model) if c.family == family]
    scr = screen(base, subs)
    bands = modal_bands(model, truth, rec.frequency_hz)
    cells = cell_index(28, rec.frequency_hz.size, bands)
    nd = null_draws(base, screen(base, library(model)), cells, 28 * len(bands.labels), np.random.default_rng(1), 400)
    z_crit = float(np.sqrt(nd.critical_statistic(family, FAST.alpha / 2)))  # the family's share of the level
    i = int(np.argmax(scr.norm))
    return subs[i], z_crit / float(scr.norm[i])


@pytest.fixture(scope="module")
def sensor_mass_3x(model, truth):
    """The sensor mass at 3 x its threshold (kg) and its recording (Eq. 8 noise, seed 4)."""
    cand, thr = _threshold(model, truth, "sensor_mass")
    ext = extended_model(model, cand)
    t = extended_theta(ext, truth, model, cand)
    t[ext.parameters.index("m_sensor")] = 3 * thr
    return thr, simulate(ext, t, "modal", noise=True, rng=np.random.default_rng(4))


def _record_second_searches(monkeypatch, better: bool = False, hops: list | None = None) -> list:
    """Record the line sets of each call of the baseline's second search, replaced by one that finds nothing
    better, or (``better``) one that returns the fit it was given as a better one (the round is then run again).
    The mode hops that follow it (and those of the refits) are replaced by none; ``hops`` receives ("found", the
    search's fit) and ("hopped from", the fit each hop started from, its model's name), in order."""
    import bayespelvis.workflows.diagnose as workflow

    calls: list = []
    started = [] if hops is None else hops

    def second(model, peak, data, names, g, theta, say=None):
        calls.append(peak)
        found = theta.copy() if better else None
        started.append(("found", found))
        return found

    def no_hops(model, pool, data, names, g, theta, say=None, identified=None, budget=None):
        started.append(("hopped from", theta, model.spec.name))

    monkeypatch.setattr(workflow, "_peak_fit", second)
    monkeypatch.setattr(workflow, "_mode_hops", no_hops)
    return calls


def test_a_spent_time_budget_skips_the_optional_steps_and_says_so(model, sensor_mass_3x, monkeypatch):
    """At ``time_budget_s=0`` no second search, hop, second chance, restart or later round runs; the verdict's own
    steps do, and the result names what was skipped (the CLI's --time-budget)."""
    import bayespelvis.workflows.diagnose as workflow

    _, rec = sensor_mass_3x
    ran: list[str] = []
    monkeypatch.setattr(workflow, "_peak_fit", lambda *a, **k: ran.append("second search"))
    real_local_fit = workflow._mode_hops

    def hops(*args, **kwargs):
        ran.append("hops")
        return real_local_fit(*args, **kwargs)

    monkeypatch.setattr(workflow, "_mode_hops", hops)
    said: list[str] = []
    d = diagnose(model, rec, replace(FAST, peak_search=True, time_budget_s=0.0), progress=said.append)
    assert not ran  # neither the baseline's second search nor any hop started
    assert d.skipped[0] == "the second baseline search"
    assert "the search for a better baseline from the final fit" in d.skipped  # _base_from_final not run
    out = d.to_json()
    assert out["time_budget"]["seconds"] == 0.0 and out["time_budget"]["skipped"] == list(d.skipped)
    assert out["missing_physics"] == "sensor_mass"  # the verdict's own steps ran
    # round 2 screens and tests the fit with the sensor mass (the final map); here it detects nothing
    assert len(d.rounds) == 2 and not d.rounds[1].detection.detected and workflow.SKIPPED_LATER_REFITS not in d.skipped
    assert "The time budget of 0 s was spent before these optional steps" in verdict_paragraph(d)
    assert out["time_budget"]["reached"] and out["time_budget"]["elapsed_s"] > 0
    assert any(m.startswith("time budget of 0 s spent; not run: the second baseline search") for m in said)
    # unlimited: nothing is skipped
    assert workflow._Budget(None).spent("x", 1e9) is False and workflow._Budget(None).skipped == []
    # a later round or a restart is expected to take as long as the longest round so far
    budget = workflow._Budget(100.0)
    assert not workflow._spent(budget, "a hop") and not workflow._spent(budget, "a round", whole_round=True)
    budget.round_s = 150.0
    assert not workflow._spent(budget, "a hop") and workflow._spent(budget, "a round", whole_round=True)
    assert budget.skipped == ["a round"]


def test_a_later_round_detected_after_the_budget_is_spent_refits_nothing_and_its_misfit_remains(
    model, sensor_mass_3x, monkeypatch
):
    """Round 2 detects (forced here) when the budget is spent: it is kept without refits, its misfit reported as
    remaining for want of time, and the final fit is that round's (the accepted model's, where the final map is)."""
    import bayespelvis.workflows.diagnose as workflow

    _, rec = sensor_mass_3x
    real_round, calls = workflow._round, []

    def forced(*args, **kwargs):  # every round after the first detects
        rd = real_round(*args, **kwargs)
        calls.append(rd)
        return rd if len(calls) == 1 else replace(rd, detection=replace(rd.detection, detected=True))

    monkeypatch.setattr(workflow, "_round", forced)
    d = diagnose(model, rec, replace(FAST, time_budget_s=0.0))
    assert d.verdict == "sensor_mass" and len(d.rounds) == 2
    later = d.rounds[1]
    assert later.detection.detected and later.refits == () and later.accepted is None
    assert workflow.SKIPPED_LATER_REFITS in d.skipped
    assert d.final is later.baseline and d.final_map is later.map  # the final fit is where the final map is
    assert d.final.model is d.rounds[0].accepted.model
    out = d.to_json()
    assert out["improvement"]["remaining_misfit"] and out["missing_physics"] == "sensor_mass"

    assert "a misfit remains, whose candidates were not refitted for want of time" in verdict_paragraph(d)


def test_budget_values_are_checked():
    import bayespelvis.workflows.diagnose as workflow
    from bayespelvis.errors import ParameterError

    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ParameterError, match=r"time_budget_s .*: must be a finite number of seconds >= 0"):
            workflow._Budget(bad)


def test_clean_recording_is_clean(model, truth, monkeypatch):
    rec = simulate(model, truth, "modal", noise=True, rng=np.random.default_rng(3))
    second = _record_second_searches(monkeypatch)
    d = diagnose(model, rec, replace(FAST, peak_search=True))
    assert not second  # nothing detected at the first fit: no second search
    lo, hi = model_prior(model, d.final.names).lower, model_prior(model, d.final.names).upper
    free = d.final.theta[model.parameters.indices(d.final.names)]
    assert np.all((free >= lo) & (free <= hi))  # the baseline is a MAP: within the priors' supports
    out = d.to_json()
    assert out["missing_physics"] == "none" and not out["mismatch"]["detected"]
    assert 0.9 < out["improvement"]["chi2_per_dof_before"] < 1.1


def test_sensor_mass_at_three_times_its_threshold_is_named_and_estimated(model, sensor_mass_3x, monkeypatch):
    thr, rec = sensor_mass_3x
    hops: list = []
    second = _record_second_searches(monkeypatch, better=True, hops=hops)
    import bayespelvis.workflows.diagnose as workflow

    chances: list = []
    real_select = workflow._select

    def select(*args, **kwargs):  # the lines a refit's second chance would search
        chances.append(kwargs.get("peak"))
        return real_select(*args, **kwargs)

    monkeypatch.setattr(workflow, "_select", select)
    said: list[str] = []
    out = diagnose(model, rec, replace(FAST, peak_search=True), progress=said.append).to_json()
    assert len(second) == 1  # detected at the first fit: the baseline searched once more before any refit
    # and hopped its modes once, from the fit the peak lines found; then the refits' modes, of extended models
    assert [h[0] for h in hops[:2]] == ["found", "hopped from"] and hops[1][1] is hops[0][1]
    assert hops[1][2] == model.spec.name
    refit_hops = hops[2:]
    assert 1 <= len(refit_hops) <= FAST.n_refit * FAST.max_rounds
    assert all(h[0] == "hopped from" and h[2] != model.spec.name for h in refit_hops)
    alone, both = second[0]  # the peak lines alone, and with the diagnosis lines: the second chance's lines
    assert chances and all(c is both for c in chances)
    assert both.frequency_hz.size > alone.frequency_hz.size
    # its "better" fit was tested again, once: round 1 screened twice, then the candidates refitted
    assert [m for m in said if m.startswith("round 1: screening")] == [
        "round 1: screening candidates and simulating the null"
    ] * 2
    print(f"threshold {thr * 1e6:.3f} mg; concealed {3 * thr * 1e6:.3f} mg: {out['missing_physics']}")
    assert out["missing_physics"] == "sensor_mass"
    est = next(c for c in out["candidates"] if c["name"] == "sensor_mass")["parameters"]["m_sensor"]
    assert abs(est["mean"] - 3 * thr) < 3 * est["sd"]  # the 99.7 % interval holds the truth
    assert out["improvement"]["chi2_per_dof_after"] < 1.05
    named = next(c for c in out["candidates"] if c["name"] == "sensor_mass")
    # the Laplace evidence checked by importance sampling: the Gaussian is good at the paper's noise
    assert named["importance_relative_ess"] > 0.2 * MIN_RELATIVE_ESS  # >= 40 effective draws of 2000
    assert abs(named["log_bayes_factor_importance"] - named["log_bayes_factor"]) < LOG_BF_AGREEMENT


@pytest.mark.slow
@pytest.mark.parametrize("family", ["support_stiffness", "structural_damping", "time_delay", "channel_gain"])
def test_each_candidate_at_three_times_its_threshold_is_named(model, truth, family):
    cand, thr = _threshold(model, truth, family)
    ext = extended_model(model, cand)
    t = extended_theta(ext, truth, model, cand)
    t[ext.parameters.index(cand.parameter)] = cand.null_value + 3 * thr
    rec = simulate(ext, t, "modal", noise=True, rng=np.random.default_rng(5))
    out = diagnose(model, rec, FAST).to_json()
    assert out["missing_physics"] == family, out["candidates"]


def test_an_effect_outside_the_library_is_unexplained_and_located(model, truth):
    """A sensor whose x axis is rotated 3 degrees toward y: no candidate may be named; the channel is found."""
    from dataclasses import replace

    clean = simulate(model, truth, "modal")
    labels = [c.label for c in model.outputs]
    ix, iy = labels.index("sacrum.p1.x"), labels.index("sacrum.p1.y")
    h = clean.H.copy()
    a = np.deg2rad(3.0)
    h[ix] = np.cos(a) * clean.H[ix] + np.sin(a) * clean.H[iy]
    g = noise_scale(clean.H)
    rec = replace(clean, H=h + eq8_noise(h.shape, g, np.random.default_rng(1)), noise_g=g)
    out = diagnose(model, rec, FAST).to_json()
    assert out["missing_physics"] == "unexplained" and out["found"] == []
    assert out["mismatch"]["consistency_worst_channel"] == "sacrum.p1.x"  # the measurement chain, not the structure
    assert out["improvement"]["remaining_misfit"]


@pytest.mark.slow
def test_two_effects_are_both_found_or_the_rest_reported(model, truth):
    cand, thr = _threshold(model, truth, "sensor_mass")
    delay, thr_d = _threshold(model, truth, "time_delay")
    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.spec import extended, merge_raw

    both = build_model(extended(model.spec, merge_raw(cand.fragment, delay.fragment)))
    t = both.parameters.nominal.copy()
    t[both.parameters.indices(model.parameters.names)] = truth
    t[both.parameters.index("m_sensor")] = 10 * thr
    t[both.parameters.index("tau")] = 5 * thr_d
    rec = simulate(both, t, "modal", noise=True, rng=np.random.default_rng(6))
    out = diagnose(model, rec, FAST).to_json()
    assert out["missing_physics"] == "sensor_mass"  # the stronger one first
    assert out["found"] == ["sensor_mass", "time_delay"] or out["improvement"]["remaining_misfit"]


@pytest.mark.slow
def test_a_4_g_sensor_mass_at_40x_noise_is_named_at_the_defaults(model, tmp_path, capsys):
    """docs/diagnose.md, "The defaults at 40 x": ``simulate --model pelvis-sensors.toml --case 4 --specimen 11 --set
    m_sensor=0.004 --noise --seed 3 --noise-factor 2e-4``, diagnosed with the plain model at the defaults.

    Before the baseline was searched within the priors it ended outside them (a damping coefficient at 2 % of its
    prior's lower bound) and the tool named an attached resonator, the sensor-mass refit at 19.5 g.
    """
    import json
    from pathlib import Path

    from bayespelvis.cli.main import main
    from bayespelvis.io.uff import read_uff

    uff = tmp_path / "s40.uff"
    sensors = Path(__file__).parents[2] / "models" / "pelvis-sensors.toml"
    argv = ["simulate", "--model", sensors, "--case", "4", "--specimen", "11", "--set", "m_sensor=0.004"]
    assert main([str(a) for a in [*argv, "--noise", "--seed", "3", "--noise-factor", "2e-4", "--out", uff]]) == 0
    capsys.readouterr()
    out = diagnose(model, read_uff(uff), DiagnoseSettings(identify=False)).to_json()
    print(json.dumps({k: out[k] for k in ("missing_physics", "found", "improvement")}))
    assert out["missing_physics"] == "sensor_mass"
    est = next(c for c in out["candidates"] if c["name"] == "sensor_mass")["parameters"]["m_sensor"]
    assert abs(est["mean"] - 0.004) < 3 * est["sd"]  # the 99.7 % interval holds the truth
    assert not out["improvement"]["remaining_misfit"]


@pytest.mark.slow
def test_the_final_two_weighed_by_nested_sampling(model, sensor_mass_3x):
    """``nested=True``: the named refit and the baseline by nested sampling in a box about each MAP; at the paper's
    noise the posterior is near Gaussian, and the three estimates of log B agree."""
    _, rec = sensor_mass_3x
    out = diagnose(model, rec, replace(FAST, nested=True)).to_json()
    assert out["missing_physics"] == "sensor_mass"
    named = next(c for c in out["candidates"] if c["name"] == "sensor_mass")
    print({k: named[k] for k in named if k.startswith(("log_bayes", "nested"))})
    assert named["nested_edge_mass"] <= EDGE_MASS_LIMIT
    assert abs(named["log_bayes_factor_nested"] - named["log_bayes_factor"]) < LOG_BF_AGREEMENT + 3 * (
        np.sqrt(2) * named["nested_log_z_err"]
    )
