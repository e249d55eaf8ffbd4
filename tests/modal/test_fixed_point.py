"""The fixed-point eigen-solver (Eqs. 9-15), the exact poles, Tables 3-4 and mode tracking."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from bayespelvis.errors import ConvergenceWarning, ParameterError
from bayespelvis.modal.exact import exact_poles
from bayespelvis.modal.fixed_point import constant_modes, fixed_point_modes
from bayespelvis.modal.tracking import mac_matrix, pair_modes
from bayespelvis.model.cases import CASES
from tests.conftest import reference_case

FREQUENCY_RTOL = 1e-7  # the tolerance; the paper's Eq. 14 stop (1e-6) reaches ~5e-8
DAMPING_ATOL = 1e-9  # damping ratio as a fraction
POLE_RTOL = 1e-9
ROUNDOFF = 1e-9  # slack on the reproduction bounds, which were computed at full convergence


@pytest.mark.parametrize("case", range(1, 8))
def test_fixed_point_matches_reference_with_the_papers_stopping_rule(model, reference, case):
    ref = reference_case(reference, case)
    result = fixed_point_modes(model, CASES[case].theta(model))
    assert_allclose(result.frequency_hz, ref["fixed_point_frequency_hz"], rtol=FREQUENCY_RTOL)
    assert_allclose(result.damping_ratio, ref["fixed_point_damping_ratio"], rtol=0, atol=DAMPING_ATOL)
    assert_array_equal(result.iterations, ref["fixed_point_iterations"])
    assert result.converged.all()


@pytest.mark.parametrize("case", range(2, 8))
def test_fixed_point_converged_tightly_matches_reference_to_round_off(model, reference, case):
    ref = reference_case(reference, case)
    result = fixed_point_modes(model, CASES[case].theta(model), tol=1e-12)
    assert_allclose(result.frequency_hz, ref["fixed_point_frequency_hz"], rtol=1e-11)
    assert_allclose(result.damping_ratio, ref["fixed_point_damping_ratio"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", range(1, 8))
def test_exact_poles_match_reference(model, reference, case):
    ref = reference_case(reference, case)
    ep = exact_poles(model, CASES[case].theta(model))
    upper = np.array(ref["exact_poles_positive_re"]) + 1j * np.array(ref["exact_poles_positive_im"])
    lower = np.array(ref["exact_poles_negative_re"]) + 1j * np.array(ref["exact_poles_negative_im"])
    assert_allclose(ep.upper, upper, rtol=POLE_RTOL)
    assert_allclose(ep.lower, lower, rtol=POLE_RTOL)
    assert_allclose(ep.frequency_hz, ref["exact_frequency_hz"], rtol=POLE_RTOL)
    assert_allclose(ep.damping_ratio, ref["exact_damping_ratio"], rtol=0, atol=DAMPING_ATOL)


def test_tables_3_and_4_reproduced_within_the_geometrys_tolerance(model, paper_tables, capsys):
    """All 252 values of Tables 3 and 4, each case within the `reproduction` bounds of the geometry file."""
    f3 = np.array(paper_tables["table3_frequencies_hz"]["values"])
    z4 = np.array(paper_tables["table4_damping_percent"]["values"])
    bound_f = model.spec.reproduction["max_rel_freq_err_per_case"]
    bound_z = model.spec.reproduction["max_abs_damping_err_pp_per_case"]
    lines = ["case  max rel. freq. error (bound)      max damping error pp (bound)"]
    checked = 0
    for c in range(1, 8):
        r = fixed_point_modes(model, CASES[c].theta(model), tol=1e-12)
        ef = np.abs(r.frequency_hz - f3[:, c - 1]) / f3[:, c - 1]
        ez = np.abs(100 * r.damping_ratio - z4[:, c - 1])
        lines.append(f"{c:4d}  {ef.max():.3e} ({bound_f[c - 1]:.3e})          {ez.max():.4f} ({bound_z[c - 1]:.4f})")
        assert ef.max() <= bound_f[c - 1] + ROUNDOFF, c
        assert ez.max() <= bound_z[c - 1] + ROUNDOFF, c
        checked += ef.size + ez.size
    assert checked == 252
    with capsys.disabled():
        print("\nTables 3-4 reproduction:\n" + "\n".join(lines))


def test_constant_model_needs_no_iteration(model):
    r = fixed_point_modes(model, CASES[1].theta(model))
    assert_array_equal(r.iterations, 0)
    lam, _ = constant_modes(model, CASES[1].theta(model))
    assert_allclose(r.poles, lam, rtol=1e-14)
    # and then the fixed point equals the exact poles (Eq. 1 is a constant quadratic)
    assert_allclose(r.poles, exact_poles(model, CASES[1].theta(model)).upper, rtol=1e-12)


@pytest.mark.parametrize("case", [2, 5, 7])
def test_newton_eigenpairs_equal_the_literal_full_eigenproblem(model, case):
    theta = CASES[case].theta(model)
    fast = fixed_point_modes(model, theta)
    literal = fixed_point_modes(model, theta, newton=False)
    assert_allclose(fast.poles, literal.poles, rtol=1e-12)
    assert_array_equal(fast.iterations, literal.iterations)
    assert fast.fallbacks.sum() == 0


@pytest.mark.parametrize(
    ("scale", "pair"),
    [({"m_sac": 1.325}, (8, 9)), ({"m_sac": 0.975}, (14, 15))],
    ids=["modes-9-10-0.02Hz-apart", "modes-15-16-0.06Hz-apart"],
)
def test_tracking_keeps_identity_of_nearly_coincident_modes(model, scale, pair):
    """Parameters that bring modes 9/10 (or 15/16) within a few hundredths of a Hz keep mode identities."""
    values = {k: model.parameters.nominal[model.parameters.index(k)] * v for k, v in scale.items()}
    theta = model.parameters.vector(values, f_k=1.0, f_c=1.0)
    lam0, shapes0 = constant_modes(model, theta)
    f0 = lam0.imag / (2 * np.pi)
    assert f0[pair[1]] - f0[pair[0]] < 0.1  # the modes nearly coincide in the start problem
    result = fixed_point_modes(model, theta)
    literal = fixed_point_modes(model, theta, newton=False)
    assert_allclose(result.poles, literal.poles, rtol=1e-12)
    # each mode ends where it started: the start shape's best match is the same mode
    m = mac_matrix(shapes0, result.shapes)
    assert_array_equal(np.argmax(m, axis=1), np.arange(18))
    assert np.all(np.diag(m)[list(pair)] > 0.9)
    # and pairs one-to-one with the exact poles by shape, even where the two sets order the pair
    # differently (modes 9/10 here: 0.011 Hz apart at the fixed point, 0.002 Hz and swapped as exact poles)
    ep = exact_poles(model, theta)
    p = pair_modes(result.poles, result.shapes, ep.upper, ep.shapes[:, :18])
    assert sorted(p.index_b) == list(range(18))
    assert np.all(p.mac > 0.99)
    assert np.all(np.abs(p.frequency_difference_hz) < 0.2)


def test_pairing_fixed_point_with_exact_poles(model):
    theta = CASES[7].theta(model)
    fp, ep = fixed_point_modes(model, theta), exact_poles(model, theta)
    p = pair_modes(fp.poles, fp.shapes, ep.upper, ep.shapes[:, :18])
    assert_array_equal(p.index_b, np.arange(18))
    assert np.all(p.mac > 0.999)
    # the two truths differ for f_c > 0: mode 8 by 0.13 Hz, damping by up to 0.05 pp
    assert_allclose(p.frequency_difference_hz[7], 0.1325, atol=1e-3)
    assert np.max(np.abs(p.damping_difference)) < 6e-4


def test_mode_shapes_at_outputs(model):
    r = fixed_point_modes(model, CASES[7].theta(model))
    assert r.shapes.shape == (18, 18) and r.shapes_out.shape == (28, 18)
    assert_allclose(np.max(np.abs(r.shapes), axis=0), 1.0)
    assert_allclose(r.shapes_out, model.output_map @ r.shapes)


def test_non_convergence_is_flagged(model):
    with pytest.warns(ConvergenceWarning, match=r"did not converge within 1 iterations"):
        r = fixed_point_modes(model, CASES[7].theta(model), max_iter=1)
    assert not r.converged.any()
    assert_array_equal(r.iterations, 1)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"tol": 0.0}, r"tol must be a positive number, got 0\.0"),
        ({"max_iter": 0}, r"max_iter must be a positive integer, got 0"),
        ({"mac_min": 1.5}, r"mac_min must lie in \(0, 1\), got 1\.5"),
    ],
)
def test_bad_solver_options(model, kwargs, message):
    with pytest.raises(ParameterError, match=message):
        fixed_point_modes(model, model.parameters.nominal, **kwargs)
