"""Modal damping (``law = "modal_damping"``): a damping ratio per undamped mode, through every route.

Ground truths independent of the package's eigen code: the closed form ``C_m = 2 zeta M^1/2 sqrtm(M^-1/2 K M^-1/2)
M^1/2`` for one ratio on every mode, modal superposition with ``scipy.linalg.eigh(K, M)``, the poles of a
proportionally damped mode (``-zeta omega +- j omega sqrt(1 - zeta^2)``), and central differences.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest
import scipy.linalg
from numpy.testing import assert_allclose

from bayespelvis.errors import ModelError
from bayespelvis.frf.derivatives import frf_jacobian
from bayespelvis.frf.grids import UPDATING_GRID
from bayespelvis.frf.modal_damping import damping_matrix, damping_sensitivity
from bayespelvis.frf.modal_route import frf_modal
from bayespelvis.frf.synthesis import frf, frf_direct, frf_poles
from bayespelvis.modal.exact import exact_poles
from bayespelvis.modal.fixed_point import fixed_point_modes
from bayespelvis.model.assembly import PelvisModel, build_model
from bayespelvis.model.spec import load_model, parse_model
from tests.frf.test_synthesis import peak_relative_error

BEAM_ROUTES_RTOL = 1e-7  # modal route against the direct solve on the 82-dof beam (its own error: docs/beam.md)
PELVIS_ROUTES_RTOL = 1e-10  # the paper's 18 dofs, Woodbury with the 8 dashpots plus the modal diagonal
RATIO_RTOL = 1e-9  # a damping ratio from the exact poles against the declared one
JACOBIAN_RTOL = 1e-5  # analytic derivative against central differences, of the derivative's peak
SUPERPOSITION_RTOL = 1e-7  # modal superposition by scipy against the package, of the peak


def _ratio(value: float) -> dict[str, Any]:
    return {"value": value, "unit": "1", "prior": {"distribution": "uniform", "lower": 0.0, "upper": 0.05}}


def beam_with_modal_damping(**extra: Any) -> PelvisModel:
    """The free-free beam file with its loss factor replaced by two modal-damping entries."""
    raw = copy.deepcopy(load_model("beam-freefree.toml").raw)
    raw["terms"] = [t for t in raw["terms"] if t["law"] != "loss_factor"]
    del raw["parameters"]["eta"]
    raw["parameters"]["zeta_a"] = _ratio(0.002)
    raw["parameters"]["zeta_b"] = _ratio(0.004)
    raw["terms"] += [
        {"law": "modal_damping", "parameter": "zeta_a", "modes": [3, 3], "name": "first_bending"},
        {"law": "modal_damping", "parameter": "zeta_b", "modes": [4, 200], "name": "higher_bending"},
    ]
    raw["versions"] = {"EB": {"free": ["EI", "rho_A", "zeta_a", "zeta_b"]}}
    for key, value in extra.items():
        raw[key] = value
    return build_model(parse_model(raw))


@pytest.fixture(scope="module")
def beam() -> PelvisModel:
    return beam_with_modal_damping()


def _off_nominal(model: PelvisModel, factors: dict[str, float]) -> np.ndarray:
    th = model.parameters.nominal.copy()
    for name, f in factors.items():
        th[model.parameters.index(name)] *= f
    return th


def test_one_ratio_on_every_mode_is_the_closed_form_square_root() -> None:
    raw = copy.deepcopy(load_model("beam-freefree.toml").raw)
    raw["parameters"]["zeta"] = _ratio(0.003)
    raw["terms"].append({"law": "modal_damping", "parameter": "zeta"})
    model = build_model(parse_model(raw))
    th = model.parameters.nominal
    m, k = model.matrix("M", th), model.matrix("K", th)
    mh = scipy.linalg.sqrtm(m).real
    mhi = np.linalg.inv(mh)
    expected = 2 * 0.003 * mh @ scipy.linalg.sqrtm(mhi @ k @ mhi).real @ mh
    assert_allclose(damping_matrix(model, th), expected, atol=1e-9 * np.abs(expected).max())


def test_exact_poles_have_the_declared_ratio_of_each_mode(beam: PelvisModel) -> None:
    th = _off_nominal(beam, {"EI": 1.07, "zeta_a": 1.5})
    poles = exact_poles(beam, th)
    lam = scipy.linalg.eigh(beam.matrix("K", th), beam.matrix("M", th), eigvals_only=True)
    zeta = np.r_[0.0, 0.0, 0.003, np.full(lam.size - 3, 0.004)]
    assert_allclose(poles.damping_ratio[2:12], zeta[2:12], rtol=RATIO_RTOL)
    assert np.all(poles.damping_ratio[:2] < 1e-9)  # the suspension modes have no ratio
    up = poles.poles[: beam.n_dof]
    assert_allclose(np.abs(up[2:12]), np.sqrt(lam[2:12]), rtol=1e-10)  # |pole| is the undamped frequency


def test_fixed_point_gives_the_declared_ratios_without_iterating(beam: PelvisModel) -> None:
    th = _off_nominal(beam, {"rho_A": 0.93})
    res = fixed_point_modes(beam, th)
    assert_allclose(res.damping_ratio[2:10], np.r_[0.002, np.full(7, 0.004)], rtol=RATIO_RTOL)
    assert np.all(res.iterations == 0)


def test_modal_superposition_by_scipy_matches_every_route(beam: PelvisModel) -> None:
    th = _off_nominal(beam, {"EI": 0.9, "zeta_b": 0.6})
    w = 2 * np.pi * np.linspace(20.0, 1000.0, 400)
    lam, phi = scipy.linalg.eigh(beam.matrix("K", th), beam.matrix("M", th))
    zeta = np.r_[0.0, 0.0, 0.002, np.full(lam.size - 3, 0.0024)]
    om = np.sqrt(np.maximum(lam, 0.0))
    modal_out = beam.output_map @ phi
    modal_in = phi.T @ beam.input_vector
    den = om[None, :] ** 2 - w[:, None] ** 2 + 2j * zeta * om * w[:, None]
    expected = (modal_out[:, None, :] * (modal_in / den)[None]).sum(axis=-1)
    for route in (frf_direct, frf_modal, frf_poles, frf):
        assert peak_relative_error(route(beam, th, w), expected) < SUPERPOSITION_RTOL, route.__name__


def test_modal_route_with_dashpots_matches_the_direct_solve() -> None:
    raw = copy.deepcopy(load_model().raw)
    raw["parameters"]["zeta_m"] = _ratio(0.01)
    raw["terms"].append({"law": "modal_damping", "parameter": "zeta_m", "modes": [2, 9]})
    model = build_model(parse_model(raw))
    th = model.parameters.nominal.copy()
    th[model.parameters.index("f_c")] = 0.8
    h = frf_modal(model, th, UPDATING_GRID.omega)
    assert peak_relative_error(h, frf_direct(model, th, UPDATING_GRID.omega)) < PELVIS_ROUTES_RTOL
    _, dm = frf_jacobian(model, th, UPDATING_GRID.omega, method="modal")
    _, dd = frf_jacobian(model, th, UPDATING_GRID.omega, method="direct")
    assert np.max(np.abs(dm - dd)) / np.max(np.abs(dd)) < 1e-8


def _central(model: PelvisModel, th: np.ndarray, k: int, h: float, w: np.ndarray) -> np.ndarray:
    up, down = th.copy(), th.copy()
    up[k] += h
    down[k] -= h
    return (frf_direct(model, up, w) - frf_direct(model, down, w)) / (2 * h)


@pytest.mark.parametrize("name, rel_step", [("EI", 1e-4), ("rho_A", 1e-4), ("zeta_a", 1e-2), ("zeta_b", 1e-2)])
def test_derivatives_match_central_differences(beam: PelvisModel, name: str, rel_step: float) -> None:
    """Richardson-extrapolated central differences (error O(h^4)): a ratio's steps must be large, since the direct
    solve beside a lightly damped resonance carries rounding of ~1e-9 of the peak."""
    th = _off_nominal(beam, {"EI": 1.05, "zeta_a": 1.3, "zeta_b": 0.8})
    w = 2 * np.pi * np.linspace(20.0, 1000.0, 120)
    k = beam.parameters.index(name)
    h = rel_step * th[k]
    fd = (4 * _central(beam, th, k, h / 2, w) - _central(beam, th, k, h, w)) / 3
    for method in ("modal", "direct"):
        _, dh = frf_jacobian(beam, th, w, (name,), method=method)
        assert np.max(np.abs(dh[0] - fd)) / np.max(np.abs(fd)) < JACOBIAN_RTOL, method


def _closed_form(k: np.ndarray, m: np.ndarray, zeta: float) -> np.ndarray:
    mh = scipy.linalg.sqrtm(m).real
    mhi = np.linalg.inv(mh)
    return 2 * zeta * mh @ scipy.linalg.sqrtm(mhi @ k @ mhi).real @ mh


def test_sensitivity_stays_finite_and_right_through_a_repeated_frequency() -> None:
    """Two modes with one frequency and one ratio: the divided differences have no 0/0."""
    rng = np.random.default_rng(7)
    m = np.diag([2.0, 2.0, 1.0])
    k0 = np.diag([6.0, 6.0, 9.0])  # lambda = 3, 3, 9
    b = rng.standard_normal((3, 3))
    b = b + b.T
    zeta = 0.02
    lam, phi = scipy.linalg.eigh(k0, m)
    gk = (phi.T @ b @ phi)[None]
    gc = damping_sensitivity(lam, np.full(3, zeta), gk, np.zeros_like(gk), np.zeros((1, 3)))
    mp = m @ phi
    analytic = mp @ gc[0] @ mp.T
    step = 1e-6
    fd = (_closed_form(k0 + step * b, m, zeta) - _closed_form(k0 - step * b, m, zeta)) / (2 * step)
    assert np.all(np.isfinite(analytic))
    assert_allclose(analytic, fd, atol=1e-6 * np.abs(fd).max())


@pytest.mark.parametrize(
    "modes, message",
    [
        ([0, 3], "mode numbers are integers >= 1"),
        ([3, 1], "last mode 1 is below the first 3"),
        ("all", "expected [first, last]"),
        ([2], "expected [first, last]"),
        ([1.5, 3], "mode numbers are integers >= 1"),
        ([500, 600], "mode 500 does not exist"),
    ],
)
def test_bad_mode_range_is_one_line_naming_the_field(modes: Any, message: str) -> None:
    raw = copy.deepcopy(load_model("beam-freefree.toml").raw)
    raw["parameters"]["zeta"] = _ratio(0.003)
    raw["terms"].append({"law": "modal_damping", "parameter": "zeta", "modes": modes})
    with pytest.raises(ModelError, match=r"terms\[4\]\.modes") as err:
        build_model(parse_model(raw))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_overlapping_ranges_and_a_ratio_of_the_wrong_kind_are_refused() -> None:
    raw = copy.deepcopy(load_model("beam-freefree.toml").raw)
    raw["parameters"]["zeta"] = _ratio(0.003)
    raw["parameters"]["zeta2"] = _ratio(0.003)
    raw["terms"] += [
        {"law": "modal_damping", "parameter": "zeta", "modes": [3, 6], "name": "a"},
        {"law": "modal_damping", "parameter": "zeta2", "modes": [6, 8], "name": "b"},
    ]
    with pytest.raises(ModelError, match=r"terms\[5\]\.modes: .*overlap"):
        build_model(parse_model(raw))
    raw = copy.deepcopy(load_model("beam-freefree.toml").raw)
    raw["terms"].append({"law": "modal_damping", "parameter": "rho_A"})
    with pytest.raises(ModelError, match=r"terms\[4\]\.parameter: parameter 'rho_A' is a mass_per_length"):
        parse_model(raw)


@pytest.mark.parametrize("free_ratio", [False, True])
def test_equation_error_carries_modal_damping(free_ratio: bool) -> None:
    """Noise-free data of a specimen, the start at the truth's modes: the force balance is exact, and the
    stiffnesses, masses and (free or held) ratio come back to round-off (``C_m`` is linear in the ratios once the
    modes are held)."""
    from bayespelvis.frf.data import simulate
    from bayespelvis.model.specimens import draw_specimen
    from bayespelvis.update.equation_error import equation_error_estimate

    raw = copy.deepcopy(load_model().raw)
    raw["parameters"]["zeta_m"] = _ratio(0.02)
    raw["terms"].append({"law": "modal_damping", "parameter": "zeta_m", "modes": [1, 18]})
    model = build_model(parse_model(raw))
    truth = draw_specimen(model, np.random.default_rng(11))
    truth[model.parameters.index("zeta_m")] = 0.03
    data = simulate(model, truth, "updating")
    names = [n for n in model.free_parameters("A") if n != "zeta_m"] + (["zeta_m"] if free_ratio else [])
    start = truth.copy()
    start[model.parameters.index("zeta_m")] = 0.02 if free_ratio else 0.03
    est = equation_error_estimate(model, data, names, fixed=start, noise_g=None)
    idx = model.parameters.indices(names)
    assert_allclose(est.theta[idx], truth[idx], rtol=1e-8)


def test_rigid_body_modes_in_a_ratios_range_get_no_damping() -> None:
    """A free-free beam without suspension: its two rigid-body eigenvalues are rounding noise of either sign; the
    damping matrix and the FRFs must not switch with that sign."""
    raw = copy.deepcopy(load_model("beam-freefree.toml").raw)
    for side in ("left", "right"):
        raw["geometry"]["ends"][side] = {"support": "free"}
    del raw["parameters"]["k_suspension"]
    raw["parameters"]["zeta"] = _ratio(0.003)
    raw["terms"].append({"law": "modal_damping", "parameter": "zeta"})
    model = build_model(parse_model(raw))
    th = model.parameters.nominal.copy()
    batch = np.stack([th * (1 + 1e-9 * k) for k in range(4)])
    c = damping_matrix(model, batch)
    assert_allclose(c, np.broadcast_to(damping_matrix(model, th), c.shape), rtol=1e-6, atol=1e-9 * np.abs(c).max())
    w = 2 * np.pi * np.linspace(20.0, 1000.0, 50)
    h = frf_modal(model, batch, w)
    assert peak_relative_error(h[3], frf_direct(model, batch[3], w)) < BEAM_ROUTES_RTOL
