"""Model files: the default file, its provenance, and the validation of broken files."""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.errors import ModelError
from bayespelvis.model.geometry import mirror
from bayespelvis.model.paper import PAPER_PARAMETERS_20
from bayespelvis.model.spec import LineRule, default_line_rule, default_model_path, load_model, parse_model

ROOT = Path(__file__).parents[2]


@pytest.mark.parametrize("path", sorted((ROOT / "models").glob("*.toml")), ids=lambda p: p.name)
def test_every_model_file_is_shipped_with_the_package_and_loads(path):
    """``--model NAME`` works for every file of models/ after an install (bayespelvis/data must ship it)."""
    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.spec import builtin_model_path

    shipped = builtin_model_path(path.name)
    assert shipped.is_file(), f"{path.name} is not in bayespelvis/data (package data)"
    model = build_model(load_model(shipped))
    assert model.parameters.names == build_model(load_model(path)).parameters.names
    assert model.default_version in model.versions


def test_default_model_holds_the_shared_geometry_unchanged(geometry_json):
    spec = load_model()
    g = spec.geometry
    assert_allclose(g.cg_ilium, geometry_json["cg"]["ilium_L"], rtol=0, atol=0)
    assert_allclose(g.cg_sacrum, geometry_json["cg"]["sacrum"], rtol=0, atol=0)
    assert_allclose(g.gyration_ilium, geometry_json["radius_of_gyration"]["ilium"], rtol=0, atol=0)
    for name, pts in geometry_json["springs"].items():
        assert_allclose(g.springs[name][0], pts["ilium"], rtol=0, atol=0)
        assert_allclose(g.springs[name][1], pts["sacrum"], rtol=0, atol=0)
    for d, ref in zip(g.dashpots_sacroiliac, geometry_json["dashpots"]["sacroiliac_L"], strict=True):
        assert_allclose(d.point, ref["point"], rtol=0, atol=0)
        assert_allclose(d.direction, np.array(ref["direction"]) / np.linalg.norm(ref["direction"]), rtol=1e-15)
    assert_allclose(g.measurement_ilium, geometry_json["measurement_points"]["ilium_L"], rtol=0, atol=0)
    assert_allclose(g.drive_point, geometry_json["drive"]["point"], rtol=0, atol=0)
    assert spec.reproduction["max_rel_freq_err_per_case"] == tuple(
        geometry_json["reproduction"]["max_rel_freq_err_per_case"]
    )


def test_default_parameters_are_table_1(paper_tables):
    spec = load_model()
    t1 = paper_tables["table1_parameters"]
    assert tuple(p.name for p in spec.parameters) == PAPER_PARAMETERS_20
    expect = {
        "m_ili": t1["m_ili_kg"],
        "m_sac": t1["m_sac_kg"],
        "k_il": t1["k_il_N_per_m"],
        "k_as": t1["k_as_N_per_m"],
        "k_ss": t1["k_ss_N_per_m"],
        "k_st": t1["k_st_N_per_m"],
        "k_ps": t1["k_ps_N_per_m"],
        "k_ph": t1["k_ph_N_per_m"],
        "k_pv": t1["k_pv_N_per_m"],
        "c_s": t1["c_s_N_s_per_m"],
        "c_p": t1["c_p_N_s_per_m"],
    }
    for p in spec.parameters:
        base = p.name.removesuffix("_L").removesuffix("_R")
        if base in expect:
            assert p.value == expect[base], p.name
        else:
            assert p.value == 0.0
        assert p.prior is not None


def test_the_line_rule_of_each_family_and_of_a_file():
    """``[model] lines``: the pelvis's default is the updating grid, another family's its band up to f_max_hz."""
    pelvis = load_model(default_model_path())
    assert pelvis.lines == LineRule(updating=True)
    beam = load_model("beam-freefree.toml")
    assert beam.lines == LineRule(updating=False, band=(20.0, 1000.0), max_lines=1000)
    assert default_line_rule("beam", 800.0) == LineRule(updating=False, band=(0.0, 800.0), max_lines=1000)
    raw = _set(_raw(), "model.lines", {"band": [5.0, 400.0], "max_lines": 200})
    assert parse_model(raw).lines == LineRule(updating=False, band=(5.0, 400.0), max_lines=200)
    assert parse_model(_set(_raw(), "model.lines", "updating")).lines.updating


def test_the_noise_kind_of_a_file_and_its_default():
    """``[model] noise_kind``: Eq. 8's receptance unless the file says otherwise; the model layer's list is the
    FRF layer's kinds."""
    from bayespelvis.frf.data import KIND_POWER
    from bayespelvis.model.spec import NOISE_KINDS

    assert load_model(default_model_path()).noise_kind == "receptance"
    assert load_model("beam-freefree.toml").noise_kind == "accelerance"
    assert parse_model(_set(_raw(), "model.noise_kind", "mobility")).noise_kind == "mobility"
    assert set(NOISE_KINDS) == set(KIND_POWER)


def test_the_cost_weights_of_a_file_and_their_default():
    """``[model] cost_weights``: the paper's Eq. 6 (1, 10) for the pelvis, with or without the key; another
    family's default is least squares (1, 1)."""
    from bayespelvis.model.spec import default_cost_weights
    from bayespelvis.update.cost import PAPER_WEIGHTS

    assert load_model(default_model_path()).cost_weights == PAPER_WEIGHTS
    assert load_model("pelvis-sensors.toml").cost_weights == PAPER_WEIGHTS  # extends pelvis.toml
    assert load_model("beam-freefree.toml").cost_weights == (1.0, 1.0)
    raw = _raw()
    raw["model"].pop("cost_weights")
    assert parse_model(raw).cost_weights == PAPER_WEIGHTS == default_cost_weights("pelvis")  # an old pelvis file
    assert parse_model(_set(_raw(), "model.cost_weights", [1.0, 1.0])).cost_weights == (1.0, 1.0)
    assert default_cost_weights("beam") == (1.0, 1.0)


def test_mirror_flips_x_only():
    assert_allclose(mirror([1.0, 2.0, 3.0]), [-1.0, 2.0, 3.0])


def test_json_model_file_loads_like_toml(tmp_path):
    raw = tomllib.loads(default_model_path().read_text())
    path = tmp_path / "m.json"
    path.write_text(json.dumps(raw))
    a, b = load_model(path), load_model()
    assert [p.value for p in a.parameters] == [p.value for p in b.parameters]
    assert_allclose(a.geometry.drive_direction, b.geometry.drive_direction, rtol=0, atol=0)


def _raw() -> dict[str, Any]:
    return tomllib.loads(default_model_path().read_text())


def _set(raw: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    out = copy.deepcopy(raw)
    keys = path.split(".")
    node = out
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    last = keys[-1]
    if value is _DELETE:
        del node[int(last) if isinstance(node, list) else last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return out


_DELETE = object()

BROKEN = [
    ("model.f_max_hz", -550.0, r"model\.f_max_hz: must be positive, got -550"),
    ("model.f_max_hz", "550", r"model\.f_max_hz: expected a number, got '550'"),
    ("model.grounding_factor", 0.5, r"model\.grounding_factor: must be >= 1"),
    ("model.grounding_factor", 1.0, r"model\.grounding_factor: must be > 1 .*rigid-body modes are at 0 Hz"),
    ("model.f_max_hz", 1e-9, r"model\.f_max_hz: 1e-09 Hz is outside \[1, 51200\] Hz"),
    ("model.f_max_hz", 1e12, r"model\.f_max_hz: 1e\+12 Hz is outside \[1, 51200\] Hz"),
    (
        "parameters.m_sac.prior",
        {"distribution": "normal", "mean": -0.5, "sd": 0.1},
        r"parameters\.m_sac\.prior: a normal prior of mean -0\.5 and sd 0\.1 holds 2\.9e-07 of its mass above",
    ),
    ("parameters.m_sac.fixed", True, r"versions\.A\.free\[2\]: 'm_sac' is declared fixed = true"),
    ("geometry.units", "mm", r"geometry\.units: must be 'm' \(SI\), got 'mm'"),
    ("geometry.cg.sacrum", [0.0, 1.0], r"geometry\.cg\.sacrum: expected 3 numbers \[x, y, z\], got \[0\.0, 1\.0\]"),
    ("geometry.cg.ilium_L", _DELETE, r"geometry\.cg\.ilium_L: missing"),
    (
        "geometry.radius_of_gyration.sacrum",
        [0.02, -0.03, 0.02],
        r"geometry\.radius_of_gyration\.sacrum: radii must be positive",
    ),
    (
        "geometry.springs.iliolumbar.sacrum",
        [0.060142427223633416, -0.06013590241602921, 0.12698594016250372],
        r"geometry\.springs\.iliolumbar: end points .* coincide, the spring has no direction",
    ),
    (
        "geometry.springs.sacrospinus",
        {"ilium": [0, 0, 0], "sacrum": [1, 1, 1]},
        r"geometry\.springs\.sacrospinus: unknown ligament",
    ),
    ("geometry.springs.sacrotuberous", _DELETE, r"geometry\.springs\.sacrotuberous: missing"),
    (
        "geometry.dashpots.sacroiliac_L.1.direction",
        [0.0, 0.0, 0.0],
        r"geometry\.dashpots\.sacroiliac_L\[1\]\.direction: direction \[0\.0, 0\.0, 0\.0\] has zero length",
    ),
    (
        "geometry.dashpots.symphysis.0.direction",
        [1.0, float("nan"), 0.0],
        r"geometry\.dashpots\.symphysis\[0\]\.direction\[1\]: must be finite",
    ),
    (
        "geometry.measurement_points.sacrum",
        [[0, 0, 0], [0, 0, 0], [1, 1, 1]],
        r"geometry\.measurement_points\.sacrum\[1\]: coincides with geometry\.measurement_points\.sacrum\[0\]",
    ),
    ("geometry.drive.direction", "x", r"geometry\.drive\.direction: expected 3 numbers"),
    ("parameters.m_sac.value", 0.0, r"parameters\.m_sac\.value: a mass must be positive, got 0\.0"),
    ("parameters.k_ph.value", -1e5, r"parameters\.k_ph\.value: a stiffness must be positive"),
    ("parameters.c_p.value", -0.8, r"parameters\.c_p\.value: a damping must be positive"),
    ("parameters.k_il_L.unit", "kN/m", r"parameters\.k_il_L\.unit: 'kN/m' is not an SI unit the model knows"),
    ("parameters.k_il_L.unit", "kg", r"parameters\.k_il_L\.unit: the pelvis uses k_il_L as a stiffness, got unit 'kg'"),
    ("parameters.f_k.value", -1.0, r"parameters\.f_k\.value: a factor must be >= 0, got -1\.0"),
    ("parameters.c_s_R", _DELETE, r"parameters\.c_s_R: missing \(the pelvis geometry uses it\)"),
    ("parameters.k_xx", {"value": 1.0, "unit": "N/m"}, r"parameters\.k_xx: declared but used by no term"),
    ("parameters.k_xx", {"value": 1.0, "unit": "N/m", "colour": 1}, r"parameters\.k_xx\.colour: unknown key"),
    ("parameters.k-xx", {"value": 1.0, "unit": "N/m"}, r"parameters\.k-xx: a parameter name must be an identifier"),
    (
        "parameters.k_ph.prior",
        {"distribution": "uniform", "lower": 1.0, "upper": 2.0},
        r"parameters\.k_ph\.value: the nominal 100000 lies outside its prior's support \[1, 2\]",
    ),
    ("parameters.m_sac.fixed", "yes", r"parameters\.m_sac\.fixed: expected true or false, got 'yes'"),
    ("terms.2.law", "frequency_stifness", r"terms\[2\]\.law: unknown law 'frequency_stifness', expected one of"),
    ("terms.2.parameter", "f_q", r"terms\[2\]\.parameter: 'f_q' is not a declared parameter"),
    ("terms.2.parameter", "k_ph", r"terms\[2\]\.parameter: parameter 'k_ph' is a stiffness \(N/m\); law"),
    ("terms.2.points", ["a"], r"terms\[2\]\.points: not a key of law 'frequency_stiffness'"),
    ("terms", {"law": "inertia"}, r"terms: expected a list of \[\[terms\]\] tables"),
    ("versions.A.free.3", "k_zz", r"versions\.A\.free\[3\]: 'k_zz' is not a declared parameter"),
    ("versions.A.free.3", "m_ili_L", r"versions\.A\.free\[3\]: 'm_ili_L' is listed twice"),
    ("versions.B.free", "everything", r"versions\.B\.free: expected a list of parameter names or \"all\""),
    ("model.default_version", "C", r"model\.default_version: 'C' is not one of the versions \['A', 'B'\]"),
    ("model.family", "plate", r"model\.family: unknown structure family 'plate'"),
    (
        "parameters.m_ili_L.prior",
        {"distribution": "beta", "a": 1},
        r"parameters\.m_ili_L\.prior\.distribution: 'beta' must be one of",
    ),
    (
        "parameters.m_ili_L.prior",
        {"distribution": "uniform", "lower": 0.8, "upper": 0.4},
        r"parameters\.m_ili_L\.prior: lower 0\.8 must be below upper 0\.4",
    ),
    (
        "parameters.m_ili_L.prior",
        {"distribution": "uniform", "lower": -0.1, "upper": 0.8},
        r"parameters\.m_ili_L\.prior\.lower: a mass must stay >= 0, got -0\.1",
    ),
    (
        "parameters.k_pv.prior",
        {"distribution": "halfnormal", "scale": -1e3},
        r"parameters\.k_pv\.prior\.scale: must be positive",
    ),
    ("parameters.k_pv.prior", {"distribution": "lognormal", "median": 5e3}, r"parameters\.k_pv\.prior\.sigma: missing"),
    ("extra_section", {"a": 1}, r"extra_section: unknown section"),
    ("model.lines", "all", r"model\.lines: expected \"updating\" or a table \{band, max_lines\}, got 'all'"),
    ("model.lines", 56, r"model\.lines: expected \"updating\" or a table"),
    ("model.lines", {"max_lines": 100}, r"model\.lines\.band: missing"),
    ("model.lines", {"band": [20.0, 10.0]}, r"model\.lines\.band: must be 0 <= F_MIN < F_MAX, got \[20\.0, 10\.0\]"),
    ("model.lines", {"band": [-1.0, 10.0]}, r"model\.lines\.band: must be 0 <= F_MIN < F_MAX"),
    ("model.lines", {"band": [0.0]}, r"model\.lines\.band: expected \[F_MIN, F_MAX\] in Hz, got \[0\.0\]"),
    ("model.lines", {"band": [0.0, "9"]}, r"model\.lines\.band\[1\]: expected a number, got '9'"),
    (
        "model.lines",
        {"band": [0.0, 9.0], "max_lines": 5},
        r"model\.lines\.max_lines: expected an integer in \[10, 20000\], got 5",
    ),
    ("model.lines", {"band": [0.0, 9.0], "max_lines": 1e3}, r"model\.lines\.max_lines: expected an integer"),
    (
        "model.lines",
        {"band": [0.0, 9.0], "stride": 2},
        r"model\.lines\.stride: unknown key, expected one of \['band', 'max_lines'\]",
    ),
    (
        "model.noise_kind",
        "displacement",
        r"model\.noise_kind: expected one of \['receptance', 'mobility', 'accelerance'\], got 'displacement'",
    ),
    ("model.noise_kind", 2, r"model\.noise_kind: expected one of .*, got 2"),
    ("model.cost_weights", [1.0], r"model\.cost_weights: expected \[A, B\] \(the real and imaginary parts' weights\)"),
    ("model.cost_weights", [1.0, "x"], r"model\.cost_weights\[1\]: expected a number, got 'x'"),
    (
        "model.cost_weights",
        [-1.0, 1.0],
        r"model\.cost_weights: must be finite, >= 0 and not both 0, got \[-1\.0, 1\.0\]",
    ),
    ("model.cost_weights", [0.0, 0.0], r"model\.cost_weights: must be finite, >= 0 and not both 0"),
]


@pytest.mark.parametrize(("path", "value", "message"), BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_model_file_names_the_first_bad_field(tmp_path, path, value, message):
    raw = _set(_raw(), path, value)
    with pytest.raises(ModelError, match=message):
        parse_model(raw)
    # and through a file: the message is prefixed by the file name, one line
    f = tmp_path / "broken.json"
    f.write_text(json.dumps(raw))
    with pytest.raises(ModelError, match=r"^broken\.json: " + message) as info:
        load_model(f)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("content", "suffix", "message"),
    [
        ("[model\nname=", ".toml", r"is not valid TOML"),
        ("{", ".json", r"is not valid JSON"),
        ("", ".yaml", r"extension '\.yaml' must be \.toml or \.json"),
    ],
)
def test_unparseable_model_file(tmp_path, content, suffix, message):
    f = tmp_path / f"m{suffix}"
    f.write_text(content)
    with pytest.raises(ModelError, match=message):
        load_model(f)


def test_a_file_that_extends_itself_is_named(tmp_path):
    f = tmp_path / "self.toml"
    f.write_text('[model]\nextends = "self.toml"\n')
    with pytest.raises(ModelError, match=r"^self\.toml: model\.extends: 'self\.toml' is the file itself$"):
        load_model(f)


def test_missing_model_file():
    with pytest.raises(ModelError, match=r"model file '/no/such\.toml' does not exist"):
        load_model("/no/such.toml")


def _extended(tmp_path: Path, text: str) -> Path:
    f = tmp_path / "extended.toml"
    f.write_text('[model]\nextends = "pelvis.toml"\nf_max_hz = 550.0\n' + text)
    return f


ASSEMBLY_ERRORS = [
    (
        '[parameters.m_s]\nvalue = 0.004\nunit = "kg"\n[[terms]]\nlaw = "point_mass"\nparameter = "m_s"\n'
        'points = ["sacrum.p7"]\n',
        r"terms\[5\]\.points\[0\]: unknown point 'sacrum\.p7'",
    ),
    (
        '[parameters.k_g]\nvalue = 1e3\nunit = "N/m"\n[[terms]]\nlaw = "grounded_spring"\nparameter = "k_g"\n'
        'point = "sacrum.p1"\ndirection = [0, 0, 0]\n',
        r"terms\[5\]\.direction: direction \[0, 0, 0\] has zero length",
    ),
    (
        '[parameters.gain]\nvalue = 1.0\nunit = "1"\n[[output_laws]]\nlaw = "channel_gain"\nparameter = "gain"\n'
        'channels = ["sacrum.p1.x", "sacrum.p9.x"]\n',
        r"output_laws\[0\]\.channels\[1\]: no output is labelled 'sacrum\.p9\.x'",
    ),
    (
        '[parameters.tau]\nvalue = 0.0\nunit = "s"\n[[output_laws]]\nlaw = "time_delay"\nparameter = "tau_x"\n',
        r"output_laws\[0\]\.parameter: 'tau_x' is not a declared parameter",
    ),
]


@pytest.mark.parametrize(("text", "message"), ASSEMBLY_ERRORS)
def test_bad_terms_and_output_laws_name_the_field(tmp_path, text, message):
    from bayespelvis.model.assembly import build_model

    with pytest.raises(ModelError, match=r"^extended\.toml: " + message) as info:
        build_model(load_model(_extended(tmp_path, text)))
    assert "\n" not in str(info.value)


def test_a_model_without_inertia_is_refused():
    from bayespelvis.model.assembly import build_model

    raw = _set(_raw(), "terms.0", _DELETE)
    with pytest.raises(ModelError, match=r"terms: the model has no inertia term"):
        build_model(parse_model(raw))


def test_a_parameter_an_extending_file_fixes_leaves_the_inherited_versions(tmp_path):
    f = _extended(tmp_path, '[parameters.k_ph]\nvalue = 1e5\nunit = "N/m"\nfixed = true\n')
    spec = load_model(f)
    assert "k_ph" not in spec.version("A").free and len(spec.version("A").free) == 17
    assert spec.version("B").free == tuple(n for n in PAPER_PARAMETERS_20 if n != "k_ph")
    own = _extended(
        tmp_path, '[parameters.k_ph]\nvalue = 1e5\nunit = "N/m"\nfixed = true\n[versions.C]\nfree = ["k_ph"]\n'
    )
    with pytest.raises(ModelError, match=r"versions\.C\.free\[0\]: 'k_ph' is declared fixed = true"):
        load_model(own)
    child = tmp_path / "all-fixed.toml"
    fixed = "".join(
        f'[parameters.{n}]\nvalue = {v}\nunit = "{u}"\nfixed = true\n'
        for n, v, u in (("EI", 4187.0, "N m^2"), ("rho_A", 20.0, "kg/m"), ("eta", 0.0006, "1"))
    )
    child.write_text('[model]\nextends = "beam-freefree.toml"\n' + fixed)
    with pytest.raises(ModelError, match=r"^all-fixed\.toml: versions\.EB: every parameter it frees is marked fixed"):
        load_model(child)


def test_an_extending_file_adds_its_parameters_to_every_version(tmp_path):
    f = _extended(
        tmp_path,
        '[parameters.tau]\nvalue = 0.0\nunit = "s"\nprior = {distribution = "uniform", lower = 0.0, upper = 1e-3}\n'
        '[[output_laws]]\nlaw = "time_delay"\nparameter = "tau"\n',
    )
    spec = load_model(f)
    assert spec.version("A").free[-1] == "tau" and len(spec.version("A").free) == 19
    assert spec.version("B").free == (*PAPER_PARAMETERS_20, "tau")
    assert [t.law for t in spec.terms] == ["inertia", "elastic", "frequency_stiffness", "viscous", "hysteretic"]
