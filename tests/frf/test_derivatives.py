"""Analytic FRF derivatives against central finite differences, all 20 parameters."""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.errors import ParameterError
from bayespelvis.frf.derivatives import frf_jacobian
from bayespelvis.frf.grids import SCREENING_GRID, UPDATING_GRID
from bayespelvis.frf.synthesis import frf_direct
from bayespelvis.model.cases import CASES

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
    np.testing.assert_allclose(sub[0], full[model.parameters.index("f_c")], rtol=1e-12)
    np.testing.assert_allclose(sub[1], full[model.parameters.index("m_sac")], rtol=1e-12)


def test_jacobian_rejects_batches_and_unknown_names(model):
    with pytest.raises(ParameterError, match=r"frf_jacobian takes one parameter vector, got shape \(2, 20\)"):
        frf_jacobian(model, np.tile(model.parameters.nominal, (2, 1)), [1.0])
    with pytest.raises(ParameterError, match=r"unknown parameter 'zeta'"):
        frf_jacobian(model, model.parameters.nominal, [1.0], parameters=["zeta"])
    with pytest.raises(ParameterError, match=r"method 'poles' must be one of"):
        frf_jacobian(model, model.parameters.nominal, [1.0], method="poles")
