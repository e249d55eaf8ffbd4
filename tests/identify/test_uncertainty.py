"""Linearized uncertainty: pole standard deviations (see test_poleres) and the MAC loss noise allows."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.testing import assert_allclose

from bayespelvis.identify._input import prepare
from bayespelvis.identify.lsfd import lsfd
from bayespelvis.identify.uncertainty import expected_mac_loss, pole_covariance
from bayespelvis.modal.tracking import mac_matrix
from tests.identify.conftest import modal_system

F = np.linspace(20.0, 200.0, 361)


def test_expected_mac_loss_matches_monte_carlo():
    clean, poles, shapes = modal_system(F, [50.0, 90.0, 150.0], [0.02, 0.01, 0.015], n_out=6, seed=3)
    g = 3e-3 * float(np.max(np.abs(clean.H)))
    losses = []
    for seed in range(80):
        rng = np.random.default_rng(seed)
        e = g / np.sqrt(2) * (rng.normal(size=clean.H.shape) + 1j * rng.normal(size=clean.H.shape))
        fit = lsfd(prepare(replace(clean, H=clean.H + e)), poles)
        losses.append(1 - np.diag(mac_matrix(shapes, fit.shapes)))
    predicted = expected_mac_loss(prepare(replace(clean, noise_g=g)), poles)
    assert_allclose(np.mean(losses, axis=0), predicted, rtol=0.25)


def test_pole_covariance_noise_level_sources():
    clean, poles, _ = modal_system(F, [50.0, 90.0], [0.02, 0.01], n_out=3, seed=3)
    assert pole_covariance(prepare(replace(clean, noise_g=1e-6)), poles).sigma_source == "data"
    assert pole_covariance(prepare(clean), poles, sigma=1e-6).sigma_source == "given"
    assert pole_covariance(prepare(clean), poles).sigma_source == "residual"


def test_polymax_standard_deviations_match_the_monte_carlo_spread_of_its_estimates():
    """40 noise draws through PolyMAX at its defaults: the reported SDs predict the spread of its own estimates.

    With 40 draws the sample SD has a relative standard error of ~11 %; the bound (30 %) is ~2.7 of those.
    The truth is the generating system's poles: no bias beyond 4 standard errors of the mean.
    """
    from bayespelvis.identify import polymax

    clean, poles, _ = modal_system(F, [50.0, 90.0, 150.0], [0.02, 0.01, 0.015], n_out=4, seed=1)
    g = 1e-3 * float(np.max(np.abs(clean.H)))
    est, sds = [], []
    for seed in range(40):
        rng = np.random.default_rng(500 + seed)
        e = g / np.sqrt(2) * (rng.normal(size=clean.H.shape) + 1j * rng.normal(size=clean.H.shape))
        r = polymax(replace(clean, H=clean.H + e, noise_g=g), order_max=20, subbands=None)
        assert r.n_modes == 3, r.frequency_hz
        est.append(np.r_[r.frequency_hz, r.damping_ratio])
        sds.append(np.r_[r.std_frequency_hz, r.std_damping_ratio])
    est, sds = np.array(est), np.array(sds)
    ratio = est.std(axis=0, ddof=1) / sds.mean(axis=0)
    assert np.all(np.abs(ratio - 1) < 0.30), ratio
    truth = np.r_[np.imag(poles) / (2 * np.pi), -np.real(poles) / np.abs(poles)]
    z = (est.mean(axis=0) - truth) / (sds.mean(axis=0) / np.sqrt(len(est)))
    assert np.all(np.abs(z) < 4), z
