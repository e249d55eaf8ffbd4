"""The beam family: analytic frequencies, element convergence, Timoshenko, ends, layouts, bad input.

Truths are closed forms (Euler-Bernoulli free-free, cantilever, pinned-pinned roots; the Timoshenko
pinned-pinned frequency equation) or an independent construction of the same structure (reciprocity: the
roving-hammer model against a fixed-layout model driven at the hammer's point; the roving accelerometer
against one single-structure model per FRF with the mass at that FRF's point).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest
import scipy.linalg as sl
from numpy.testing import assert_allclose

from bayespelvis.errors import ModelError
from bayespelvis.frf.synthesis import frf, frf_direct
from bayespelvis.model.assembly import PelvisModel, build_model
from bayespelvis.model.spec import parse_model
from bayespelvis.model.specimens import draw_specimen

# roots beta_n L of the Euler-Bernoulli frequency equations (cosh cos = 1 free-free, cosh cos = -1 cantilever)
FREE_FREE_BL = np.array([4.730040745, 7.853204624, 10.99560784, 14.13716549, 17.27875966, 20.42035225])
CANTILEVER_BL = np.array([1.875104069, 4.694091133, 7.854757438, 10.99554073, 14.13716839, 17.27875953])
# relative frequency tolerances
FE_FREQUENCY_RTOL = 1e-4  # 40 Hermite elements, first 6 bending modes (measured: 4.6e-5 at mode 6)
TIMOSHENKO_FREQUENCY_RTOL = 2e-4  # 80 elements, linear shear field (measured: 1e-4 at mode 6)
RECIPROCITY_RTOL = 1e-7  # relative to the largest |H|: two LU solves of one system near resonance (measured 1.3e-9)


def _param(value: float, unit: str) -> dict[str, Any]:
    return {
        "value": value,
        "unit": unit,
        "prior": {"distribution": "uniform", "lower": 0.5 * value, "upper": 2 * value},
    }


def beam_raw(
    elements: int = 40,
    ends: tuple[str, str] = ("free", "free"),
    timoshenko: bool = False,
    layout: str = "roving_hammer",
    sensor_mass: float | None = None,
) -> dict[str, Any]:
    """A 1 m steel-like beam (EI 4000 N m^2, rho_A 20 kg/m) with points at 0, 0.3, 0.55, 1 m."""
    geometry: dict[str, Any] = {
        "length": 1.0,
        "elements": elements,
        "bending_stiffness": "EI",
        "mass_per_length": "rho_A",
        "ends": {"left": {"support": ends[0]}, "right": {"support": ends[1]}},
        "points": {"a": 0.0, "b": 0.3, "c": 0.55, "d": 1.0},
    }
    key = "sensor" if layout == "roving_hammer" else "drive"
    geometry["measurement"] = {"layout": layout, key: "a", "points": ["a", "b", "c", "d"]}
    params = {"EI": _param(4000.0, "N m^2"), "rho_A": _param(20.0, "kg/m"), "eta": _param(0.002, "1")}
    if timoshenko:
        geometry["shear_stiffness"], geometry["rotary_inertia"] = "kGA", "rho_I"
        params["kGA"], params["rho_I"] = _param(2.0e8, "N"), _param(6.7e-4, "kg m")
    terms: list[dict[str, Any]] = [
        {"law": "inertia"},
        {"law": "elastic"},
        {"law": "viscous"},
        {"law": "loss_factor", "parameter": "eta"},
    ]
    if sensor_mass is not None:
        params["m_acc"] = _param(sensor_mass, "kg")
        terms.append({"law": "point_mass", "parameter": "m_acc", "points": "measurement"})
    return {
        "model": {"name": "test-beam", "family": "beam", "f_max_hz": 2000.0},
        "geometry": geometry,
        "parameters": params,
        "terms": terms,
    }


def build(raw: dict[str, Any]) -> PelvisModel:
    return build_model(parse_model(raw))


def natural_frequencies(model: PelvisModel, theta: np.ndarray) -> np.ndarray:
    """Undamped natural frequencies (Hz) of ``(K, M)``, ascending, rigid-body modes included."""
    lam = sl.eigh(model.matrix("K", theta), model.matrix("M", theta), eigvals_only=True)
    return np.sqrt(np.abs(lam)) / (2 * np.pi)


def euler_bernoulli_hz(bl: np.ndarray, ei: float, rho_a: float, length: float = 1.0) -> np.ndarray:
    return bl**2 / (2 * np.pi * length**2) * np.sqrt(ei / rho_a)


def _values(model: PelvisModel, theta: np.ndarray, *names: str) -> list[float]:
    return [float(theta[model.parameters.index(n)]) for n in names]


# --------------------------------------------------------------------------- analytic frequencies


def test_free_free_frequencies_match_euler_bernoulli_roots() -> None:
    model = build(beam_raw())
    theta = draw_specimen(model, np.random.default_rng(1))
    ei, rho_a = _values(model, theta, "EI", "rho_A")
    f = natural_frequencies(model, theta)
    assert np.all(f[:2] < 1e-3 * f[2])  # translation and rotation: rigid-body modes
    assert_allclose(f[2:8], euler_bernoulli_hz(FREE_FREE_BL, ei, rho_a), rtol=FE_FREQUENCY_RTOL)


@pytest.mark.parametrize(
    ("ends", "bl"),
    [
        (("clamped", "free"), CANTILEVER_BL),
        (("free", "clamped"), CANTILEVER_BL),
        (("pinned", "pinned"), np.pi * np.arange(1, 7)),
        (("clamped", "clamped"), FREE_FREE_BL),  # clamped-clamped and free-free share cosh cos = 1
    ],
)
def test_supported_beam_frequencies_match_euler_bernoulli_roots(ends: tuple[str, str], bl: np.ndarray) -> None:
    model = build(beam_raw(ends=ends))
    theta = draw_specimen(model, np.random.default_rng(2))
    ei, rho_a = _values(model, theta, "EI", "rho_A")
    assert_allclose(natural_frequencies(model, theta)[:6], euler_bernoulli_hz(bl, ei, rho_a), rtol=FE_FREQUENCY_RTOL)


def test_element_convergence_is_fourth_order_and_40_elements_suffice() -> None:
    """Hermite cubics: frequency error ~ h^4, so doubling the elements divides it by ~16."""
    truth = euler_bernoulli_hz(FREE_FREE_BL, 4000.0, 20.0)
    errors = {}
    for n in (10, 20, 40):
        model = build(beam_raw(elements=n))
        errors[n] = natural_frequencies(model, model.parameters.nominal)[2:8] / truth - 1
    assert np.all(errors[40] > 0)  # the consistent-mass FE model is stiffer than the beam (Rayleigh-Ritz)
    ratio = errors[20][-1] / errors[40][-1]
    assert 12.0 < ratio < 20.0, ratio
    assert errors[40].max() < FE_FREQUENCY_RTOL  # the discretisation error of the shipped models' 40 elements


# --------------------------------------------------------------------------- Timoshenko, ends


def timoshenko_pinned_hz(n: np.ndarray, ei: float, rho_a: float, kga: float, rho_i: float) -> np.ndarray:
    """Lower branch of the Timoshenko pinned-pinned frequency equation (k = n pi / L, L = 1 m)."""
    k = n * np.pi
    a = rho_i * rho_a / kga
    b = -(rho_a + k**2 * (rho_i + ei * rho_a / kga))
    c = ei * k**4
    return np.sqrt((-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)) / (2 * np.pi)


def test_timoshenko_pinned_beam_matches_closed_form() -> None:
    model = build(beam_raw(elements=80, ends=("pinned", "pinned"), timoshenko=True))
    theta = draw_specimen(model, np.random.default_rng(3))
    ei, rho_a, kga, rho_i = _values(model, theta, "EI", "rho_A", "kGA", "rho_I")
    truth = timoshenko_pinned_hz(np.arange(1, 7), ei, rho_a, kga, rho_i)
    eb = euler_bernoulli_hz(np.pi * np.arange(1, 7), ei, rho_a)
    assert 1e-3 < 1 - truth[-1] / eb[-1] < 0.1  # the effect tested is there (0.3-0.6 % at mode 6)
    assert_allclose(natural_frequencies(model, theta)[:6], truth, rtol=TIMOSHENKO_FREQUENCY_RTOL)


def test_timoshenko_free_free_tends_to_euler_bernoulli_for_stiff_shear_and_no_rotary_inertia() -> None:
    raw = beam_raw(timoshenko=True)
    raw["parameters"]["kGA"] = _param(1e11, "N")  # shear: EI k^2 / kGA ~ 2e-5 at mode 6
    raw["parameters"]["rho_I"] = _param(1e-7, "kg m")  # rotary: rho_I k^2 / rho_A ~ 2e-9
    model = build(raw)
    f = natural_frequencies(model, model.parameters.nominal)
    assert_allclose(f[2:8], euler_bernoulli_hz(FREE_FREE_BL, 4000.0, 20.0), rtol=FE_FREQUENCY_RTOL)


@pytest.mark.parametrize(("k_t", "k_r", "bl"), [(1e13, 1e13, CANTILEVER_BL), (1e-6, 1e-6, FREE_FREE_BL)])
def test_elastic_end_spans_free_to_clamped(k_t: float, k_r: float, bl: np.ndarray) -> None:
    raw = beam_raw()
    raw["geometry"]["ends"]["left"] = {"support": "elastic", "translational": "k_t", "rotational": "k_r"}
    raw["parameters"]["k_t"] = _param(k_t, "N/m")
    raw["parameters"]["k_r"] = _param(k_r, "N m/rad")
    model = build(raw)
    f = natural_frequencies(model, model.parameters.nominal)
    f = f[f > 1.0][:6]  # the soft end leaves two rigid-body modes near 0 Hz
    assert_allclose(f, euler_bernoulli_hz(bl, 4000.0, 20.0), rtol=10 * FE_FREQUENCY_RTOL)


# --------------------------------------------------------------------------- measurement layouts


def test_roving_hammer_equals_hammer_at_each_point_by_reciprocity() -> None:
    """Output p of the roving-hammer model = response at the sensor of a model driven at p (sensor mass in both)."""
    model = build(beam_raw(sensor_mass=0.02))
    theta = draw_specimen(model, np.random.default_rng(4))
    omega = 2 * np.pi * np.linspace(20.0, 900.0, 60)
    h = frf_direct(model, theta, omega)
    for j, p in enumerate(("a", "b", "c", "d")):
        raw = beam_raw(layout="fixed", sensor_mass=0.02)
        raw["geometry"]["measurement"] = {"layout": "fixed", "drive": p, "points": ["a"]}
        raw["terms"][-1]["points"] = ["a"]
        other = build(raw)
        ref = frf_direct(other, theta, omega)[0]
        assert_allclose(h[j], ref, rtol=0, atol=RECIPROCITY_RTOL * np.abs(ref).max())


def test_roving_accelerometer_frf_sees_the_mass_where_it_measures() -> None:
    model = build(beam_raw(layout="roving_accelerometer", sensor_mass=0.3))
    assert model.measurement_points == ("sensor@a", "sensor@b", "sensor@c", "sensor@d")
    theta = draw_specimen(model, np.random.default_rng(5))
    omega = 2 * np.pi * np.linspace(20.0, 900.0, 60)
    h = frf_direct(model, theta, omega)
    for j, p in enumerate(("a", "b", "c", "d")):
        raw = beam_raw(layout="fixed", sensor_mass=0.3)
        raw["geometry"]["measurement"] = {"layout": "fixed", "drive": "a", "points": [p]}
        single = build(raw)
        ref = frf_direct(single, theta, omega)[0]
        assert_allclose(h[j], ref, rtol=0, atol=RECIPROCITY_RTOL * np.abs(ref).max())
    # and the mass matters: without it the FRF at d differs by more than the tolerance
    bare = build(beam_raw(layout="roving_accelerometer"))
    names = bare.parameters.names
    h0 = frf(bare, theta[model.parameters.indices(names)], omega)
    assert np.abs(h0[3] - h[3]).max() > 1e-3 * np.abs(h[3]).max()


def test_point_mass_at_the_free_end_lowers_each_mode_by_the_rayleigh_quotient() -> None:
    """First order: d f / f = -m phi(end)^2 / (2 rho_A L) with phi normalised to int phi^2 = L (phi(end) = 2).

    The second-order term is large for a point mass (every mode has phi(end) = 2: the sum over the other modes
    converges slowly): 2 % of the first at mode 6 for 1e-3 of the beam's mass; 1e-5 of it leaves < 1e-3.
    """
    m_acc = 2e-4
    raw = beam_raw(sensor_mass=m_acc)
    model = build(raw)
    theta = model.parameters.nominal
    f = natural_frequencies(model, theta)[2:8]
    f0 = f0_of(build(beam_raw()))  # the same mesh without the mass: the FE error (~5e-5) is above the effect
    expected = -m_acc * 4.0 / (2 * 20.0 * 1.0)
    assert_allclose((f / f0 - 1) / expected, 1.0, atol=1e-3)


def test_outputs_and_the_drive_follow_the_layout() -> None:
    model = build(beam_raw(sensor_mass=0.01))
    assert [c.label for c in model.outputs] == ["a.z", "b.z", "c.z", "d.z"]
    assert model.measurement_points == ("a",)
    assert_allclose(model.drive.point, [0.0, 0.0, 0.0])
    assert_allclose(model.drive.direction, [0.0, 0.0, 1.0])


def test_piecewise_sections_equal_the_uniform_beam_when_they_share_values() -> None:
    uniform = build(beam_raw())
    raw = beam_raw()
    g = raw["geometry"]
    del g["bending_stiffness"], g["mass_per_length"]
    g["sections"] = [
        {"to": 0.4, "bending_stiffness": "EI", "mass_per_length": "rho_A"},
        {"to": 1.0, "bending_stiffness": "EI_2", "mass_per_length": "rho_A_2"},
    ]
    raw["parameters"]["EI_2"] = _param(4000.0, "N m^2")
    raw["parameters"]["rho_A_2"] = _param(20.0, "kg/m")
    pieces = build(raw)
    assert_allclose(
        natural_frequencies(pieces, pieces.parameters.nominal)[2:8],
        natural_frequencies(uniform, uniform.parameters.nominal)[2:8],
        rtol=FE_FREQUENCY_RTOL,  # the section end at 0.4 m adds a node: another mesh, the same beam
    )
    raw["parameters"]["EI_2"] = _param(8000.0, "N m^2")  # a stiffer half raises every mode
    stiffer = build(raw)
    assert np.all(natural_frequencies(stiffer, stiffer.parameters.nominal)[2:8] > 1.05 * f0_of(uniform))


def f0_of(model: PelvisModel) -> np.ndarray:
    return natural_frequencies(model, model.parameters.nominal)[2:8]


# --------------------------------------------------------------------------- bad input


def _set(path: str, value: Any) -> dict[str, Any]:
    raw = copy.deepcopy(beam_raw())
    *parents, key = path.split(".")
    t = raw
    for p in parents:
        t = t[p]
    if value is _DELETE:
        del t[key]
    else:
        t[key] = value
    return raw


_DELETE = object()


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("geometry.length", -1.0, r"^geometry\.length: must be positive"),
        ("geometry.elements", 0, r"^geometry\.elements: expected an integer"),
        ("geometry.direction", "x", r"^geometry\.direction: the bending direction"),
        ("geometry.bending_stiffness", _DELETE, r"^geometry\.bending_stiffness: missing"),
        ("geometry.points.b", 1.5, r"^geometry\.points\.b: 1\.5 m is off the beam"),
        ("geometry.ends.left", {"support": "glued"}, r"^geometry\.ends\.left\.support: 'glued' must be one of"),
        ("geometry.ends.left", {"support": "elastic"}, r"^geometry\.ends\.left: an elastic end names"),
        ("geometry.measurement.layout", "random", r"^geometry\.measurement\.layout: 'random' must be one of"),
        ("geometry.measurement.sensor", "z9", r"^geometry\.measurement\.sensor: unknown point 'z9'"),
        ("geometry.measurement.points", ["a", "a"], r"^geometry\.measurement\.points\[1\]: 'a' is listed twice"),
        ("geometry.shear_stiffness", "EI", r"^geometry\.rotary_inertia: a shear-deformable"),
        ("parameters.EI.unit", "N/m", r"^parameters\.EI\.unit: the beam uses EI as a bending stiffness"),
        ("parameters.rho_A", _DELETE, r"^parameters\.rho_A: missing \(the beam geometry uses it"),
        ("geometry.colour", "red", r"^geometry\.colour: unknown key"),
    ],
)
def test_bad_geometry_gives_one_line_naming_the_field(path: str, value: Any, message: str) -> None:
    with pytest.raises(ModelError, match=message) as info:
        build(_set(path, value))
    assert "\n" not in str(info.value)


def test_roving_accelerometer_refuses_a_term_at_a_fixed_point() -> None:
    raw = beam_raw(layout="roving_accelerometer", sensor_mass=0.01)
    raw["terms"][-1]["points"] = ["b"]
    with pytest.raises(ModelError, match=r"^terms\[4\]\.points\[0\]: with layout 'roving_accelerometer'"):
        build(raw)


def test_a_roving_accelerometer_at_one_point_carries_its_mass_there() -> None:
    """One point: one copy of the beam, its measurement point ``sensor@b`` (the fixed layout's mass at b)."""
    raw = beam_raw(layout="roving_accelerometer", sensor_mass=0.3)
    raw["geometry"]["measurement"]["points"] = ["b"]
    model = build(raw)
    assert model.measurement_points == ("sensor@b",)
    ref = beam_raw(layout="fixed", sensor_mass=0.3)
    ref["geometry"]["measurement"] = {"layout": "fixed", "drive": "a", "points": ["b"]}
    single = build(ref)
    omega = 2 * np.pi * np.linspace(20.0, 900.0, 60)
    h, h_ref = frf_direct(model, model.parameters.nominal, omega), frf_direct(single, single.parameters.nominal, omega)
    assert_allclose(h, h_ref, rtol=0, atol=RECIPROCITY_RTOL * np.abs(h_ref).max())
