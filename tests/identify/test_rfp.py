"""RFP (Eq. 4, Chebyshev polynomials, two steps): an exact rational function is recovered exactly."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.frf.data import simulate
from bayespelvis.identify import rfp
from bayespelvis.identify.evaluation import compare, pelvis_truths
from bayespelvis.model.cases import CASES
from tests.identify.conftest import modal_system


def test_rfp_is_exact_on_case1_a_real_rational_function(model):
    """Case 1 (f_k = f_c = 0) is a real system: its FRFs are a 36-pole real rational function of s."""
    theta = CASES[1].theta(model)
    r = rfp(simulate(model, theta, "modal"), order_max=40)
    c = compare(r, pelvis_truths(model, theta)["exact"])
    assert c.n_found == 18
    assert np.max(np.abs(c.frequency_error_pct)) < 1e-4
    assert np.max(np.abs(c.damping_error_pct)) < 0.05
    assert np.min(c.mac) > 0.99999


_RFP_SINGULAR = pytest.mark.xfail(
    strict=False,
    reason=(
        "noise-free FRFs above their order make RFP's normal matrix exactly singular on some CPUs"
        " (LinAlgError on the machine of 2026-12-24; the outlier finding relies on that error)"
    ),
)


@pytest.mark.parametrize("kind", ["mobility", pytest.param("accelerance", marks=_RFP_SINGULAR)])
def test_rfp_generic_system(kind):
    f = np.linspace(0.0, 400.0, 1601)
    data, poles, _ = modal_system(f, [35.0, 120.0, 250.0], [0.02, 0.01, 0.01], n_out=5, kind=kind)
    r = rfp(data, order_max=20)
    assert r.n_modes == 3, r.warnings
    assert_allclose(r.poles, poles, rtol=1e-6)


def test_rfp_single_order_warns_that_nothing_was_checked():
    f = np.linspace(0.0, 400.0, 1601)
    data, _, _ = modal_system(f, [35.0, 120.0, 250.0], [0.02, 0.01, 0.01], n_out=5)
    r = rfp(data, order_max=10, order_min=None, subbands=None)
    assert any("single order 10" in w and "without a stabilization check" in w for w in r.warnings)
