"""PolyMAX + LSFD: generic systems of every FRF type, several references, close modes, the pelvis cases."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.frf.data import simulate
from bayespelvis.identify import RationalOptions, polymax
from bayespelvis.identify.evaluation import compare, pelvis_truths
from bayespelvis.identify.lsfd import modal_synthesis
from bayespelvis.modal.tracking import mac_matrix
from bayespelvis.model.cases import CASES
from tests.identify.conftest import modal_system

FREQUENCY_RTOL_CLEAN = 1e-6
DAMPING_RTOL_CLEAN = 1e-3
# the issue's checks against the exact poles
ISSUE_FREQUENCY_PCT_CLEAN, ISSUE_DAMPING_PCT_CLEAN, ISSUE_MAC_CLEAN = 0.01, 0.5, 0.999


@pytest.mark.parametrize("kind", ["receptance", "mobility", "accelerance"])
def test_polymax_recovers_a_generic_system_of_any_frf_type(kind):
    f = np.linspace(0.0, 500.0, 2001)
    modes = [40.0, 95.0, 180.0, 260.0, 410.0]
    data, poles, shapes = modal_system(f, modes, [0.01, 0.02, 0.005, 0.015, 0.01], n_out=6, kind=kind)
    r = polymax(data, order_max=30)
    assert r.n_modes == 5, r.warnings
    assert_allclose(r.frequency_hz, poles.imag / (2 * np.pi), rtol=FREQUENCY_RTOL_CLEAN)
    assert_allclose(r.damping_ratio, -poles.real / np.abs(poles), rtol=DAMPING_RTOL_CLEAN)
    assert np.all(np.diag(mac_matrix(shapes, r.shapes)) > 0.99999)
    assert r.kind == kind and r.diagram is not None


def test_polymax_with_two_references():
    rng = np.random.default_rng(11)
    f = np.linspace(0.0, 300.0, 1201)
    w = 2 * np.pi * f
    wn = 2 * np.pi * np.array([50.0, 51.0, 140.0])
    poles = -0.01 * wn + 1j * wn
    psi = rng.normal(size=(6, 3))
    part = rng.normal(size=(2, 3))
    h = np.stack([modal_synthesis(w, poles, psi * part[i] / (2j * poles.imag)) for i in range(2)], axis=1)
    r = polymax((f, h), order_max=20)
    assert r.n_modes == 3, r.warnings
    assert_allclose(r.poles, poles, rtol=1e-7)
    assert r.participation.shape == (2, 3) and r.residues.shape == (6, 2, 3)
    assert np.all(np.diag(mac_matrix(psi, r.shapes)) > 0.9999)
    assert np.all(np.diag(mac_matrix(part, r.participation)) > 0.9999)


@pytest.mark.parametrize("noise_rel", [0.0, 2e-4])
def test_two_modes_0p2_hz_apart_are_both_found_or_reported(noise_rel):
    f = np.arange(30.0, 70.0, 0.05)
    data, poles, _ = modal_system(f, [45.0, 50.0, 50.2], [0.01, 0.01, 0.01], n_out=8, seed=2, noise_rel=noise_rel)
    r = polymax(data, order_max=30, subbands=None)
    found = all(np.min(np.abs(r.frequency_hz - p.imag / (2 * np.pi))) < 0.05 for p in poles[1:])
    warned = any("may not be separated" in w for w in r.warnings)
    assert found or warned, (r.frequency_hz, r.warnings)
    if noise_rel == 0:
        assert found and r.n_modes == 3


def test_a_mode_the_orders_cannot_hold_is_reported_with_band_and_orders():
    f = np.linspace(0.0, 200.0, 801)
    data, _, _ = modal_system(f, [30.0, 60.0, 100.0, 150.0], [0.01] * 4, n_out=4)
    r = polymax(data, order_max=5, order_min=2, subbands=None)
    assert r.n_modes < 4
    missing = [w for w in r.warnings if "missing mode" in w]
    assert missing and all("band 0-200 Hz" in w and "orders 2-5" in w for w in missing)


def test_the_diagram_marks_the_selected_poles(case7_clean):
    r = polymax(case7_clean.band(100.0, 200.0), order_max=30, subbands=None, uncertainty=False)
    d = r.diagram
    assert d is not None
    assert d.poles.size == d.order.size == d.status.size == d.shapes.shape[1] == d.cluster.size
    assert np.sum(d.selected) == r.n_modes
    assert set(d.status[d.selected]) == {"s"}
    assert_allclose(np.sort(d.poles[d.selected]), np.sort(r.info["selected_poles"]))
    # the refinement moves each selected pole by a small fraction of its half bandwidth on noise-free data
    half = np.abs(r.poles) * np.maximum(r.damping_ratio, 2e-3)
    assert np.all(np.abs(np.sort_complex(r.poles) - np.sort_complex(d.poles[d.selected])) < 0.05 * half)


def _check(result, truth, freq_pct, damp_pct, mac_min, damp_sd=None):
    c = compare(result, truth)
    assert c.n_found == 18, (c.found, result.warnings)
    assert np.max(np.abs(c.frequency_error_pct)) <= freq_pct
    z_ok = np.abs(c.damping_error_pct) <= damp_pct
    if damp_sd is not None:
        z_ok |= np.abs(c.damping_error_sd) <= damp_sd
    assert np.all(z_ok), c.damping_error_pct
    assert np.min(c.mac) >= mac_min
    return c


def test_polymax_case7_noise_free_recovers_the_18_exact_poles(model, case7_clean):
    r = polymax(case7_clean)
    _check(r, pelvis_truths(model, CASES[7].theta(model))["exact"], 0.01, 0.5, 0.999)


@pytest.mark.slow
@pytest.mark.parametrize("case", range(1, 8))
def test_polymax_noise_free_all_cases(model, case):
    theta = CASES[case].theta(model)
    r = polymax(simulate(model, theta, "modal"))
    _check(r, pelvis_truths(model, theta)["exact"], ISSUE_FREQUENCY_PCT_CLEAN, ISSUE_DAMPING_PCT_CLEAN, ISSUE_MAC_CLEAN)


# the noisy pelvis at the defaults, and the warning that names a merged pair by its mode: test_defaults.py


def test_options_object_and_keywords_give_the_same_fit():
    f = np.linspace(0.0, 300.0, 1201)
    data, _, _ = modal_system(f, [40.0, 95.0, 180.0], [0.01, 0.02, 0.01], n_out=4)
    by_keywords = polymax(data, order_max=20, subbands=None)
    by_object = polymax(data, options=RationalOptions(order_max=20, subbands=None))
    overridden = polymax(data, options=RationalOptions(order_max=40), order_max=20, subbands=None)
    assert_allclose(by_object.poles, by_keywords.poles, rtol=0)
    assert_allclose(overridden.poles, by_keywords.poles, rtol=0)
