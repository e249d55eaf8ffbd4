"""FRFs of Eq. 1: against the independent reference, and the three exact routes against each other."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.errors import DataError, ModelError, ParameterError
from bayespelvis.frf.grids import MODAL_GRID, SCREENING_GRID, UPDATING_GRID, FrequencyGrid, get_grid
from bayespelvis.frf.synthesis import frf, frf_direct, frf_modal, frf_poles
from bayespelvis.model.cases import CASES
from tests.conftest import reference_case

FRF_RTOL_REFERENCE = 1e-9  # every sampled value, relative to itself
ROUTES_RTOL = 1e-9  # relative to each FRF's peak magnitude over the grid (1.5e-10 measured on one CPU, 2026-12-24)
# The Woodbury route cancels D^-1 terms near undamped natural frequencies: on the 0.05 Hz grid of the
# lightly damped cases (zeta down to 7e-5) it is good to ~1e-9 of the peak; `auto` uses it only on coarse grids.
MODAL_ROUTE_FINE_RTOL = 2e-9


def peak_relative_error(h, h_ref):
    """max |h - h_ref| per FRF over the grid, relative to that FRF's peak |h_ref|; worst FRF."""
    return float(np.max(np.max(np.abs(h - h_ref), axis=-1) / np.max(np.abs(h_ref), axis=-1)))


def test_grids_are_the_papers(paper_tables):
    assert MODAL_GRID.size == 11001 and MODAL_GRID.frequency_hz[0] == 0.0 and MODAL_GRID.frequency_hz[-1] == 550.0
    assert_allclose(np.diff(MODAL_GRID.frequency_hz), 0.05, rtol=1e-9)
    assert SCREENING_GRID.size == 12 and UPDATING_GRID.size == 56
    assert_allclose(UPDATING_GRID.frequency_hz, np.arange(0, 551, 10))
    assert get_grid("updating") is UPDATING_GRID
    with pytest.raises(ParameterError, match=r"grid 'fine' must be one of"):
        get_grid("fine")


@pytest.mark.parametrize("case", range(1, 8))
def test_frf_matches_reference_on_updating_grid(model, reference, case):
    ref = reference_case(reference, case)
    h_ref = np.array(ref["frf_updating_grid_re"]) + 1j * np.array(ref["frf_updating_grid_im"])
    h = frf(model, CASES[case].theta(model), UPDATING_GRID.omega)
    assert_allclose(h, h_ref, rtol=FRF_RTOL_REFERENCE, atol=0)
    assert_allclose(frf_direct(model, CASES[case].theta(model), UPDATING_GRID.omega), h_ref, rtol=FRF_RTOL_REFERENCE)
    assert peak_relative_error(frf_poles(model, CASES[case].theta(model), UPDATING_GRID.omega), h_ref) < ROUTES_RTOL


@pytest.mark.parametrize("grid", [SCREENING_GRID, UPDATING_GRID, MODAL_GRID], ids=lambda g: g.name)
@pytest.mark.parametrize("case", range(1, 8))
def test_direct_fast_and_pole_residue_routes_agree(model, case, grid):
    """The fast path (auto: Woodbury on coarse grids, poles on fine ones), direct and poles agree."""
    theta = CASES[case].theta(model)
    h_direct = frf_direct(model, theta, grid.omega)
    assert peak_relative_error(frf(model, theta, grid.omega), h_direct) < ROUTES_RTOL
    assert peak_relative_error(frf_poles(model, theta, grid.omega), h_direct) < ROUTES_RTOL
    tol = ROUTES_RTOL if grid.size < 1000 else MODAL_ROUTE_FINE_RTOL
    assert peak_relative_error(frf_modal(model, theta, grid.omega), h_direct) < tol


def test_batch_of_parameter_vectors(model, rng):
    thetas = model.parameters.nominal * rng.uniform(0.9, 1.1, (5, model.parameters.size))
    thetas[:, -2:] = rng.uniform(0, 1, (5, 2))
    w = UPDATING_GRID.omega
    batch = frf_modal(model, thetas, w)
    assert batch.shape == (5, 28, 56)
    for i in range(5):
        assert peak_relative_error(batch[i], frf_direct(model, thetas[i], w)) < ROUTES_RTOL
    assert peak_relative_error(frf_poles(model, thetas, w)[3], frf_direct(model, thetas[3], w)) < ROUTES_RTOL


def test_static_receptance_at_zero_hz(model):
    """At 0 Hz, H = T (K + jD)^-1 b: finite thanks to the grounding (Section 4.1)."""
    theta = CASES[7].theta(model)
    sm = model.system_matrices(theta)
    d = 1.0 * sm.C * model.omega_max / 4
    h0 = model.output_map @ np.linalg.solve(sm.K + 1j * d, model.input_vector)
    assert peak_relative_error(frf(model, theta, [0.0]), h0[:, None]) < ROUTES_RTOL


def test_drive_point_receptance_is_passive_at_positive_frequency(model):
    """Im H_drive < 0 for omega > 0: the model dissipates energy (all damping terms positive)."""
    h = frf(model, CASES[7].theta(model), MODAL_GRID.omega[1:], method="poles")
    assert np.all(h[-1].imag < 0)


def test_zero_dashpots_allowed_in_modal_route(model):
    theta = model.parameters.vector(c_p=0.0)
    w = UPDATING_GRID.omega[1:]
    assert peak_relative_error(frf_modal(model, theta, w), frf_direct(model, theta, w)) < ROUTES_RTOL


@pytest.mark.parametrize(
    ("omega", "exc", "message"),
    [
        (np.array([]), DataError, r"omega must be a non-empty 1-d array"),
        (np.array([[1.0]]), DataError, r"omega must be a non-empty 1-d array of rad/s, got shape \(1, 1\)"),
        (np.array([1.0, np.nan]), DataError, r"omega must be finite"),
        (np.array([-1.0, 1.0]), DataError, r"omega must be >= 0 rad/s, got -1\.0"),
    ],
)
def test_bad_frequency_axes(model, omega, exc, message):
    with pytest.raises(exc, match=message):
        frf(model, model.parameters.nominal, omega)


def test_bad_method(model):
    with pytest.raises(ParameterError, match=r"method 'lu' must be one of"):
        frf(model, model.parameters.nominal, [1.0], method="lu")


def test_bad_grid_definition():
    with pytest.raises(DataError, match=r"frequencies must increase strictly, 2\.0 then 1\.0 Hz"):
        FrequencyGrid.from_array([0.0, 2.0, 1.0])


def test_modal_route_refuses_models_with_extra_matrices(model):
    from bayespelvis.model.assembly import LinearMatrix
    from bayespelvis.model.terms import Elastic

    extra = LinearMatrix("K_support", ("k_ph",), np.eye(18)[None] * 0.0)
    other = model.with_terms(Elastic(name="support", matrix="K_support"), matrices=[extra])
    with pytest.raises(ModelError, match=r"frf_modal needs a model with only M, K and a factored C"):
        frf_modal(other, other.parameters.nominal, [1.0])
    # auto falls back to an exact route and gives the same FRF (the extra matrix is zero)
    h_other = frf(other, other.parameters.nominal, UPDATING_GRID.omega)
    assert peak_relative_error(h_other, frf(model, model.parameters.nominal, UPDATING_GRID.omega)) < ROUTES_RTOL
