"""Analytic FRF derivatives against central finite differences, every parameter, every route, every example model."""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.frf.derivatives import frf_jacobian
from bayespelvis.frf.grids import SCREENING_GRID, UPDATING_GRID
from bayespelvis.frf.modal_route import modal_applicable, modal_evaluator
from bayespelvis.frf.synthesis import frf_direct
from bayespelvis.model.cases import CASES
from bayespelvis.model.terms import Term
from tests.frf.extended import MODEL_NAMES, derivative_peak_error, models_by_name, off_nominal
from tests.frf.test_synthesis import ROUTES_RTOL, peak_relative_error

extended = pytest.fixture(scope="module")(models_by_name)  # the example models by name

DERIVATIVE_RTOL = 1e-6  # relative to the peak of each derivative FRF over the grid


def central_difference(model, theta, omega, name, rel_step):
    """Five-point central difference (error O(h^4)) of refined direct solves (accuracy ~1e-15)."""
    i = model.parameters.index(name)
    h = rel_step * (1.0 if model.parameters.kinds[i] == "factor" else abs(theta[i]))

    def at(step):
        t = theta.copy()
        t[i] += step
        return frf_direct(model, t, omega, refine=True)

    return (at(-2 * h) - 8 * at(-h) + 8 * at(h) - at(2 * h)) / (12 * h)


@pytest.mark.parametrize("method", ["modal", "direct"])
@pytest.mark.parametrize("case", [1, 5, 7])
def test_jacobian_matches_central_differences(model, case, method):
    theta = CASES[case].theta(model) * np.r_[np.linspace(0.95, 1.05, 18), 1.0, 1.0]  # off-nominal, asymmetric
    omega = UPDATING_GRID.omega
    h, dh = frf_jacobian(model, theta, omega, method=method)
    assert np.allclose(h, frf_direct(model, theta, omega), rtol=1e-10, atol=0)
    for k, name in enumerate(model.parameters.names):
        # a finite difference is limited by truncation (large steps, lines near sharp resonances) or by
        # round-off (small steps, weakly sensitive FRFs): compare with the better of two step sizes
        errors = []
        for rel_step in (1e-4, 1e-5):
            fd = central_difference(model, theta, omega, name, rel_step)
            errors.append(np.max(np.max(np.abs(dh[k] - fd), axis=-1) / np.max(np.abs(fd), axis=-1)))
        assert min(errors) < DERIVATIVE_RTOL, (name, errors)


def test_jacobian_subset_and_order(model):
    theta = CASES[7].theta(model)
    _, full = frf_jacobian(model, theta, SCREENING_GRID.omega)
    _, sub = frf_jacobian(model, theta, SCREENING_GRID.omega, parameters=["f_c", "m_sac"])
    # equal up to the rounding of differently blocked products, relative to each derivative's peak
    for k, name in enumerate(["f_c", "m_sac"]):
        ref = full[model.parameters.index(name)]
        np.testing.assert_allclose(sub[k], ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_jacobian_rejects_batches_and_unknown_names(model):
    with pytest.raises(ParameterError, match=r"frf_jacobian takes one parameter vector, got shape \(2, 20\)"):
        frf_jacobian(model, np.tile(model.parameters.nominal, (2, 1)), [1.0])
    with pytest.raises(ParameterError, match=r"unknown parameter 'zeta'"):
        frf_jacobian(model, model.parameters.nominal, [1.0], parameters=["zeta"])
    with pytest.raises(ParameterError, match=r"method 'poles' must be one of"):
        frf_jacobian(model, model.parameters.nominal, [1.0], method="poles")


@pytest.mark.parametrize("name", ["sensors", "delay", "resonator"])
def test_jacobian_of_extended_models_matches_central_differences(extended, name):
    """Every parameter of the example files and of a resonator model, by every route that applies."""
    m = extended[name]
    theta = off_nominal(m)
    omega = UPDATING_GRID.omega
    methods = ["modal", "direct"] if modal_applicable(m) else ["direct"]
    fds = {n: [central_difference(m, theta, omega, n, s) for s in (1e-4, 1e-5)] for n in m.parameters.names}
    for method in methods:
        h, dh = frf_jacobian(m, theta, omega, method=method)
        assert peak_relative_error(h, frf_direct(m, theta, omega)) < ROUTES_RTOL
        for k, n in enumerate(m.parameters.names):
            errors = [np.max(np.max(np.abs(dh[k] - fd), axis=-1) / np.max(np.abs(fd), axis=-1)) for fd in fds[n]]
            assert min(errors) < DERIVATIVE_RTOL, (method, n, errors)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_modal_jacobian_matches_the_direct_one(extended, name):
    """The modal engine against the reference route to 1e-10 of each derivative's peak (a subset, reordered)."""
    m = extended[name]
    if not modal_applicable(m):
        with pytest.raises(ModelError, match="modal Jacobian needs a model with only M, K and a factored C"):
            frf_jacobian(m, off_nominal(m), UPDATING_GRID.omega, method="modal")
        return
    names = [*reversed(m.parameters.names[-6:]), "m_sac", "k_ph"]
    theta = off_nominal(m, 5)
    h, dh = frf_jacobian(m, theta, UPDATING_GRID.omega, parameters=names)
    h0, dh0 = frf_jacobian(m, theta, UPDATING_GRID.omega, parameters=names, method="direct")
    assert peak_relative_error(h, h0) < ROUTES_RTOL
    assert dh.shape == (8, 28, UPDATING_GRID.size)
    assert derivative_peak_error(dh, dh0) < ROUTES_RTOL


class _SharedLaw(Term):
    """``0.01 c_p c(omega)`` on a matrix: ``c_p`` also scales ``C``, so ``dZ/dc_p`` has two parts."""

    parameters = ("c_p",)
    affine = True

    def __init__(self, matrix: str, shape: complex) -> None:
        self.name, self.matrix, self._shape = f"shared_{matrix}", matrix, shape

    def coefficient(self, omega, law):
        return np.asarray(0.01 * law["c_p"] * self._shape * omega / omega.max(), dtype=complex)

    def coefficient_derivative(self, omega, law, name):
        return np.asarray(0.01 * self._shape * omega / omega.max(), dtype=complex)


@pytest.mark.parametrize(("matrix", "shape", "fast"), [("C", 1j, True), ("K", 1 + 1j, False)])
def test_a_parameter_in_a_matrix_and_a_law(model, matrix, shape, fast):
    """dZ/dp sums every way p enters (fast path: precomputed law columns; general path: at every call)."""
    other = model.with_terms(_SharedLaw(matrix, shape))
    assert modal_evaluator(other, UPDATING_GRID.omega).fast == fast
    theta = off_nominal(other)
    names = ["f_c", "c_p", "k_ph"]
    fds = [[central_difference(other, theta, UPDATING_GRID.omega, n, s) for s in (1e-4, 1e-5)] for n in names]
    for method in ("modal", "direct"):
        dh = frf_jacobian(other, theta, UPDATING_GRID.omega, parameters=names, method=method)[1]
        for k, fd in enumerate(fds):
            assert min(peak_relative_error(dh[k], f) for f in fd) < DERIVATIVE_RTOL, (names[k], method)
