"""The updating kernels reproduce the direct solve's FRFs and analytic derivatives, for every example model."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.frf.derivatives import frf_jacobian
from bayespelvis.frf.grids import SCREENING_GRID, UPDATING_GRID
from bayespelvis.frf.synthesis import frf_direct
from bayespelvis.model.cases import get_case
from bayespelvis.model.paper import PAPER_PARAMETERS_18
from bayespelvis.update.kernel import FRFKernel, GeneralKernel, frf_kernel, kernel_applicable
from tests.frf.extended import MODEL_NAMES, derivative_peak_error, models_by_name, off_nominal
from tests.frf.test_synthesis import ROUTES_RTOL, peak_relative_error

extended = pytest.fixture(scope="module")(models_by_name)  # the example models by name

#: Agreement with the direct per-line solve, relative to each quantity's largest value.
KERNEL_RTOL = 1e-9


@pytest.fixture
def theta(model):
    return get_case(7).theta(model) * np.random.default_rng(3).uniform(0.9, 1.1, 20)


@pytest.mark.parametrize(("grid", "names"), [(UPDATING_GRID, None), (SCREENING_GRID, PAPER_PARAMETERS_18)])
def test_kernel_matches_frf_jacobian(model, theta, grid, names):
    k = FRFKernel(model, grid.omega, names)
    h, dh = k.frf_jacobian(theta)
    h0, dh0 = frf_jacobian(model, theta, grid.omega, parameters=names, method="direct")
    assert dh.shape == dh0.shape == (len(names or model.parameters.names), 28, grid.size)
    assert np.max(np.abs(h - h0)) <= KERNEL_RTOL * np.abs(h0).max()
    scale = np.abs(dh0).max(axis=(1, 2))
    assert np.all(np.max(np.abs(dh - dh0), axis=(1, 2)) <= KERNEL_RTOL * scale)
    assert np.max(np.abs(k.frf(theta) - h0)) <= KERNEL_RTOL * np.abs(h0).max()


def test_kernel_falls_back_to_the_direct_solve_on_an_undamped_resonance(model):
    theta = get_case(1).theta(model)
    m = model.matrix("M", theta)
    k = model.matrix("K", theta)
    w0 = np.sqrt(np.linalg.eigvalsh(np.linalg.solve(np.sqrt(m), np.linalg.solve(np.sqrt(m), k).T)))
    omega = np.sort(np.r_[w0[[3, 11]], 2 * np.pi * np.array([5.0, 100.0])])  # two lines exactly on undamped modes
    h = FRFKernel(model, omega).frf(theta)
    h0 = frf_direct(model, theta, omega)
    assert np.all(np.isfinite(h))
    assert_allclose(h, h0, rtol=0, atol=KERNEL_RTOL * np.abs(h0).max())


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_kernel_of_every_model_matches_the_direct_solve(extended, name):
    """frf_kernel: the modal engine for the example files, the direct solve for the resonator (an added matrix)."""
    m = extended[name]
    k = frf_kernel(m, UPDATING_GRID.omega)
    assert isinstance(k, GeneralKernel if name == "resonator" else FRFKernel)
    theta = off_nominal(m)
    h0, dh0 = frf_jacobian(m, theta, UPDATING_GRID.omega, method="direct")
    out = np.empty((28, UPDATING_GRID.size, m.parameters.size), dtype=complex)
    h, dh = k.frf_jacobian_ofp(theta, out=out)
    assert dh is out
    assert peak_relative_error(k.frf(theta), h0) < ROUTES_RTOL
    assert peak_relative_error(h, h0) < ROUTES_RTOL
    assert derivative_peak_error(np.moveaxis(dh, -1, 0), dh0) < ROUTES_RTOL


def test_kernel_refuses_models_off_the_modal_route(extended):
    other = extended["resonator"]
    assert kernel_applicable(extended["sensors"]) and not kernel_applicable(other)
    with pytest.raises(ModelError, match="FRFKernel needs a model on the modal route"):
        FRFKernel(other, UPDATING_GRID.omega)


def test_kernel_reuses_the_factors_of_the_same_vector(model, theta):
    """Residuals then Jacobian at one point (least_squares): the second call starts from the first's factors."""
    k = FRFKernel(model, UPDATING_GRID.omega)
    h = k.frf(theta)
    factors = k._engine.factors(theta)
    h2, _ = k.frf_jacobian(theta)
    assert k._engine.factors(theta.copy()) is factors
    assert_allclose(h2, h, rtol=0, atol=0)


@pytest.mark.parametrize(
    ("omega", "names", "match"),
    [
        (np.zeros((2, 2)), None, "1-d array"),
        (np.array([-1.0, 2.0]), None, "1-d array"),
        (np.array([]), None, "1-d array"),
        (np.array([1.0, np.nan]), None, "1-d array"),
        (np.array([1.0, 2.0]), ["k_xx"], "unknown parameter 'k_xx'"),
    ],
)
def test_kernel_rejects_bad_inputs(model, omega, names, match):
    with pytest.raises(ParameterError, match=match):
        FRFKernel(model, omega, names)


def test_kernel_takes_one_vector(model):
    k = FRFKernel(model, UPDATING_GRID.omega)
    with pytest.raises(ParameterError, match="one parameter vector"):
        k.frf(np.tile(model.parameters.nominal, (2, 1)))
