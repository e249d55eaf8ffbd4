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


G3 = 1.0 + 550.0 / (4.0 * 3.77)  # mode 2, case 3: a_r (Eq. 2)
G7 = G3 / np.sqrt(1.0 + 3.77 / (4.0 * 550.0))  # case 7: a_r / sqrt(b_r), b_r of Eq. 3 with f_k = 1


def test_implied_case1_damping_of_mode_2():  # type: ignore[no-untyped-def]
    """Mode 2: 0.38 % in cases 3 and 7 at 3.77 Hz."""
    implied, tol = rg.implied_case1_damping()
    by_hand = 0.5 * (0.38 / G3 + 0.38 / G7)
    assert implied[1] == pytest.approx(by_hand, rel=1e-12)
    assert tol[1] == pytest.approx(rg.HALF_DIGIT / (0.5 * (G3 + G7)) + rg.IMPLIED_RTOL * by_hand, rel=1e-12)


def test_first_order_deviation_inverts_the_gain():  # type: ignore[no-untyped-def]
    """Tables built as zeta(case) = a_r zeta_1 (1 + delta) / sqrt(b_r) give back delta (case 7 has f_k = 1)."""
    rng = np.random.default_rng(2)
    f = table3_frequencies_hz() * (1.0 + 1e-2 * rng.standard_normal((18, 7)))
    z1, delta = rng.uniform(0.01, 1.0, 18), rng.uniform(-0.06, 0.0, (18, 2))
    z = np.tile(z1[:, None], (1, 7))
    for j, (c, f_k) in enumerate(((2, 0.0), (6, 1.0))):
        b = 1.0 + f_k * f[:, c] / (4.0 * 550.0)
        z[:, c] = (1.0 + 550.0 / (4.0 * f[:, c])) * z1 * (1.0 + delta[:, j]) / np.sqrt(b)
    assert_allclose(rg.first_order_deviation(f, z), delta, rtol=0, atol=1e-12)


def test_the_models_own_f_c_columns_agree_after_the_f_k_correction(spec):  # type: ignore[no-untyped-def]
    """Case 7 (f_k = 1) and case 3 (f_k = 0) give the same deviation to 0.1 points for every mode of the model
    (0.02 measured); without the 1 / sqrt(b_r) of the stiffer pencil modes 12-18 would differ by 2.8-8.5 points."""
    d = rg.first_order_deviation(*rg.model_tables(spec, spec.geometry))
    assert np.abs(d[:, 0] - d[:, 1]).max() < 0.001


def _g3(f):  # type: ignore[no-untyped-def]
    return 1.0 + 550.0 / (4.0 * f)


def _g7(f):  # type: ignore[no-untyped-def]
    return _g3(f) / np.sqrt(1.0 + f / (4.0 * 550.0))


def test_implied_interval_of_mode_2():  # type: ignore[no-untyped-def]
    """Mode 2: 0.38 % in cases 3 and 7 at 3.77 Hz, both printed +- 0.005; a deviation down to -5 %."""
    lo, hi = rg.implied_interval(np.full(18, -0.05))
    assert lo[1] == pytest.approx(0.375 / _g7(3.765), rel=1e-12)  # the tighter column at each end
    assert hi[1] == pytest.approx(0.385 / (_g3(3.775) * 0.95), rel=1e-12)
    lo_up, _ = rg.implied_interval(np.zeros(18), np.full(18, 0.04))  # a positive deviation lowers the bottom
    assert lo_up[1] == pytest.approx(0.375 / (_g7(3.765) * 1.04), rel=1e-12)
    lo0, hi0 = rg.implied_interval(np.zeros(18))
    assert np.all(hi0[:6] > lo0[:6])


def test_an_empty_interval_is_not_a_margin(spec, shared_fields, monkeypatch):  # type: ignore[no-untyped-def]
    """No zeta_1 for both columns: margin inf (reported apart, null in the JSON), not a certificate."""
    si, sym, _ = shared_fields
    lo, hi = rg.implied_interval(np.zeros(18))
    monkeypatch.setattr(rg, "implied_interval", lambda d_min, d_max=None: (hi, lo))
    m = rg._margin_at(si, sym, rg.dashpot_boxes(spec.geometry), np.zeros(18), range(6)).margin
    assert m == np.inf and rg._finite(m) is None


def test_tolerable_deviation_is_where_the_margin_changes_sign(spec, shared_fields):  # type: ignore[no-untyped-def]
    si, sym, _ = shared_fields
    boxes = rg.dashpot_boxes(spec.geometry)
    d = rg.tolerable_deviation(si, sym, boxes, rtol=0.1)
    assert 0.05 < d < 0.5
    assert rg._margin_at(si, sym, boxes, np.full(18, -d), range(6)).margin > 0.0
    assert rg._margin_at(si, sym, boxes, np.full(18, -1.2 * d), range(6)).margin <= 0.0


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
    return rg.random_layout(spec.geometry, spec.geometry, rng)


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
    assert shared["unreachable"] and shared["tolerable_uniform_deviation"] > 0.1
    assert shared["margin_at_random_layout_range"] is not None
    sets = shared["minimal_unreachable_mode_sets"]
    assert sets and all(len(s) > 1 for s in sets)  # each mode alone is within reach, not all six together
    assert all(c > hi for c, hi in zip(shared["capacity_percent"], shared["interval_percent"][1], strict=True))
    assert d["shared"]["tables"]["within_print"] >= 158
    assert sorted(p.name for p in (tmp_path / "starts").iterdir()) == [
        "all_000.json",
        "all_001.json",
        "case1_000.json",
        "case1_001.json",
    ]


def test_one_mode_margin_is_exact(spec, shared_fields):  # type: ignore[no-untyped-def]
    """One mode, target = capacity + 2 tol: the margin is exactly 1 (the formula, the budgets 3 and 2, the maxima)."""
    si, sym, _ = shared_fields
    boxes = rg.dashpot_boxes(spec.geometry)
    for r in (1, 4):
        one, cap = si.restrict([r]), 3 * rg._support(si.restrict([r]), np.ones(1), *boxes[0])[0]
        cap += 2 * rg._support(sym.restrict([r]), np.ones(1), *boxes[1])[0]
        tol = np.array([0.1 * cap])
        cert = rg.separation(one, sym.restrict([r]), np.array([cap]) + 2 * tol, tol, boxes)
        assert cert.margin == pytest.approx(1.0, rel=1e-6)
        assert rg.separation(one, sym.restrict([r]), np.array([cap]), tol, boxes).margin < 0.0


def test_the_certificate_is_tight_at_its_maximising_dashpots(spec, shared_fields):  # type: ignore[no-untyped-def]
    """3 dashpots where alpha is attained (with their mirrors) and 2 where beta is: y . zeta / tol = 3 alpha + 2 beta,
    through the assembled damping matrix."""
    si, sym, _ = shared_fields
    implied, tol = rg.implied_case1_damping()
    t, e = implied[: rg.LOW_MODES] / 100.0, tol[: rg.LOW_MODES] / 100.0
    (si_lo, si_hi), (sy_lo, sy_hi) = rg.dashpot_boxes(spec.geometry)
    cert = rg.separation(si, sym, t, e, ((si_lo, si_hi), (sy_lo, sy_hi)))
    _, p_a, n_a = rg._support(si, cert.weights / e, si_lo, si_hi)
    _, p_b, n_b = rg._support(sym, cert.weights / e, sy_lo, sy_hi)
    g = dataclasses.replace(
        spec.geometry, dashpots_sacroiliac=(Dashpot(p_a, n_a),) * 3, dashpots_symphysis=(Dashpot(p_b, n_b),) * 2
    )
    z = _first_order_damping(spec, g)
    assert cert.weights @ (z / e) == pytest.approx(3 * cert.alpha + 2 * cert.beta, rel=1e-6)
