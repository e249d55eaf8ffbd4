"""The law registry: each added term against an independent construction of the same physics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.errors import ModelError
from bayespelvis.frf.derivatives import frf_jacobian
from bayespelvis.frf.grids import UPDATING_GRID
from bayespelvis.frf.stiffness import dynamic_stiffness
from bayespelvis.frf.synthesis import auto_method, frf, frf_direct
from bayespelvis.modal.exact import exact_poles
from bayespelvis.modal.fixed_point import fixed_point_modes
from bayespelvis.model.assembly import build_model, default_model
from bayespelvis.model.geometry import BODIES
from bayespelvis.model.spec import load_model

ROOT = Path(__file__).parents[2]
FRF_RTOL = 1e-9  # of each FRF's peak: two exact routes of one linear solve
JACOBIAN_RTOL = 1e-5  # analytic derivative against a central difference of the direct solve


def _model_with(tmp_path: Path, text: str):
    f = tmp_path / "m.toml"
    f.write_text('[model]\nextends = "pelvis.toml"\nf_max_hz = 550.0\n' + text)
    return build_model(load_model(f))


def _theta(model, **values: float) -> np.ndarray:
    theta = model.parameters.vector(f_k=0.7, f_c=0.6)
    for k, v in values.items():
        theta[model.parameters.index(k)] = v
    return theta


def _fd_check(model, theta, names, omega=UPDATING_GRID.omega):
    _, dh = frf_jacobian(model, theta, omega)
    for name in names:
        i = model.parameters.index(name)
        e = 1e-6 * max(abs(theta[i]), 1e-3)
        tp, tm = theta.copy(), theta.copy()
        tp[i] += e
        tm[i] -= e
        fd = (frf_direct(model, tp, omega, refine=True) - frf_direct(model, tm, omega, refine=True)) / (2 * e)
        scale = np.abs(fd).max()
        assert np.all(np.abs(dh[i] - fd) <= JACOBIAN_RTOL * scale + 1e-30), name


def _sacrum_row(point: np.ndarray, cg: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Displacement of a sacrum point along ``d`` per dof: ``d . (u + theta x (p - cg))`` (small rotations)."""
    g = np.zeros(18)
    s = 6 * BODIES.index("sacrum")
    g[s : s + 3] = d
    g[s + 3 : s + 6] = np.cross(point - cg, d)  # d . (theta x r) = theta . (r x d)
    return g


SENSOR = (
    '[parameters.m_s]\nvalue = 0.004\nunit = "kg"\nprior = {distribution = "uniform", lower = 0.0, upper = 0.02}\n'
    '[[terms]]\nlaw = "point_mass"\nparameter = "m_s"\npoints = "measurement"\n'
)


def test_point_mass_adds_the_kinetic_energy_of_a_mass_at_each_point(tmp_path):
    model = _model_with(tmp_path, SENSOR)
    base = default_model()
    dm = model.matrix_derivative("M", "m_s")
    pts = base.spec.geometry.measurement_sacrum
    s = 6 * BODIES.index("sacrum")
    cg = base.spec.geometry.cg_sacrum
    # a unit translation of the sacrum moves its 3 sensors by 1: 3 sensor masses
    assert_allclose(dm[s, s], 3.0, rtol=1e-14)
    # a unit rotation about z through the centre moves point p by e_z x (p - cg)
    r = pts - cg
    assert_allclose(dm[s + 5, s + 5], np.sum(r[:, 0] ** 2 + r[:, 1] ** 2), rtol=1e-12)
    assert not model.matrix_spec("M").diagonal  # off the centre of gravity: translation-rotation coupling
    assert auto_method(model, 56) == "modal"


def test_point_mass_frf_routes_and_jacobian_agree(tmp_path):
    model = _model_with(tmp_path, SENSOR)
    theta = _theta(model, m_s=0.004)
    w = UPDATING_GRID.omega
    h, hd = frf(model, theta, w), frf_direct(model, theta, w)
    assert_allclose(h, hd, rtol=0, atol=FRF_RTOL * np.abs(hd).max())
    _fd_check(model, theta, ["m_s", "k_ph", "f_k"])
    # exact poles and the fixed point see the added mass: the lowest mode moves down
    f0 = exact_poles(default_model(), default_model().parameters.vector(f_k=0.7, f_c=0.6)).frequency_hz[0]
    assert exact_poles(model, theta).frequency_hz[0] < f0
    assert fixed_point_modes(model, theta).frequency_hz[0] < f0


def test_resonator_is_the_condensed_extra_dof(tmp_path):
    """A 19-dof model with the resonator's mass as a dof, solved directly, against the condensed law."""
    model = _model_with(
        tmp_path,
        '[parameters.m_r]\nvalue = 0.05\nunit = "kg"\n[parameters.f_r]\nvalue = 120.0\nunit = "Hz"\n'
        '[parameters.z_r]\nvalue = 0.05\nunit = "1"\n'
        '[[terms]]\nlaw = "resonator"\nmass = "m_r"\nfrequency = "f_r"\ndamping = "z_r"\npoint = "sacrum.p2"\n'
        "direction = [0.0, 0.6, 0.8]\n",
    )
    base = default_model()
    theta = _theta(model, m_r=0.05, f_r=120.0, z_r=0.05)
    w = np.linspace(1.0, 3400.0, 97)
    z18 = dynamic_stiffness(base, theta[: base.parameters.size], w)
    geo = base.spec.geometry
    g = _sacrum_row(geo.measurement_sacrum[1], geo.cg_sacrum, np.array([0.0, 0.6, 0.8]))
    m, wr, zeta = 0.05, 2 * np.pi * 120.0, 0.05
    k, c = m * wr**2, 2 * zeta * m * wr
    z19 = np.zeros((w.size, 19, 19), dtype=complex)
    z19[:, :18, :18] = z18 + (k + 1j * w[:, None, None] * c) * np.outer(g, g)
    z19[:, :18, 18] = z19[:, 18, :18] = -(k + 1j * w[:, None] * c) * g
    z19[:, 18, 18] = k + 1j * w * c - w**2 * m
    b = np.r_[base.input_vector, 0.0]
    x = np.linalg.solve(z19, np.broadcast_to(b, (w.size, 19))[..., None])[..., 0]
    h19 = base.output_map @ x[:, :18].T
    h = frf(model, theta, w)
    assert_allclose(h, h19, rtol=0, atol=FRF_RTOL * np.abs(h19).max())
    _fd_check(model, theta, ["m_r", "f_r", "z_r"])
    with pytest.raises(ModelError, match="exact poles"):
        exact_poles(model, theta)


def test_grounded_spring_and_loss_factor(tmp_path):
    model = _model_with(
        tmp_path,
        '[parameters.k_g]\nvalue = 2e4\nunit = "N/m"\n[parameters.eta]\nvalue = 0.02\nunit = "1"\n'
        '[[terms]]\nlaw = "grounded_spring"\nparameter = "k_g"\npoint = "sacrum.p1"\ndirection = [0, 0, 1]\n'
        '[[terms]]\nlaw = "loss_factor"\nparameter = "eta"\n',
    )
    theta = _theta(model, k_g=2e4, eta=0.02)
    base = default_model()
    dk = model.matrix("K", theta) - base.matrix("K", theta[: base.parameters.size])
    geo = base.spec.geometry
    g = _sacrum_row(geo.measurement_sacrum[0], geo.cg_sacrum, np.array([0.0, 0.0, 1.0]))
    assert_allclose(dk, 2e4 * np.outer(g, g), rtol=0, atol=1e-9 * 2e4)
    w = UPDATING_GRID.omega
    assert_allclose(frf(model, theta, w), frf_direct(model, theta, w), rtol=0, atol=FRF_RTOL * 1e-3)
    _fd_check(model, theta, ["k_g", "eta"])
    # the loss factor is a constant imaginary stiffness: Eq. 1 stays a quadratic in s with exact poles,
    # whose pole-residue sum is the direct solve
    assert model.polynomial
    hd = frf_direct(model, theta, w)
    assert_allclose(frf(model, theta, w, method="poles"), hd, rtol=0, atol=FRF_RTOL * np.abs(hd).max())


def test_power_law_reproduces_the_linear_law_at_exponent_one(tmp_path):
    """g (omega/omega_max)^1 with g = f_k / 4 is the paper's frequency stiffness (Eq. 3)."""
    model = _model_with(
        tmp_path,
        '[parameters.g_k]\nvalue = 0.25\nunit = "1"\n[parameters.a_k]\nvalue = 1.0\nunit = "1"\n'
        '[[terms]]\nlaw = "power_law_stiffness"\ncoefficient = "g_k"\nexponent = "a_k"\n',
    )
    base = default_model()
    w = UPDATING_GRID.omega
    t_base = base.parameters.vector(f_k=1.0, f_c=0.5)
    t_pl = model.parameters.vector(f_k=0.0, f_c=0.5, g_k=0.25, a_k=1.0)
    assert_allclose(
        frf(model, t_pl, w), frf(base, t_base, w), rtol=0, atol=FRF_RTOL * np.abs(frf(base, t_base, w)).max()
    )
    _fd_check(model, model.parameters.vector(f_k=0.3, f_c=0.5, g_k=0.2, a_k=0.6), ["g_k", "a_k"])
    assert not model.polynomial  # no exact poles: frf takes the modal route on any grid
    assert auto_method(model, 11001) == "modal"
