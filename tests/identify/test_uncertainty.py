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
