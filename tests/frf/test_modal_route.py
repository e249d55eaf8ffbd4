"""The precomputed modal route (ModalEvaluator): fast and general paths against the direct solve, for the paper's
model and the models that extend it (coupled mass matrix, output law, resonator)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from numpy.testing import assert_allclose, assert_array_equal

from bayespelvis.errors import DataError, ModelError, ParameterError
from bayespelvis.frf.derivatives import modal_jacobian
from bayespelvis.frf.grids import SCREENING_GRID, UPDATING_GRID
from bayespelvis.frf.modal_route import ModalEvaluator, modal_applicable, modal_basis, modal_evaluator
from bayespelvis.frf.synthesis import frf, frf_direct
from bayespelvis.model.assembly import LinearMatrix
from bayespelvis.model.cases import CASES
from bayespelvis.model.terms import Elastic, Term
from tests.frf.extended import MODEL_NAMES, models_by_name, off_nominal
from tests.frf.test_synthesis import ROUTES_RTOL, peak_relative_error

extended = pytest.fixture(scope="module")(models_by_name)  # the example models by name


class _LossFactorStiffness(Term):
    """Structural damping on K, ``j eta K`` (constant, complex): takes the general path."""

    name = "loss_factor"
    matrix = "K"
    parameters = ()

    def coefficient(self, omega, law):
        return np.full(np.shape(omega), 0.01j)

    def coefficient_derivative(self, omega, law, name):
        raise KeyError(name)


class _FalselyAffine(Term):
    """Claims to be affine in f_k but is quadratic: the evaluator must notice and take the general path."""

    name = "falsely_affine"
    matrix = "K"
    parameters = ("f_k",)
    affine = True

    def coefficient(self, omega, law):
        return np.asarray(0.01 * law["f_k"] ** 2 * omega / omega.max(), dtype=complex)

    def coefficient_derivative(self, omega, law, name):
        return np.asarray(0.02 * law["f_k"] * omega / omega.max(), dtype=complex)


class _CubicClaimsAffine(Term):
    """``0.05 f_k^2 (f_k - 1) omega / omega_max``, affine-looking at f_k = 0 and 1: the third spot check catches it."""

    name = "cubic_claims_affine"
    matrix = "K"
    parameters = ("f_k",)
    affine = True

    def coefficient(self, omega, law):
        f = law["f_k"]
        return np.asarray(0.05 * f**2 * (f - 1.0) * omega / omega.max(), dtype=complex)

    def coefficient_derivative(self, omega, law, name):
        f = law["f_k"]
        return np.asarray(0.05 * (3 * f**2 - 2 * f) * omega / omega.max(), dtype=complex)


def test_paper_model_takes_the_fast_path(model):
    ev = modal_evaluator(model, UPDATING_GRID.omega)
    assert ev.fast
    assert "fast=True" in repr(ev)


@pytest.mark.parametrize("case", range(1, 8))
@pytest.mark.parametrize("grid", [SCREENING_GRID, UPDATING_GRID], ids=lambda g: g.name)
def test_fast_path_matches_direct_solve(model, case, grid):
    theta = CASES[case].theta(model)
    h = modal_evaluator(model, grid.omega)(theta)
    assert peak_relative_error(h, frf_direct(model, theta, grid.omega)) < ROUTES_RTOL


def test_selected_outputs_in_their_order(model):
    theta = CASES[7].theta(model)
    rows = [27, 0, 13, 5]
    h = ModalEvaluator(model, UPDATING_GRID.omega, outputs=rows)(theta)
    assert h.shape == (4, UPDATING_GRID.size)
    assert peak_relative_error(h, frf_direct(model, theta, UPDATING_GRID.omega)[rows]) < ROUTES_RTOL


def test_batches_longer_than_a_block_match_single_vectors(model, rng):
    """19 vectors cross the 8-vector blocks of the fast path; each equals its own single call."""
    thetas = CASES[5].theta(model) * rng.uniform(0.8, 1.2, (19, model.parameters.size))
    ev = modal_evaluator(model, UPDATING_GRID.omega)
    batch = ev(thetas)
    single = np.array([ev(t) for t in thetas])
    # equal up to the rounding of differently blocked products (a vector mixed up would be O(1) off)
    assert peak_relative_error(batch, single) < ROUTES_RTOL


def _undamped_frequencies(model, theta):
    sm = model.system_matrices(theta)
    return np.sqrt(scipy.linalg.eigh(sm.K, sm.M, eigvals_only=True))


def test_line_on_an_undamped_natural_frequency_is_solved_directly(model):
    """Woodbury divides by c_K lambda_i - omega^2: a line exactly there goes to the direct solve."""
    theta = CASES[1].theta(model)  # f_k = 0: c_K = 1, the undamped frequencies are the poles of D^-1
    w_nat = _undamped_frequencies(model, theta)
    omega = np.sort(np.r_[UPDATING_GRID.omega[1:20], w_nat[3], w_nat[10]])
    ev = ModalEvaluator(model, omega)
    with np.errstate(divide="ignore"):
        d = 1.0 - (omega[:, None] / w_nat[None, :]) ** 2
    assert np.min(np.abs(d)) < 1e-12  # the grid really hits them
    other = CASES[3].theta(model)  # a second vector in the batch whose lines are all safe
    h = ev(np.array([theta, other]))
    assert np.all(np.isfinite(h))
    assert peak_relative_error(h[0], frf_direct(model, theta, omega)) < ROUTES_RTOL
    assert peak_relative_error(h[1], frf_direct(model, other, omega)) < ROUTES_RTOL


@pytest.mark.parametrize("delta", [1.01e-9, 1e-8, 1e-7])
def test_lines_near_a_natural_frequency_of_a_low_mode(model, delta):
    """The rounding error of D scales with lambda_max: a line 1e-9..1e-7 off a low mode's frequency is guarded too."""
    theta = CASES[7].theta(model).copy()
    theta[model.parameters.index("f_k")] = 0.0
    omega = np.array([_undamped_frequencies(model, theta)[6] * (1 + delta)])
    h = ModalEvaluator(model, omega)(theta)
    assert peak_relative_error(h, frf_direct(model, theta, omega, refine=True)) < ROUTES_RTOL


def test_zero_spring_at_zero_frequency(model):
    """A mechanism (one spring at 0) makes lambda_min pure round-off; the 0 Hz line must not trust D there."""
    theta = CASES[7].theta(model).copy()
    theta[model.parameters.index("k_ss_L")] = 0.0
    omega = np.array([0.0, 1e-3, 1.0, 10.0])
    h = ModalEvaluator(model, omega)(theta)
    assert peak_relative_error(h, frf_direct(model, theta, omega, refine=True)) < ROUTES_RTOL


def test_pickled_evaluator_is_the_same(model):
    import pickle

    ev = modal_evaluator(model, UPDATING_GRID.omega)
    back = pickle.loads(pickle.dumps(ev))
    theta = CASES[7].theta(model)
    assert_array_equal(back(theta), ev(theta))
    assert not back.omega.flags.writeable


@pytest.mark.parametrize("term", [_LossFactorStiffness(), _FalselyAffine(), _CubicClaimsAffine()], ids=lambda t: t.name)
def test_other_frequency_laws_take_the_general_path(model, term):
    other = model.with_terms(term)
    theta = CASES[7].theta(other)
    ev = ModalEvaluator(other, UPDATING_GRID.omega)
    assert not ev.fast
    h = ev(theta)
    assert peak_relative_error(h, frf_direct(other, theta, UPDATING_GRID.omega)) < ROUTES_RTOL


def test_evaluators_are_cached_per_grid_by_value(model):
    a = modal_evaluator(model, UPDATING_GRID.omega)
    assert modal_evaluator(model, UPDATING_GRID.omega.copy()) is a
    assert modal_evaluator(model, SCREENING_GRID.omega) is not a


def test_evaluator_grid_is_read_only_copy(model):
    w = UPDATING_GRID.omega.copy()
    ev = ModalEvaluator(model, w)
    w[3] = 0.0
    assert ev.omega[3] == UPDATING_GRID.omega[3]
    with pytest.raises(ValueError, match="read-only"):
        ev.omega[0] = 1.0


@pytest.mark.parametrize(
    ("outputs", "message"),
    [
        ([28], r"outputs must be indices in \[0, 28\), got \[28\]"),
        ([-1, 2], r"outputs must be indices in \[0, 28\), got \[-1, 2\]"),
        ([], r"outputs must be indices in \[0, 28\), got \[\]"),
    ],
)
def test_bad_outputs(model, outputs, message):
    with pytest.raises(ParameterError, match=message):
        ModalEvaluator(model, UPDATING_GRID.omega, outputs=outputs)


def test_bad_grid(model):
    with pytest.raises(DataError, match=r"omega must be >= 0 rad/s, got -1\.0"):
        ModalEvaluator(model, [-1.0, 2.0])


def test_refuses_models_with_extra_matrices(model):
    extra = LinearMatrix("K_support", ("k_ph",), np.eye(18)[None] * 0.0)
    other = model.with_terms(Elastic(name="support", matrix="K_support"), matrices=[extra])
    with pytest.raises(ModelError, match=r"the modal route needs a model with only M, K and a factored C"):
        ModalEvaluator(other, UPDATING_GRID.omega)


# --------------------------------------------------------------------------- models beyond the paper's


@pytest.mark.parametrize("name", ["paper", "sensors", "delay"])
def test_example_models_take_the_fast_path(extended, name):
    """A point mass off the centres of gravity (non-diagonal M) and an output law keep the real-arithmetic path."""
    m = extended[name]
    assert m.matrix_spec("M").diagonal == (name != "sensors")
    assert modal_evaluator(m, UPDATING_GRID.omega).fast


@pytest.mark.parametrize("grid", [SCREENING_GRID, UPDATING_GRID], ids=lambda g: g.name)
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_every_route_matches_the_direct_solve(extended, name, grid):
    """frf (auto), the evaluator (fast and general paths), a batch, the Jacobian engine, the poles where they apply."""
    m = extended[name]
    theta = off_nominal(m)
    ref = frf_direct(m, theta, grid.omega)
    routes = {"auto": frf(m, theta, grid.omega)}
    if modal_applicable(m):
        ev = ModalEvaluator(m, grid.omega)
        general = ModalEvaluator(m, grid.omega)
        general.fast = False  # the general complex path on the same model
        routes |= {
            "evaluator": ev(theta),
            "general": general(theta),
            "batch": ev(np.array([off_nominal(m, 3), theta]))[1],
            "jacobian engine": modal_jacobian(m, grid.omega).frf(theta),
        }
    if m.polynomial:
        routes["poles"] = frf(m, theta, grid.omega, method="poles")
    assert len(routes) == {"resonator": 1}.get(name, 6)  # the resonator: neither modal nor polynomial
    for route, h in routes.items():
        assert peak_relative_error(h, ref) < ROUTES_RTOL, route


def test_non_diagonal_mass_on_an_undamped_natural_frequency(extended):
    """The |D| guard of the fast path with a coupled M: lines exactly on two undamped modes go to the direct solve."""
    m = extended["sensors"]
    theta = off_nominal(m, 1)  # f_k = 0: c_K = 1
    w_nat = _undamped_frequencies(m, theta)
    omega = np.sort(np.r_[UPDATING_GRID.omega[1:20], w_nat[4], w_nat[12]])
    ev = ModalEvaluator(m, omega)
    assert ev.fast
    h = ev(np.array([theta, off_nominal(m, 3)]))
    assert np.all(np.isfinite(h))
    assert peak_relative_error(h[0], frf_direct(m, theta, omega)) < ROUTES_RTOL
    assert peak_relative_error(h[1], frf_direct(m, off_nominal(m, 3), omega)) < ROUTES_RTOL
    assert modal_jacobian(m, omega).evaluator.factorize(theta) is None  # the Jacobian engine is guarded too


def test_coupled_mass_basis_is_mass_normalised(extended):
    """Phi^T M Phi = I and Phi^T K Phi = Lambda, against SciPy's generalized eigensolver, one vector and a batch."""
    m = extended["sensors"]
    thetas = np.array([off_nominal(m, c) for c in (1, 4, 7)])
    for batch in (thetas[:1], thetas):
        basis = modal_basis(m, batch)
        for t, lam, p in zip(batch, basis.lam, basis.p, strict=True):
            sm = m.system_matrices(t)
            assert_allclose(p.T @ sm.M @ p, np.eye(18), rtol=0, atol=1e-12)
            assert_allclose(p.T @ sm.K @ p, np.diag(lam), rtol=0, atol=1e-12 * lam.max())
            # LAPACK's rounding differs between CPUs: 1.2e-12 measured on one (2026-12-24)
            assert_allclose(lam, scipy.linalg.eigh(sm.K, sm.M, eigvals_only=True), rtol=1e-11)


def test_mass_matrix_not_positive_definite(extended):
    m = extended["sensors"]
    theta = off_nominal(m)
    theta[m.parameters.index("m_sensor")] = -1.0  # a negative sensor mass outweighs the sacrum
    with pytest.raises(ModelError, match="mass matrix is not positive definite"):
        ModalEvaluator(m, UPDATING_GRID.omega)(theta)
    with pytest.raises(ModelError, match="mass matrix is not positive definite"):
        ModalEvaluator(m, UPDATING_GRID.omega)(np.array([theta, theta]))


def test_general_path_is_guarded_too(model):
    """A line exactly on an undamped natural frequency with a complex law on K (loss factor): the direct solve."""
    other = model.with_terms(_LossFactorStiffness())
    theta = CASES[1].theta(other)
    w_nat = _undamped_frequencies(other, theta)
    omega = np.sort(np.r_[UPDATING_GRID.omega[1:20], w_nat[5]])
    ev = ModalEvaluator(other, omega)
    assert not ev.fast
    # c_K = 1 + 0.01 j: |D| >= 0.01 lambda there, Woodbury is safe and the guard must not trip ...
    assert peak_relative_error(ev(theta), frf_direct(other, theta, omega)) < ROUTES_RTOL
    # ... while the paper's laws on the general path (forced) meet D = 0 and go to the direct solve
    paper = ModalEvaluator(model, omega)
    paper.fast = False
    assert peak_relative_error(paper(theta[:20]), frf_direct(model, theta[:20], omega)) < ROUTES_RTOL


# tolerances of the beam's modal route against a refined direct solve, fraction of the peak receptance (measured
# 3.6e-7 on 20-1000 Hz; at 1 Hz, beside the 0.5 Hz suspension modes, 5.5e-6 with the accelerometer at p1 and
# 4.8e-5 with it at the far end, where the rigid-body translation and rotation nearly cancel in the transfer FRFs:
# the eigenvalues' absolute error eps * lambda_max, lambda_max 2e11 times the first rigid-body lambda)
BEAM_BAND_RTOL = 2e-6
BEAM_LOW_RTOL = 1e-4


def _refined_direct(model, theta, omega):
    """A direct solve with two steps of iterative refinement, residuals in extended precision (the truth)."""
    from bayespelvis.frf.stiffness import dynamic_stiffness

    z = dynamic_stiffness(model, theta, omega)
    b = np.broadcast_to(model.input_vector.astype(complex), z.shape[:-1])[..., None]
    x = np.linalg.solve(z, b)
    for _ in range(2):
        zx = np.einsum("fij,fjk->fik", z.astype(np.clongdouble), x.astype(np.clongdouble))
        x = x + np.linalg.solve(z, (b - zx).astype(complex))
    return model.output_map @ x[..., 0].T


def test_a_beam_with_a_loss_factor_takes_the_modal_route_on_every_line():
    """No low-rank damping (the beam's C is exactly zero): the Woodbury margin does not apply, so a finite-element
    model's large lambda_max does not send every line to the direct solve (before: 204 s for one beam update on
    981 lines, now 4 s); the route's error stays within its tolerance of the peak."""
    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.spec import load_model
    from bayespelvis.model.specimens import draw_specimen

    beam = build_model(load_model("beam-freefree.toml"))
    f = np.r_[1.0, 2.0, np.arange(20.0, 1001.0, 7.0), 51.476, 141.878]  # two lines on damped peaks
    f.sort()
    omega = 2 * np.pi * f
    ev = modal_evaluator(beam, omega)
    for seed in (1, 2):
        theta = draw_specimen(beam, np.random.default_rng(seed))
        assert ev.factorize(theta) is not None  # the modal route, not the direct fallback
        h, truth = ev(theta[None])[0], _refined_direct(beam, theta, omega)
        err = np.abs(h - truth) / np.abs(truth).max()
        assert err[:, f >= 20].max() <= BEAM_BAND_RTOL
        assert err.max() <= BEAM_LOW_RTOL


def test_a_beams_unsafe_lines_alone_are_solved_directly():
    """A 0.05 Hz grid through the beam's suspension modes (undamped: the loss factor acts on K, whose rigid-body
    part is the suspension's 100 N/m only): the lines beside them go to the direct solve, the others stay modal."""
    from bayespelvis.frf.modal_route import _unsafe_lines
    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.spec import load_model

    beam = build_model(load_model("beam-freefree.toml"))
    theta = beam.parameters.nominal
    f = np.r_[np.arange(0.0, 2.0, 0.05), np.arange(20.0, 200.0, 0.5)]
    omega = 2 * np.pi * f
    ev = modal_evaluator(beam, omega)
    basis = modal_basis(beam, theta[None])
    from bayespelvis.frf.stiffness import term_coefficients

    coef = term_coefficients(beam, theta[None], omega)
    dd = 1.0 / (basis.lam[:, :, None] * coef["K"][:, None, :] + coef["M"][:, None, :])
    bad = _unsafe_lines(basis.lam, coef["K"], coef["M"], dd, 0)[0]
    assert 0 < bad.sum() <= 4 and f[bad].max() < 1.0  # the lines at the suspension modes, no other
    h, truth = ev(theta[None])[0], _refined_direct(beam, theta, omega)
    err = np.abs(h - truth) / np.abs(truth).max()
    assert_array_equal(h[:, bad], ev._direct(theta, np.flatnonzero(bad)))  # solved directly
    assert err.max() <= BEAM_LOW_RTOL


def test_a_line_on_an_undamped_beam_frequency_is_finite():
    """Review finding: with the loss factor at 0 a line on a natural frequency has D = 0, whose complex reciprocal
    is nan, not inf; it must be flagged (solved directly), not returned as nan."""
    import scipy.linalg as sl

    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.spec import load_model

    beam = build_model(load_model("beam-freefree.toml"))
    theta = beam.parameters.nominal.copy()
    theta[beam.parameters.index("eta")] = 0.0
    lam = sl.eigh(beam.matrix("K", theta), beam.matrix("M", theta), eigvals_only=True)
    omega = np.sort(np.r_[2 * np.pi * np.arange(20.0, 200.0, 5.0), np.sqrt(lam[2:4])])
    assert np.isfinite(modal_evaluator(beam, omega)(theta[None])).all()


def test_the_direct_solve_of_a_batch_in_blocks_is_that_of_each_vector():
    """frf_direct holds at most _DIRECT_BLOCK entries of Z (a 116-vector batch of a 122-dof beam on 600 lines was
    15 GiB at once); blocks over vectors and lines give each vector's own result."""
    from bayespelvis.frf import synthesis
    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.spec import load_model
    from bayespelvis.model.specimens import draw_specimen

    beam = build_model(load_model("beam-freefree.toml"))
    thetas = np.array([draw_specimen(beam, np.random.default_rng(s)) for s in range(3)])
    omega = 2 * np.pi * np.linspace(20.0, 1000.0, 50)
    old = synthesis._DIRECT_BLOCK
    try:
        synthesis._DIRECT_BLOCK = 7 * beam.n_dof**2  # 7 lines of one vector per block
        blocked = frf_direct(beam, thetas, omega)
    finally:
        synthesis._DIRECT_BLOCK = old
    for i, t in enumerate(thetas):
        assert_array_equal(blocked[i], frf_direct(beam, t, omega))
