"""The statistics of diagnose against independent truths: null spaces, Eq. 8 calibration, scores, FDR."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import stats

from bayespelvis.diagnose.baseline import baseline_state, whiten
from bayespelvis.diagnose.candidates import FAMILIES, FAMILY_OFFERED, library
from bayespelvis.diagnose.consistency import consistency_test, null_space
from bayespelvis.diagnose.detect import detect, null_draws
from bayespelvis.diagnose.localize import benjamini_hochberg, cell_index, modal_bands, mode_bands
from bayespelvis.diagnose.screen import extended_model, extended_theta, screen
from bayespelvis.frf.data import simulate
from bayespelvis.frf.grids import FrequencyGrid
from bayespelvis.frf.synthesis import frf_direct
from tests.conftest import specimen

LINES = FrequencyGrid.from_array(np.arange(0.0, 551.0, 4.0), "4 Hz")  # 138 lines: fast, every test statistic valid


@pytest.fixture(scope="module")
def truth(model):
    return specimen(model, 7, seed=31)


@pytest.fixture(scope="module")
def clean(model, truth):
    return simulate(model, truth, LINES, noise=True, rng=np.random.default_rng(5))


def _linearised_baseline(model, data, theta):
    """The fit to first order: the residual at the truth with the Jacobian's span projected out."""
    base = baseline_state(model, data, theta, model.free_parameters("B"), data.noise_g)
    return replace(base, residual=base.project_out(base.residual))


def test_null_space_holds_what_no_structure_excites(model):
    n = null_space(model.output_map)
    assert n.shape == (28, 10)  # 28 outputs of 18 rigid-body dofs
    assert_allclose(n.T @ n, np.eye(10), atol=1e-12)
    assert_allclose(n.T @ model.output_map, 0.0, atol=1e-12)


def test_consistency_gives_g_and_finds_a_wrong_channel(model, truth):
    rec = simulate(model, truth, "modal", noise=True, rng=np.random.default_rng(2))
    h = rec.H[:, ::10]
    rng = np.random.default_rng(0)
    ok = consistency_test(model.output_map, h, rec.noise_g, rng, n_boot=300)
    assert_allclose(ok.g_estimate, rec.noise_g, rtol=0.02)  # 10 combinations x 1101 lines: SE 1 %
    assert ok.p_value > 0.01
    delayed = h * np.exp(-1j * 2 * np.pi * rec.frequency_hz[::10] * 3e-4)  # a delay common to every channel
    assert consistency_test(model.output_map, delayed, rec.noise_g, rng, n_boot=300).p_value > 0.01
    bad = h.copy()
    bad[11] *= 1.01  # a 1 % gain error on one channel
    res = consistency_test(model.output_map, bad, rec.noise_g, rng, n_boot=300)
    assert res.p_value < 0.01 and res.worst_channel == 11


def _clean_null(model, truth, subs, data_seed, null_seed, n_boot=300):
    """A clean recording's linearised baseline, its screen of ``subs``, the map's cells and the bootstrap null."""
    data = simulate(model, truth, LINES, noise=True, rng=np.random.default_rng(data_seed))
    base = _linearised_baseline(model, data, truth)
    scr = screen(base, subs)
    bands = modal_bands(model, truth, data.frequency_hz)
    cells = cell_index(28, data.frequency_hz.size, bands)
    nd = null_draws(base, scr, cells, 28 * len(bands.labels), np.random.default_rng(null_seed), n_boot=n_boot)
    return base, scr, cells, nd


def test_omnibus_and_scores_are_calibrated_for_eq8_noise(model, truth):
    """Clean recordings: the detection p-values are uniform (KS), so the stated false-alarm rate holds."""
    subs = [c for c in library(model) if c.family != "attached_resonator"][:12]
    p_omni, p_det = [], []
    for seed in range(24):
        base, scr, _, nd = _clean_null(model, truth, subs, 100 + seed, seed)
        det = detect(base, scr, nd)
        p_omni.append(det.p_omnibus)
        p_det.append(det.p_value)
        if seed == 0:
            assert_allclose(nd.omnibus.mean(), base.dof, rtol=0.01)  # E ||(I - P) e||^2 = 2NF - p
            # Eq. 8: the whitened |e|^2 / (g^2 / 2) = 2 n_n^2 per complex residual (chi^2_1 scaled by 2): variance
            # 8 per residual, twice a circular Gaussian's 4 (chi^2_2); 300 draws give the variance to ~8 %
            assert_allclose(nd.omnibus.var(), 8 * base.data.H.size, rtol=0.25)
    assert stats.kstest(p_omni, "uniform").pvalue > 0.01
    assert np.mean(np.array(p_det) < 0.05) < 0.25  # conservative (Bonferroni over two): at most ~5 % expected


def test_score_of_a_small_effect_is_the_likelihood_ratio_of_the_refit(model, truth):
    """In the linear regime z^2 equals 2 x the log-likelihood gain of refitting with the candidate."""
    from bayespelvis.diagnose.select import map_fit

    cand = next(c for c in library(model) if c.family == "sensor_mass")
    ext = extended_model(model, cand)
    t_ext = extended_theta(ext, truth, model, cand)
    t_ext[ext.parameters.index("m_sensor")] = 3e-5  # ~11 SD of the score on these 138 lines
    data = simulate(ext, t_ext, LINES, noise=True, rng=np.random.default_rng(9))
    names = model.free_parameters("B")
    _, res0, full0 = map_fit(model, data, names, truth, data.noise_g)
    base = baseline_state(model, data, full0, names, data.noise_g)
    scr = screen(base, [cand])
    _, res1, _ = map_fit(ext, data, (*names, "m_sensor"), t_ext, data.noise_g)
    lr = 2 * (res1.log_prob - res0.log_prob)  # flat priors inside the box: the log-likelihood gain
    assert scr.z[0] > 5
    assert_allclose(scr.z[0] ** 2, lr, rtol=0.1)  # equal to first order; measured 106 against 114 at z ~ 10
    assert_allclose(scr.psi_one_step[0], 3e-5, rtol=0.3)  # within a few of its SDs (9 %) of the truth


def test_signature_is_the_derivative_of_the_extended_model(model, truth, clean):
    base = baseline_state(model, clean, truth, model.free_parameters("B"), clean.noise_g)
    for cand in [c for c in library(model) if c.family in ("support_stiffness", "time_delay")][:2]:
        ext = extended_model(model, cand)
        t = extended_theta(ext, truth, model, cand)
        i = ext.parameters.index(cand.parameter)
        step = 1e-7 * (ext.parameters.nominal[i] or 1e-4)  # a support of 9 springs at 1e4 N/m moves mode 1 by ~50 %
        tp, tm = t.copy(), t.copy()
        tp[i] += step
        tm[i] -= step
        fd = whiten((frf_direct(ext, tp, clean.omega) - frf_direct(ext, tm, clean.omega)) / (2 * step), base.sigma)
        scr = screen(base, [cand])
        assert_allclose(scr.norm[0], np.linalg.norm(base.project_out(fd)), rtol=1e-4)


def test_benjamini_hochberg_matches_the_step_up_rule():
    p = np.array([0.001, 0.008, 0.039, 0.041, 0.042, 0.06, 0.074, 0.205, 0.212, 0.216])
    # step-up at q = 0.05, m = 10: the largest k with p_(k) <= 0.005 k is k = 2
    assert benjamini_hochberg(p, 0.05).tolist() == [True, True] + [False] * 8
    assert benjamini_hochberg(p, 0.2).sum() == 7  # q = 0.2: p_(7) = 0.074 <= 0.14, p_(8..10) > 0.16, 0.18, 0.2
    assert not benjamini_hochberg(np.full(5, 0.9), 0.05).any()


def test_mode_bands_cover_the_axis_and_keep_narrow_modes():
    f = np.arange(0.0, 101.0)
    b = mode_bands(f, np.array([20.0, 50.2, 50.4]), np.array([0.01, 0.005, 0.005]))
    assert b.line_band.shape == f.shape and b.line_band.min() == 0
    assert "modes 2-3" in b.labels and b.labels[0] == "gap"
    assert np.all(np.diff(b.line_band) >= 0)


def test_library_names_the_issue_families(model):
    fams = {c.family for c in library(model)}
    assert fams == set(FAMILIES) - set(FAMILY_OFFERED)  # the pelvis family offers none of its own


def test_modal_table_sds_follow_the_fit_s_covariance(model, truth, clean):
    """The modal SDs come from the fit's Gauss-Newton covariance: they double with the noise amplitude, and
    the frequency SD of each mode matches the delta method ``sqrt(grad f^T C grad f)`` (finite differences)."""
    from bayespelvis.workflows.diagnose import _mode_sd, _model_modes

    names = model.free_parameters("B")
    base = baseline_state(model, clean, truth, names, clean.noise_g)
    poles, _ = _model_modes(base)
    f_sd, z_sd = _mode_sd(base, poles.size, np.random.default_rng(0))
    base2 = baseline_state(model, clean, truth, names, 2 * clean.noise_g)
    f_sd2, _ = _mode_sd(base2, poles.size, np.random.default_rng(0))
    assert np.all(f_sd > 0) and np.all(z_sd > 0)
    assert_allclose(f_sd2, 2 * f_sd, rtol=0.02)  # same draws: linear in g up to the solver's curvature
    idx = model.parameters.indices(names)
    grad = np.empty((poles.size, idx.size))
    for j, i in enumerate(idx):
        h = 1e-6 * abs(truth[i]) + 1e-9
        tp, tm = truth.copy(), truth.copy()
        tp[i] += h
        tm[i] -= h
        grad[:, j] = (np.abs(_model_modes(base, tp)[0]) - np.abs(_model_modes(base, tm)[0])) / (4 * np.pi * h)
    delta = np.sqrt(np.einsum("mi,ij,mj->m", grad, base.covariance, grad))
    # 200 draws: the SD's own sampling error is 1/sqrt(2 * 199) = 5 %; 4 of it
    assert_allclose(f_sd, delta, rtol=0.2)


def test_the_estimated_noise_level_s_standard_error_matches_repeated_recordings(model):
    """``g2_relative_sd`` against the spread of ``g_hat^2`` over 400 independent Eq. 8 noise records."""
    rng = np.random.default_rng(8)
    shape = (28, 300)
    est = [consistency_test(model.output_map, eq8_noise_of(shape, rng), None, rng).g_estimate ** 2 for _ in range(400)]
    stated = consistency_test(model.output_map, eq8_noise_of(shape, rng), None, rng).g2_relative_sd
    # 400 records: the SD's own sampling error is 1/sqrt(2 * 399) = 3.5 %; 4 of it
    assert_allclose(np.std(est, ddof=1) / np.mean(est), stated, rtol=0.15)


def eq8_noise_of(shape, rng):
    from bayespelvis.frf.noise import eq8_noise

    return eq8_noise(shape, 1.0, rng)


def test_an_estimated_noise_level_widens_the_null_by_its_standard_error(model, truth, clean):
    """The omnibus null with ``g`` estimated: its variance grows by ``(E S)^2 sd_g2^2`` (delta method)."""
    base = _linearised_baseline(model, clean, truth)
    scr = screen(base, library(model)[:3])
    bands = modal_bands(model, truth, clean.frequency_hz)
    cells = cell_index(28, clean.frequency_hz.size, bands)
    n_cells = 28 * len(bands.labels)
    known = null_draws(base, scr, cells, n_cells, np.random.default_rng(1), 1500)
    sd_g2 = 0.01
    est = null_draws(base, scr, cells, n_cells, np.random.default_rng(1), 1500, g2_relative_sd=sd_g2)
    expect = np.var(known.omnibus) + (np.mean(known.omnibus) * sd_g2) ** 2
    assert_allclose(np.var(est.omnibus), expect, rtol=0.15)  # 1500 draws: SE of a variance 3.7 %


def test_min_p_over_families_is_calibrated_and_gives_each_family_its_share(model, truth):
    """The scores' decision is the min-p over families: uniform p under the null (KS), and a family of one
    sub-candidate tested at its share of the level, not at the level of the largest of the library's 414 scores."""
    subs = library(model)
    n_fam = len(set(c.family for c in subs))
    p_scores = []
    for seed in range(24):
        base, scr, cells, nd = _clean_null(model, truth, subs, 300 + seed, seed)
        p_scores.append(detect(base, scr, nd).p_scores)
        if seed == 0:
            _check_shares(base, scr, subs, cells, nd.cell_mean.size, n_fam)
    assert stats.kstest(p_scores, "uniform").pvalue > 0.01


def _check_shares(base, scr, subs, cells, n_cells, n_fam):
    """On 4000 draws: a one-sub-candidate family at its share of the level, and the power that buys."""
    from dataclasses import replace

    from scipy.stats import chi2

    alpha = 0.005
    nd = null_draws(base, scr, cells, n_cells, np.random.default_rng(7), n_boot=4000)
    z_one = np.sqrt(nd.critical_statistic("sensor_mass", alpha))  # one one-sided sub-candidate
    z_largest = np.sqrt(np.quantile(nd.overall_max, 1 - alpha))
    z_share = np.sqrt(chi2.isf(2 * alpha / n_fam, 1))  # one-sided, Bonferroni share alpha / n_fam
    assert z_one < 0.8 * z_largest
    # the heavy-tailed grids take a little more than their share (bayespelvis.diagnose.detect): measured 3.32 / 3.19
    assert_allclose(z_one, z_share, rtol=0.1)
    assert_allclose(nd.effective_count("sensor_mass"), 1.0, rtol=0.15)  # its own chi-bar^2 tail
    assert nd.effective_count("attached_resonator") > 5  # a grid of correlated points: few independent
    # a sensor mass whose score is halfway between the two critical values: detected, and only by the min-p
    i = next(k for k, c in enumerate(subs) if c.family == "sensor_mass")
    z_now = float(scr.z[i])
    shifted = replace(base, residual=base.residual - (0.5 * (z_one + z_largest) - z_now) * scr.unit[:, i])
    scr2 = screen(shifted, subs)
    det = detect(shifted, scr2, nd)
    assert det.p_scores < alpha
    assert nd.p_value(nd.overall_max, float(scr2.statistic.max())) > alpha  # the largest score over all: missed


def test_a_refit_does_not_start_from_a_one_step_estimate_that_overshoots(model, truth):
    """A one-step estimate far beyond the effect (here 30 x it): the refit starts from a backtracked step, the
    null or the equation-error search, never from a start worse than the baseline it extends."""
    from bayespelvis.bayes.likelihood import FRFLikelihood
    from bayespelvis.bayes.posterior import Posterior
    from bayespelvis.diagnose.select import _clip_into, _one_step_starts, _start

    cand = next(c for c in library(model) if c.family == "sensor_mass")
    ext = extended_model(model, cand)
    t_ext = extended_theta(ext, truth, model, cand)
    i = ext.parameters.index(cand.parameter)
    t_ext[i] = 3e-5
    data = simulate(ext, t_ext, LINES, noise=True, rng=np.random.default_rng(9))
    names = model.free_parameters("B")
    base = baseline_state(model, data, truth, names, data.noise_g)  # the start needs no fit: the truth will do
    scr = replace(screen(base, [cand]), psi_one_step=np.array([9e-4]))
    starts = _one_step_starts(base, scr, 0, ext)
    assert_allclose([t[i] for t in starts], [9e-4, 4.5e-4, 2.25e-4, cand.null_value], rtol=1e-12)
    ext_names = (*names, cand.parameter)
    post = Posterior(FRFLikelihood(ext, data, ext_names, fixed=starts[-1], g=data.noise_g))
    idx = ext.parameters.indices(ext_names)

    def lp(t):
        return float(post.log_prob(post.to_x(_clip_into(post, t[idx]))))

    assert lp(starts[0]) < lp(starts[-1])  # the premise: the overshooting start is worse than the baseline
    chosen = _start(base, scr, 0, ext, ext_names)
    assert lp(chosen) >= lp(starts[-1]) and chosen[i] != 9e-4
