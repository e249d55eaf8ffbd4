"""Eq. 6-7 as a residual vector: value, scaling, Jacobian, versions, input checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.grids import MODAL_GRID, SCREENING_GRID, UPDATING_GRID
from bayespelvis.frf.synthesis import frf
from bayespelvis.model.paper import PAPER_PARAMETERS_18
from bayespelvis.update.cost import UpdateCost, on_grid, version_parameters
from tests.update.conftest import case_data, case_truth

#: Analytic against central finite differences (the issue's check), relative to the largest entry.
JACOBIAN_RTOL = 1e-6
#: Eq. 6 computed two ways.
COST_RTOL = 1e-12


def test_cost_is_eq6_with_a1_b10(model):
    data = case_data(7, seed=1)
    cost = UpdateCost(model, data, "B")
    theta = case_truth(7) * np.random.default_rng(0).uniform(0.95, 1.05, 20)
    ds = frf(model, theta, data.omega, method="direct") - data.H  # Eq. 7
    j6 = float(np.sum(1.0 * ds.real**2 + 10.0 * ds.imag**2))  # Eq. 6
    assert cost.cost_theta(theta) == pytest.approx(j6, rel=COST_RTOL)
    r = cost.residuals(cost.x_of(theta))
    assert r.shape == (2 * 28 * 56,) == (cost.n_residuals,)
    assert cost.cost_of_residuals(r) == pytest.approx(j6, rel=COST_RTOL)


@pytest.mark.parametrize(("reference", "grid"), [("recording", MODAL_GRID), ("grid", UPDATING_GRID)])
def test_cost_at_the_truth_is_the_noise_floor(model, reference, grid):
    """Eq. 8 noise with g = 5e-6 max|alpha| of the recording (0.05 Hz) or of the 56 lines: E[J(truth)] = n (a+b) g^2/2.

    The floor is recomputed from its formula for the specimen (case 7: 1.62e-9 at the recording's g, 20 times the
    per-grid g, whose floor is 3.96e-12; 4.11e-12 on the book values).
    """
    truth = case_truth(7)
    data = case_data(7, seed=2, noise_reference=reference)
    g = 5e-6 * float(np.abs(frf(model, truth, grid.omega)).max())
    assert data.noise_g == pytest.approx(g, rel=1e-12)
    floor = 28 * 56 * (1.0 + 10.0) * g**2 / 2
    j = UpdateCost(model, data, "B").cost_theta(truth)
    # chi-square with ~1568 effective terms dominated by the b-weighted half: within 15 %
    assert j == pytest.approx(floor, rel=0.15)


@pytest.mark.parametrize("version", ["A", "B"])
def test_jacobian_matches_central_differences(model, version):
    data = case_data(7, seed=1)
    cost = UpdateCost(model, data, version)
    truth = case_truth(7)
    x = cost.x_of(truth) * np.random.default_rng(5).uniform(0.97, 1.03, cost.n_free)
    jac = cost.jacobian(x)
    h = 1e-5
    fd = np.empty_like(jac)

    def central(j, step):
        e = np.zeros(cost.n_free)
        e[j] = step
        return (cost.residuals(x + e) - cost.residuals(x - e)) / (2 * step)

    for j in range(cost.n_free):
        # Richardson extrapolation, O(h^4): a resonance 0.02 Hz from a line makes the third derivative large
        fd[:, j] = (4 * central(j, h / 2) - central(j, h)) / 3
    assert jac.shape == (cost.n_residuals, cost.n_free)
    assert np.max(np.abs(jac - fd)) <= JACOBIAN_RTOL * np.abs(jac).max()
    col = np.abs(jac).max(axis=0)
    assert np.all(np.max(np.abs(jac - fd), axis=0) <= 10 * JACOBIAN_RTOL * np.maximum(col, 1e-3 * col.max()))


def test_versions_and_scaling(model):
    data = case_data(7)
    a = UpdateCost(model, data, "A")
    b = UpdateCost(model, data, "b")
    assert a.names == PAPER_PARAMETERS_18 and b.n_free == 20
    assert_allclose(a.scale, model.parameters.nominal[:18])
    assert_allclose(b.scale[18:], [1.0, 1.0])  # f_k, f_c absolute (nominal 0)
    theta_a = a.theta(np.ones(18))
    assert theta_a[18] == 0 and theta_a[19] == 0  # version A: f_k = f_c = 0 fixed
    truth = case_truth(7)
    assert_allclose(b.theta(b.x_of(truth)), truth, rtol=1e-15)
    lo, hi = b.bounds
    assert_allclose(lo, [0.01] * 18 + [0.0, 0.0]) and assert_allclose(hi, [100.0] * 18 + [10.0, 10.0])
    assert np.all(b.clip(np.r_[np.zeros(18), -1.0, 20.0]) > lo)
    with pytest.raises(ParameterError, match="not free"):
        a.cost_theta(truth)


def test_on_grid_picks_the_screening_lines(model):
    data = case_data(7, seed=1)
    s = on_grid(data, SCREENING_GRID)
    assert_allclose(s.frequency_hz, np.arange(12) * 50.0)
    assert_allclose(s.H, data.H[:, ::5])
    assert s.noise_g == data.noise_g
    with pytest.raises(DataError, match=r"no line at 5\.0 Hz"):
        on_grid(data, [0.0, 5.0])


def _bad_data(model):
    data = case_data(7)
    return {
        "kind": dataclasses.replace(data, kind="mobility"),
        "count": data.select(np.arange(27)),
        "labels": dataclasses.replace(data, labels=tuple(reversed(data.labels))),
    }


@pytest.mark.parametrize(
    ("which", "kwargs", "exc", "match"),
    [
        ("kind", {}, DataError, "compares receptances"),
        ("count", {}, DataError, "27 FRFs, the model has 28 outputs"),
        ("labels", {}, DataError, "FRF 0 is labelled 'drive'"),
        (None, {"version": "C"}, ParameterError, "version 'C' is not in the model file"),
        (None, {"version": []}, ParameterError, "list of free parameters is empty"),
        (None, {"version": ["k_xx"]}, ParameterError, "unknown parameter 'k_xx'"),
        (None, {"weights": (-1.0, 10.0)}, ParameterError, "weights"),
        (None, {"weights": (0.0, 0.0)}, ParameterError, "weights"),
        (None, {"relative_bounds": (2.0, 3.0)}, ParameterError, "relative_bounds"),
        (None, {"factor_bounds": (-1.0, 1.0)}, ParameterError, "factor_bounds"),
        (None, {"residual_scale": 0.0}, ParameterError, "residual_scale"),
        (None, {"fixed": np.zeros(3)}, ParameterError, "shape"),
    ],
)
def test_cost_rejects_bad_inputs(model, which, kwargs, exc, match):
    data = _bad_data(model)[which] if which else case_data(7)
    with pytest.raises(exc, match=match):
        UpdateCost(model, data, **kwargs)


def test_residuals_reject_bad_points(model):
    cost = UpdateCost(model, case_data(7), "A")
    with pytest.raises(ParameterError, match=r"shape \(20,\), expected \(18,\)"):
        cost.residuals(np.ones(20))
    with pytest.raises(ParameterError, match="non-finite"):
        cost.residuals(np.r_[np.ones(17), np.nan])
    assert version_parameters(model, ("m_sac", "k_ph")) == ("m_sac", "k_ph")
