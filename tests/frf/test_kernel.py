"""The compiled kernel of the modal route against the NumPy reference and the refined direct solve.

Both routes carry the rounding error of the undamped eigenvalues (``eps lambda_max`` on ``D``), which the
resonances amplify: measured against the direct solve with iterative refinement, the NumPy route is off by up
to ~1e-11 of the peak (case 1, whose low modes have 0.01 % damping) and the kernel by up to ~5e-12, each in its
own rounding (the kernel's unpivoted ``L D L^T`` is not the cause: in NumPy it gives LU's errors to 3 digits).
So 1e-12 of the peak between the two is below the reference's own rounding: the kernel is held to
:data:`ROUNDING` of the peak against NumPy (measured <= 2.6e-12 on cases 2-7) and, everywhere, to at most
twice the NumPy route's own distance from the truth plus :data:`ROUNDING`.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis._threads import KERNEL_THREADS_VARIABLE, blas_threads, kernel_threads
from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.priors import model_prior
from bayespelvis.errors import ParameterError
from bayespelvis.frf import _kernel
from bayespelvis.frf.data import simulate
from bayespelvis.frf.derivatives import ModalJacobian
from bayespelvis.frf.grids import MODAL_GRID, SCREENING_GRID, UPDATING_GRID
from bayespelvis.frf.modal_route import ModalEvaluator
from bayespelvis.frf.synthesis import frf_direct
from bayespelvis.model.assembly import build_model
from bayespelvis.model.cases import CASES
from bayespelvis.model.spec import load_model
from tests.frf.extended import MODELS, derivative_peak_error, off_nominal

#: Kernel against NumPy, relative to the peak |H| (two roundings of the eigenvalues, each ~1e-12).
ROUNDING = 5e-12
#: The kernel's distance from the refined direct solve, at most this multiple of the NumPy route's (+ ROUNDING).
TRUTH_FACTOR = 2.0
#: Log-likelihoods (nats): FRF rounding of ~1e-12 of the peak against noise of ~1e-3 of it moves them ~1e-6.
LOGLIK_ATOL = 1e-4
#: Jacobian columns, relative to each parameter's peak sensitivity (rounding of both routes).
JACOBIAN_RTOL = 1e-9
EXAMPLE_FILES = ("pelvis", "pelvis-sensors", "pelvis-delay", "beam-freefree")


#: The paper's model with a sensitivity error on two channels (an output law that is constant along the lines).
GAIN_MODEL = (
    '[model]\nextends = "pelvis.toml"\nname = "pelvis-gain"\n'
    '[parameters.gain_4]\nvalue = 1.03\nunit = "1"\n'
    '[[output_laws]]\nlaw = "channel_gain"\nparameter = "gain_4"\nchannels = ["{a}", "{b}"]\n'
)


@pytest.fixture(scope="module")
def examples(tmp_path_factory):
    models = {name: build_model(load_model(MODELS / f"{name}.toml")) for name in EXAMPLE_FILES}
    labels = [c.label for c in models["pelvis"].outputs]
    f = tmp_path_factory.mktemp("gain") / "pelvis-gain.toml"
    f.write_text(GAIN_MODEL.format(a=labels[3], b=labels[4]))
    models["pelvis-gain"] = build_model(load_model(f))
    return models


@pytest.fixture
def numpy_kernel(monkeypatch):
    """A context that forces the NumPy path (``BAYESPELVIS_KERNEL=numpy``)."""

    def force():
        monkeypatch.setenv(_kernel.KERNEL_VARIABLE, "numpy")

    return force


def _both(monkeypatch, call):
    """``call()`` on the compiled kernel, then on the NumPy path."""
    monkeypatch.delenv(_kernel.KERNEL_VARIABLE, raising=False)
    assert _kernel.backend() == "numba"
    compiled = call()
    monkeypatch.setenv(_kernel.KERNEL_VARIABLE, "numpy")
    reference = call()
    monkeypatch.delenv(_kernel.KERNEL_VARIABLE)
    return compiled, reference


def _peak_errors(h, h0, href):
    """Per vector: |kernel - NumPy|, |kernel - truth|, |NumPy - truth|, each over the peak |truth|."""
    axes = tuple(range(1, h.ndim))
    peak = np.abs(href).max(axis=axes)
    return (np.abs(h - h0).max(axis=axes) / peak, np.abs(h - href).max(axis=axes) / peak,
            np.abs(h0 - href).max(axis=axes) / peak)  # fmt: skip


def _assert_close_to_reference(h, h0, href, strict):
    kern_np, kern_truth, np_truth = _peak_errors(h, h0, href)
    assert np.all(kern_truth <= TRUTH_FACTOR * np_truth + ROUNDING), (kern_truth, np_truth)
    if strict:
        assert np.all(kern_np <= ROUNDING), kern_np


@pytest.mark.parametrize("case", range(1, 8))
@pytest.mark.parametrize("grid", [UPDATING_GRID, SCREENING_GRID], ids=["updating", "screening"])
def test_kernel_reproduces_numpy_on_the_seven_cases(monkeypatch, model, case, grid):
    theta = CASES[case].theta(model) * np.random.default_rng(case).uniform(0.9, 1.1, (4, model.parameters.size))
    ev = ModalEvaluator(model, grid.omega)
    h, h0 = _both(monkeypatch, lambda: ev(theta))
    href = frf_direct(model, theta, grid.omega, refine=True)
    _assert_close_to_reference(h, h0, href, strict=case != 1)


@pytest.mark.parametrize("name", EXAMPLE_FILES)
def test_kernel_on_the_example_model_files_and_prior_draws(monkeypatch, examples, name):
    """Every example file: off-nominal and 8 prior draws; the beam's loss factor (complex c_K) stays on NumPy."""
    m = examples[name]
    ev = ModalEvaluator(m, UPDATING_GRID.omega)
    if name == "beam-freefree":
        assert not ev.fast and ev._plan() is None  # the general path: NumPy (docs/kernel.md)
        return
    assert ev._plan() is not None
    prior = model_prior(m, m.free_parameters(None))
    theta = np.tile(off_nominal(m), (9, 1))
    theta[1:, m.parameters.indices(m.free_parameters(None))] = prior.sample(np.random.default_rng(5), 8)
    h, h0 = _both(monkeypatch, lambda: ev(theta))
    href = frf_direct(m, theta, UPDATING_GRID.omega, refine=True)
    _assert_close_to_reference(h, h0, href, strict=False)


def test_kernel_on_the_11001_line_grid_in_two_threads(monkeypatch, model):
    """One vector on many lines is split into ranges of line blocks: the same FRFs as in one thread."""
    theta = CASES[7].theta(model)
    ev = ModalEvaluator(model, MODAL_GRID.omega[::4])
    monkeypatch.setenv(KERNEL_THREADS_VARIABLE, "2")
    h2 = ev(theta)
    monkeypatch.setenv(KERNEL_THREADS_VARIABLE, "1")
    h1, h0 = _both(monkeypatch, lambda: ev(theta))
    assert_allclose(h2, h1, rtol=0, atol=0)
    _assert_close_to_reference(h1[None], h0[None], frf_direct(model, theta, ev.omega, refine=True)[None], False)


def test_batches_in_threads_equal_one_thread(monkeypatch, model):
    theta = CASES[7].theta(model) * np.random.default_rng(2).uniform(0.9, 1.1, (24, model.parameters.size))
    ev = ModalEvaluator(model, UPDATING_GRID.omega)
    monkeypatch.setenv(KERNEL_THREADS_VARIABLE, "2")
    h2 = ev(theta)
    monkeypatch.setenv(KERNEL_THREADS_VARIABLE, "1")
    assert_allclose(h2, ev(theta), rtol=0, atol=0)
    assert_allclose(ev(theta[3]), h2[3], rtol=0, atol=0)


@pytest.mark.parametrize("which", ["pelvis", "pelvis-sensors", "pelvis-delay"])
def test_jacobian_of_the_kernel_matches_numpy(monkeypatch, examples, which):
    m = examples[which]
    theta = off_nominal(m)
    # a fresh engine per route (an engine reuses the factors of its last vector)
    (h, dh), (h0, dh0) = _both(monkeypatch, lambda: ModalJacobian(m, UPDATING_GRID.omega).frf_jacobian(theta))
    assert np.max(np.abs(h - h0)) <= ROUNDING * np.abs(h0).max()
    assert derivative_peak_error(dh, dh0) <= JACOBIAN_RTOL


@pytest.mark.parametrize("noise", ["gaussian", "jeffreys", "eq6", "eq8"])
@pytest.mark.parametrize("which", ["pelvis", "pelvis-delay", "pelvis-gain"])
def test_likelihood_of_the_kernel_matches_numpy(monkeypatch, examples, noise, which):
    """The fused sum of squares (output laws applied in the kernel) gives NumPy's log-likelihood."""
    m = examples[which]
    theta = off_nominal(m)
    data = simulate(m, theta, "updating", noise=True, rng=np.random.default_rng(3))
    lik = FRFLikelihood(m, data, m.free_parameters(None), fixed=theta, noise=noise)
    x = theta[lik._free_index] * np.random.default_rng(4).normal(1.0, 1e-3, (6, lik._free_index.size))
    (one, batch), (_one0, batch0) = _both(monkeypatch, lambda: (lik(x[0]), lik(x)))
    assert_allclose(batch, batch0, rtol=0, atol=LOGLIK_ATOL)
    assert_allclose(one, batch0[0], rtol=0, atol=LOGLIK_ATOL)
    assert one.shape == () and batch.shape == (6,)


def test_kernel_declines_a_line_on_an_undamped_natural_frequency(model):
    """The Woodbury guard in the kernel: that vector is handed to the NumPy path (which solves directly)."""
    theta = CASES[1].theta(model)
    ev0 = ModalEvaluator(model, UPDATING_GRID.omega)
    lam, _phi, *_ = ev0._basis(theta[None])
    omega = np.sort(np.r_[np.sqrt(lam[0, 5]), UPDATING_GRID.omega[:5]])
    ev = ModalEvaluator(model, omega)
    plan = ev._plan()
    assert plan is not None
    _h, status = plan.frf(np.stack([theta, CASES[7].theta(model)]))
    assert status.tolist() == [1, 0]
    h = ev(theta)
    assert np.all(np.isfinite(h))
    href = frf_direct(model, theta, omega, refine=True)
    assert np.abs(h - href).max() <= 1e-9 * np.abs(href).max()


def test_environment_variable_forces_numpy(monkeypatch, model):
    ev = ModalEvaluator(model, UPDATING_GRID.omega)
    monkeypatch.setenv(_kernel.KERNEL_VARIABLE, "numpy")
    assert _kernel.backend() == "numpy" and ev._plan() is None
    monkeypatch.setenv(_kernel.KERNEL_VARIABLE, "NumBa")
    assert _kernel.backend() == "numba" and ev._plan() is not None
    monkeypatch.setenv(_kernel.KERNEL_VARIABLE, "fortran")
    with pytest.raises(ParameterError, match=r"BAYESPELVIS_KERNEL='fortran' must be one of"):
        _kernel.backend()


def test_without_numba_one_warning_then_numpy(monkeypatch, model):
    real_import = importlib.import_module

    def no_numba(name, *args):
        if name == "bayespelvis.frf._kernel_numba":
            raise ImportError("No module named 'numba'")
        return real_import(name, *args)

    monkeypatch.setattr(_kernel, "_module", None)
    monkeypatch.setattr(_kernel, "_import_failed", False)
    monkeypatch.setattr(importlib, "import_module", no_numba)
    monkeypatch.delenv(_kernel.KERNEL_VARIABLE, raising=False)
    ev = ModalEvaluator(model, UPDATING_GRID.omega)
    theta = CASES[7].theta(model)
    with pytest.warns(RuntimeWarning, match=r"compiled FRF kernel is unavailable .*numba.*; using the NumPy path") as w:
        h = ev(theta)
        h_again = ev(theta)
    assert len(w) == 1
    assert _kernel.backend() == "numpy"
    href = frf_direct(model, theta, UPDATING_GRID.omega)
    assert np.abs(h - href).max() <= 1e-9 * np.abs(href).max()
    assert_allclose(h_again, h, rtol=0, atol=0)


def test_kernel_threads_follow_the_thread_policy(monkeypatch):
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS", "NUMBA_NUM_THREADS"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.delenv(KERNEL_THREADS_VARIABLE, raising=False)
    cores = kernel_threads()
    assert cores >= 1
    assert kernel_threads({KERNEL_THREADS_VARIABLE: "3", "OMP_NUM_THREADS": "1"}) == 3
    assert kernel_threads({"OMP_NUM_THREADS": "2", "NUMBA_NUM_THREADS": "1"}) == 1  # the user's choice
    assert kernel_threads({"OPENBLAS_NUM_THREADS": "1"}) == cores  # BLAS-only: the Makefile's setting
    with blas_threads(children=True):  # the policy's own export (as in the CLI) does not count ...
        assert kernel_threads() == cores
        assert kernel_threads(dict(__import__("os").environ)) == 1  # ... but binds the processes it starts
    for bad in ("0", "two"):
        with pytest.raises(ParameterError, match=KERNEL_THREADS_VARIABLE):
            kernel_threads({KERNEL_THREADS_VARIABLE: bad})


def test_a_line_with_d_exactly_zero_is_solved_directly_not_raised():
    """Review finding: numba's Python error model raised ZeroDivisionError where |c_K lambda + c_M| is exactly 0.

    One-ulp steps about an undamped natural frequency of case 1 find the line where the kernel's D is 0.0; the
    kernel must decline that vector (NumPy's direct solve), giving finite receptances."""
    pytest.importorskip("numba")
    from bayespelvis.frf import _kernel_numba as kn
    from bayespelvis.frf.grids import UPDATING_GRID
    from bayespelvis.frf.modal_route import ModalEvaluator
    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.cases import CASES
    from bayespelvis.model.spec import default_model_path, load_model

    m = build_model(load_model(default_model_path()))
    th = CASES[1].theta(m)
    lam0 = ModalEvaluator(m, UPDATING_GRID.omega)._basis(th[None])[0][0]
    for mode in range(3, 18):
        om = np.unique(np.sqrt(lam0[mode]) * (1 + np.arange(-3000, 3001) * 2.2e-16))
        plan = ModalEvaluator(m, om)._plan()
        if plan is None:
            pytest.skip("the kernel does not run here")
        lam, _phi, _rq, _uu, _sw, c, _scale, _st = kn._vector(np.ascontiguousarray(th[plan.gather]), *plan.consts)
        hit = np.flatnonzero(lam[mode] * c[0] + c[1] == 0.0)
        if hit.size:
            h = ModalEvaluator(m, np.r_[UPDATING_GRID.omega[1:5], om[hit[0]]])(th)
            assert np.isfinite(h).all()
            return
    pytest.skip("no line with D exactly 0 found near the natural frequencies")
