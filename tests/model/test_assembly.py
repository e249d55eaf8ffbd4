"""Assembly: M, grounded K, C, output map and input against the independent reference."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.model.cases import CASES, get_case
from bayespelvis.model.paper import PAPER_PARAMETERS_18, PAPER_PARAMETERS_20
from bayespelvis.model.parameters import ParameterSpace

MATRIX_RTOL = 1e-13  # relative to the largest entry: assembly is a few sums of products


def test_nominal_matrices_match_reference(model, reference):
    ref = reference["nominal_matrices"]
    sm = model.system_matrices(model.parameters.nominal)
    k_ref = np.array(ref["K_grounded"])
    c_ref = np.array(ref["C"])
    assert_allclose(np.diag(sm.M), ref["M_diag"], rtol=MATRIX_RTOL)
    assert np.count_nonzero(sm.M - np.diag(np.diag(sm.M))) == 0
    assert_allclose(sm.K, k_ref, rtol=0, atol=MATRIX_RTOL * np.abs(k_ref).max())
    assert_allclose(sm.C, c_ref, rtol=0, atol=MATRIX_RTOL * np.abs(c_ref).max())
    assert_allclose(model.output_map, ref["output_map_28x18"], rtol=0, atol=1e-15)
    assert_allclose(model.input_vector, ref["input_18"], rtol=0, atol=1e-15)


def test_parameter_names_are_the_papers(model):
    assert model.parameters.names == PAPER_PARAMETERS_20
    assert model.parameters.names[:18] == PAPER_PARAMETERS_18
    assert model.parameters.units()[0] == "kg"
    assert model.parameters.of_kind("factor") == ("f_k", "f_c")


def test_matrices_are_linear_in_each_parameter(model, rng):
    """A(theta) = sum_p theta_p dA/dp, and the exposed derivative is the finite difference."""
    theta = model.parameters.nominal * rng.uniform(0.8, 1.2, model.parameters.size)
    for name in ("M", "K", "C"):
        a = model.matrix(name, theta)
        total = sum(theta[model.parameters.index(p)] * model.matrix_derivative(name, p) for p in model.parameters.names)
        assert_allclose(a, total, rtol=0, atol=1e-12 * np.abs(a).max())
        for p in model.parameters.names:
            d = model.matrix_derivative(name, p)
            t2 = theta.copy()
            t2[model.parameters.index(p)] += 1.0
            assert_allclose(model.matrix(name, t2) - a, d, rtol=0, atol=1e-9 * max(1.0, np.abs(a).max()))


def test_grounding_removes_the_six_rigid_body_modes(model):
    """Without the 1.01 on the sacrum diagonal K has rank 12 (6 rigid-body modes); with it, K > 0."""
    k = model.system_matrices(model.parameters.nominal).K
    sac = np.arange(12, 18)
    ungrounded = k.copy()
    ungrounded[sac, sac] /= 1.01
    assert np.linalg.matrix_rank(ungrounded, tol=1e-9 * np.abs(k).max()) == 12
    eig = np.linalg.eigvalsh(k)
    assert eig.min() > 0
    # the grounding springs are ~100 times softer than the joints (Section 4.1)
    assert_allclose(k[sac, sac] - ungrounded[sac, sac], 0.01 * ungrounded[sac, sac], rtol=1e-12)


def test_damping_matrix_has_rank_8(model):
    c = model.system_matrices(model.parameters.nominal).C
    assert np.linalg.matrix_rank(c, tol=1e-9 * np.abs(c).max()) == 8
    assert model.matrix_spec("C").factors.shape == (8, 18)


def test_cases_registry():
    assert [(c.f_k, c.f_c) for c in CASES.values()] == [(0, 0), (0, 0.5), (0, 1), (0.5, 0), (1, 0), (0.5, 0.5), (1, 1)]
    assert get_case("case7") is CASES[7] and get_case("3") is CASES[3] and get_case(5) is CASES[5]


@pytest.mark.parametrize("bad", [0, 8, "case8", "x", True, 2.5])
def test_unknown_case(bad):
    with pytest.raises(ParameterError, match=r"is not one of Table 2's cases 1-7"):
        get_case(bad)


def test_parameter_space_subset_and_expand(model):
    a = model.parameters.subset(PAPER_PARAMETERS_18)
    full = model.parameters.expand(a, a.nominal * 1.1, fixed=model.parameters.vector(f_k=1.0))
    assert full[model.parameters.index("f_k")] == 1.0
    assert_allclose(full[:18], model.parameters.nominal[:18] * 1.1)
    batch = model.parameters.expand(a, np.tile(a.nominal, (3, 1)))
    assert batch.shape == (3, 20)
    assert model.parameters.as_dict(full)["m_sac"] == pytest.approx(0.396)


@pytest.mark.parametrize(
    ("theta", "message"),
    [
        (np.ones(19), r"parameter vector has shape \(19,\), expected \(20,\) or \(n_batch, 20\)"),
        (np.ones((2, 2, 20)), r"parameter vector has shape \(2, 2, 20\)"),
        (np.r_[np.ones(5), np.nan, np.ones(14)], r"parameter 'k_ss_L' is not finite: nan"),
    ],
)
def test_bad_parameter_vectors(model, theta, message):
    with pytest.raises(ParameterError, match=message):
        model.parameters.check(theta)


def test_unknown_parameter_name(model):
    with pytest.raises(ParameterError, match=r"unknown parameter 'k_foo'"):
        model.parameters.vector(k_foo=1.0)
    with pytest.raises(ParameterError, match=r"parameter names must be unique, repeated: \['a'\]"):
        ParameterSpace(("a", "a"), ("mass", "mass"), np.ones(2))


def test_with_terms_checks_matrix_names(model):
    from bayespelvis.model.terms import Elastic

    with pytest.raises(ModelError, match=r"term names must be unique"):
        model.with_terms(Elastic())
    with pytest.raises(ModelError, match=r"term 'support' scales unknown matrix 'K_support'"):
        model.with_terms(Elastic(name="support", matrix="K_support"))
