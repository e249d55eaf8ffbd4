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
