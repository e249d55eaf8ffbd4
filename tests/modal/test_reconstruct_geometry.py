"""The geometry reconstruction of issue 15 (``analysis/reconstruct_geometry.py``).

Ground truth: the assembled damping matrix of the model (the certificate's algebra is checked against it on
random dashpot layouts), the printed tables (rounding), and hand-computed implied damping.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from numpy.testing import assert_allclose

sys.path.insert(0, str(Path(__file__).parents[2] / "analysis"))
import reconstruct_geometry as rg

from bayespelvis.model.assembly import build_model
from bayespelvis.model.cases import CASES
from bayespelvis.model.families.pelvis import Dashpot
from bayespelvis.model.paper import table3_frequencies_hz, table4_percent
from bayespelvis.model.spec import load_model

MATRIX_RTOL = 1e-12  # the same geometry through the vector: the same matrices up to round-off
DAMPING_RTOL = 1e-9  # first-order modal damping from the joint fields against the assembled C


@pytest.fixture(scope="module")
def spec():  # type: ignore[no-untyped-def]
    return load_model()


@pytest.fixture(scope="module")
def shared_fields(spec):  # type: ignore[no-untyped-def]
    return rg._joint_fields(spec, spec.geometry)


def _matrices(spec, g):  # type: ignore[no-untyped-def]
    m = build_model(dataclasses.replace(spec, geometry=g))
    th = CASES[1].theta(m)
    return m.matrix("M", th), m.matrix("K", th), m.matrix("C", th)


def test_the_vector_round_trip_gives_the_same_matrices(spec):  # type: ignore[no-untyped-def]
    x = rg.to_vector(spec.geometry)
    assert x.shape == (len(rg.FIELDS),) == (66,)
    for a, b in zip(_matrices(spec, rg.to_geometry(x, spec.geometry)), _matrices(spec, spec.geometry), strict=True):
        assert_allclose(a, b, rtol=MATRIX_RTOL, atol=MATRIX_RTOL * np.abs(b).max())


def test_the_search_box_holds_the_shared_geometry(spec):  # type: ignore[no-untyped-def]
    x = rg.to_vector(spec.geometry)
    lo, hi = rg.bounds(x)
    assert np.all(lo < hi) and np.all(lo <= x) and np.all(x <= hi)
    point = [i for i, (_, kind) in enumerate(rg.FIELDS) if kind == "point"]
    assert_allclose((hi - lo)[point].max(), 2 * rg.POINT_BOX_M)


def test_implied_case1_damping_of_mode_2():  # type: ignore[no-untyped-def]
    """Mode 2: 0.38 % in cases 3 and 7 at 3.77 Hz, gain 1 + 550 / (4 x 3.77)."""
    implied, tol = rg.implied_case1_damping()
    by_hand = 0.38 / (1.0 + 550.0 / (4.0 * 3.77))
    assert implied[1] == pytest.approx(by_hand, rel=1e-12)
    assert tol[1] == pytest.approx(rg.HALF_DIGIT / (1.0 + 550.0 / (4.0 * 3.77)) + rg.IMPLIED_RTOL * by_hand)


def test_first_order_deviation_inverts_the_gain():  # type: ignore[no-untyped-def]
    """Tables built as zeta(f_c = 1) = g_r zeta_1 (1 + delta_r) give back delta; the implied zeta_1 divides by it."""
    rng = np.random.default_rng(2)
    f = table3_frequencies_hz() * (1.0 + 1e-3 * rng.standard_normal((18, 7)))
    z1, delta = rng.uniform(0.01, 1.0, 18), rng.uniform(-0.06, 0.0, 18)
    z = np.tile(z1[:, None], (1, 7))
    for c in (2, 6):
        z[:, c] = (1.0 + 550.0 / (4.0 * f[:, c])) * z1 * (1.0 + delta)
    assert_allclose(rg.first_order_deviation(f, z), delta, rtol=0, atol=1e-12)
    plain, _ = rg.implied_case1_damping()
    corrected, _ = rg.implied_case1_damping(delta)
    assert_allclose(corrected, plain / (1.0 + delta), rtol=1e-12)


@pytest.mark.parametrize(("offset", "inside"), [(0.0, True), (0.0049, True), (-0.0049, True), (0.0051, False)])
def test_within_print_is_half_the_last_digit(offset, inside):  # type: ignore[no-untyped-def]
    f3, z4 = table3_frequencies_hz(), table4_percent()
    f = f3.copy()
    f[8, 2] += offset
    s = rg.summary(f, z4)
    assert s["within_print"] == (252 if inside else 251)
    assert [(e["table"], e["mode"], e["case"]) for e in s["outside"]] == ([] if inside else [("3", 9, 3)])
    dz = rg.dead_zone(rg.residuals(f, z4))[:252]
    assert (np.abs(dz).max() == 0.0) == inside


def _first_order_damping(spec, g):  # type: ignore[no-untyped-def]
    """Low modes' first-order damping phi^T C phi / (2 omega) from the assembled matrices (independent path)."""
    m, k, c = _matrices(spec, g)
    w2, phi = scipy.linalg.eigh(k, m)
    phi = phi[:, : rg.LOW_MODES]
    return np.einsum("ir,ij,jr->r", phi, c, phi) / (2.0 * np.sqrt(w2[: rg.LOW_MODES]))


def _random_layout(spec, rng):  # type: ignore[no-untyped-def]
    (si_lo, si_hi), (sy_lo, sy_hi) = rg.dashpot_boxes(spec.geometry)
    si = tuple(Dashpot(rng.uniform(si_lo, si_hi), rng.normal(size=3)) for _ in range(3))
    sym = tuple(Dashpot(rng.uniform(sy_lo, sy_hi), rng.normal(size=3)) for _ in range(2))
    si = tuple(Dashpot(d.point, d.direction / np.linalg.norm(d.direction)) for d in si)
    sym = tuple(Dashpot(d.point, d.direction / np.linalg.norm(d.direction)) for d in sym)
    return dataclasses.replace(spec.geometry, dashpots_sacroiliac=si, dashpots_symphysis=sym)


def test_joint_fields_give_the_assembled_damping(spec, shared_fields):  # type: ignore[no-untyped-def]
    """The fields (with the mirror joint) reproduce phi^T C phi / (2 omega) of random layouts, any direction."""
    si, sym, _ = shared_fields
    rng = np.random.default_rng(3)
    for _ in range(5):
        g = _random_layout(spec, rng)
        p_si = np.array([d.point for d in g.dashpots_sacroiliac])
        n_si = np.array([d.direction for d in g.dashpots_sacroiliac])
        p_sy = np.array([d.point for d in g.dashpots_symphysis])
        n_sy = np.array([d.direction for d in g.dashpots_symphysis])
        z = sum(rg._columns(si, p[None], n[None])[0] for p, n in zip(p_si, n_si, strict=True))
        z = z + sum(rg._columns(sym, p[None], n[None])[0] for p, n in zip(p_sy, n_sy, strict=True))
        assert_allclose(z, _first_order_damping(spec, g), rtol=DAMPING_RTOL)


def test_support_is_the_maximum_over_the_region(shared_fields, spec):  # type: ignore[no-untyped-def]
    si, _, _ = shared_fields
    (lo, hi), _ = rg.dashpot_boxes(spec.geometry)
    rng = np.random.default_rng(4)
    y = rng.normal(size=rg.LOW_MODES) / 1e-4
    best, p, n = rg._support(si, y, lo, hi)
    assert float(y @ rg._columns(si, p[None], n[None])[0]) == pytest.approx(best, rel=1e-9)
    pts = rng.uniform(lo, hi, size=(4000, 3))
    dirs = rng.normal(size=(20, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    assert (rg._columns(si, pts, dirs) @ y).max() <= best * (1 + 1e-9)


def test_a_realised_layout_is_never_declared_out_of_reach(spec):  # type: ignore[no-untyped-def]
    """Targets = the first-order damping of a layout of the 8 dashpots: the margin must not be positive."""
    rng = np.random.default_rng(5)
    boxes = rg.dashpot_boxes(spec.geometry)
    for _ in range(2):
        g = _random_layout(spec, rng)
        si, sym, _ = rg._joint_fields(spec, g)
        z = _first_order_damping(spec, g)
        assert rg.separation(si, sym, z, 0.01 * z, boxes).margin <= 0.0


def test_the_certificate_bounds_every_layout(spec, shared_fields):  # type: ignore[no-untyped-def]
    """For the shared geometry's implied targets: y . zeta / tol <= 3 alpha + 2 beta for random layouts."""
    si, sym, _ = shared_fields
    implied, tol = rg.implied_case1_damping()
    t, e = implied[: rg.LOW_MODES] / 100.0, tol[: rg.LOW_MODES] / 100.0
    cert = rg.separation(si, sym, t, e, rg.dashpot_boxes(spec.geometry))
    assert cert.margin > 1.0  # the shared geometry, uncorrected first order: 2.37 tolerances short
    rng = np.random.default_rng(6)
    for _ in range(20):
        z = _first_order_damping(spec, _random_layout(spec, rng))
        assert cert.weights @ (z / e) <= 3 * cert.alpha + 2 * cert.beta + 1e-9
        assert cert.weights @ (z / e) < cert.weights @ (t / e) - np.abs(cert.weights).sum()


def test_the_shared_geometry_stays_within_its_stated_errors(spec):  # type: ignore[no-untyped-def]
    """docs/geometry.md: 158 of the 252 printed numbers within print, the rest within the [reproduction] bounds."""
    s = rg.summary(*rg.model_tables(spec, spec.geometry))
    assert s["within_print"] >= 158
    bound_f = np.array(spec.reproduction["max_rel_freq_err_per_case"])
    bound_z = np.array(spec.reproduction["max_abs_damping_err_pp_per_case"])
    assert np.all(np.array(s["max_rel_freq_err_per_case"]) <= bound_f * (1 + 1e-9))
    assert np.all(np.array(s["max_abs_damping_err_pp_per_case"]) <= bound_z * (1 + 1e-9))


@pytest.mark.slow
def test_the_script_runs_end_to_end(tmp_path):  # type: ignore[no-untyped-def]
    """Two starts, a few evaluations: the report has both geometries, the bound and the starts' files."""
    import json

    rg.main(["--out", str(tmp_path), "--starts", "2", "--polish", "1", "--workers", "1", "--nfev", "3", "2"])
    d = json.loads((tmp_path / "reconstruct_geometry.json").read_text())
    assert len(d["stage_case1"]) == 2 and len(d["stage_all"]) == 2
    shared = d["shared"]["damping_bound"]
    assert shared["unreachable"] and shared["tolerance_factor_still_unreachable"] > 2.0
    sets = shared["minimal_unreachable_mode_sets"]
    assert sets and all(len(s) > 1 for s in sets)  # each mode alone is within reach, not all six together
    assert all(c > t for c, t in zip(shared["capacity_percent"], shared["implied_case1_damping_percent"], strict=True))
    assert d["shared"]["tables"]["within_print"] >= 158
    assert sorted(p.name for p in (tmp_path / "starts").iterdir()) == [
        "all_000.json",
        "all_001.json",
        "case1_000.json",
        "case1_001.json",
    ]
