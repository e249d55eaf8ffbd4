"""Model files: load and validate a pelvis model description (TOML or JSON).

A model file holds the geometry (centres of gravity, radii of gyration, spring
end points, dashpot points and directions, measurement and drive points; left
side only, the right ilium being the mirror image ``x -> -x``), the physical
parameters with units and priors (Table 1 of the paper, plus ``f_k``, ``f_c``),
and the model constants (``f_max_hz`` of Eqs. 2-3, the grounding of Section
4.1). :func:`load_model` checks every field and raises :class:`ModelError`
naming the first bad field by its dotted path in the file.

The default model, ``models/pelvis.toml``, is the reconstructed geometry of
``shared/models/pelvis-geometry.json`` (see ``models/README.md``).
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bayespelvis.errors import ModelError
from bayespelvis.model.parameters import KIND_UNITS, PAPER_PARAMETERS_20

__all__ = [
    "LIGAMENTS",
    "PRIOR_DISTRIBUTIONS",
    "SYMPHYSIS_LIGAMENTS",
    "Dashpot",
    "Geometry",
    "ModelSpec",
    "ParameterSpec",
    "Prior",
    "default_model_path",
    "load_model",
    "parse_model",
]

#: Springs 1-5 of Fig. 3 (left ilium to sacrum, mirrored on the right), with the
#: short name used in the parameter names (``k_il_L`` ...).
LIGAMENTS: dict[str, str] = {
    "iliolumbar": "il",
    "anterior_sacroiliac": "as",
    "sacrospinous": "ss",
    "sacrotuberous": "st",
    "posterior_sacroiliac": "ps",
}
#: Springs 6 and 7 of Fig. 3 (left ilium to right ilium).
SYMPHYSIS_LIGAMENTS: dict[str, str] = {
    "symphysis_horizontal": "ph",
    "symphysis_vertical": "pv",
}
#: Prior families a model file may declare, with their required keys.
PRIOR_DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("lower", "upper"),
    "lognormal": ("median", "sigma"),
    "normal": ("mean", "sd"),
}

_TOP_LEVEL = ("model", "geometry", "parameters", "reproduction")
_EXPECTED_KIND = {
    **{n: "mass" for n in ("m_ili_L", "m_ili_R", "m_sac")},
    **{n: "stiffness" for n in PAPER_PARAMETERS_20 if n.startswith("k_")},
    **{n: "damping" for n in ("c_s_L", "c_s_R", "c_p")},
    "f_k": "factor",
    "f_c": "factor",
}


@dataclass(frozen=True)
class Prior:
    """Prior of one parameter, as declared in the model file.

    Parameters
    ----------
    distribution : {"uniform", "lognormal", "normal"}
        Family.
    params : dict of str to float
        ``lower, upper`` (uniform), ``median, sigma`` (lognormal, sigma of the
        natural log), or ``mean, sd`` (normal); SI units of the parameter.
    """

    distribution: str
    params: dict[str, float]


@dataclass(frozen=True)
class ParameterSpec:
    """One physical parameter of the model file: value (SI), unit, kind, prior."""

    name: str
    value: float
    unit: str
    kind: str
    prior: Prior | None


@dataclass(frozen=True)
class Dashpot:
    """A joint dashpot: point (m) and unit direction on the joint."""

    point: NDArray[np.float64]
    direction: NDArray[np.float64]


@dataclass(frozen=True)
class Geometry:
    """Geometry of the 3-body pelvis, left side (the right is its mirror image), metres.

    Attributes
    ----------
    cg_ilium, cg_sacrum : (3,) ndarray, m
        Centres of gravity of the left ilium and of the sacrum.
    gyration_ilium, gyration_sacrum : (3,) ndarray, m
        Radii of gyration about x, y, z through the centre of gravity.
    springs : dict of str to ((3,), (3,)) ndarrays, m
        Ligament name (:data:`LIGAMENTS`) -> (point on the ilium, point on the sacrum).
    symphysis_springs : dict of str to ((3,), (3,)) ndarrays, m
        Name (:data:`SYMPHYSIS_LIGAMENTS`) -> (point on the left ilium, point on the right ilium).
    dashpots_sacroiliac : tuple of Dashpot
        Dashpots of the left sacroiliac joint (mirrored for the right).
    dashpots_symphysis : tuple of Dashpot
        Dashpots of the symphysis (left ilium to right ilium).
    measurement_ilium, measurement_sacrum : (n_points, 3) ndarray, m
        Measurement points on the left ilium (mirrored for the right) and on the sacrum.
    drive_point : (3,) ndarray, m
        Excitation point on the left ilium.
    drive_direction : (3,) ndarray
        Unit direction of the excitation force.
    """

    cg_ilium: NDArray[np.float64]
    cg_sacrum: NDArray[np.float64]
    gyration_ilium: NDArray[np.float64]
    gyration_sacrum: NDArray[np.float64]
    springs: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]
    symphysis_springs: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]
    dashpots_sacroiliac: tuple[Dashpot, ...]
    dashpots_symphysis: tuple[Dashpot, ...]
    measurement_ilium: NDArray[np.float64]
    measurement_sacrum: NDArray[np.float64]
    drive_point: NDArray[np.float64]
    drive_direction: NDArray[np.float64]


@dataclass(frozen=True)
class ModelSpec:
    """A validated model file.

    Attributes
    ----------
    name, description, source : str
        Identification and provenance.
    f_max_hz : float, Hz
        Maximal frequency of the range of interest (``omega_max = 2 pi f_max_hz`` in Eqs. 2-3).
    grounding_factor : float
        Factor applied to the diagonal stiffness terms of the sacrum dofs (Section 4.1: 1.01).
    geometry : Geometry
    parameters : tuple of ParameterSpec
        In the order of :data:`~bayespelvis.model.parameters.PAPER_PARAMETERS_20`.
    path : str
        File the spec was read from ("" if parsed from a mapping).
    reproduction : dict of str to tuple of float
        Optional ``[reproduction]`` table: how well the geometry reproduces the
        paper's Tables 3-4 per case (``max_rel_freq_err_per_case``,
        ``max_abs_damping_err_pp_per_case``).
    """

    name: str
    description: str
    source: str
    f_max_hz: float
    grounding_factor: float
    geometry: Geometry
    parameters: tuple[ParameterSpec, ...]
    path: str = ""
    reproduction: dict[str, tuple[float, ...]] = field(default_factory=dict)

    def parameter(self, name: str) -> ParameterSpec:
        """The :class:`ParameterSpec` called ``name``."""
        for p in self.parameters:
            if p.name == name:
                return p
        raise ModelError(f"parameters.{name}: not in the model")


def default_model_path() -> Path:
    """Path of the embedded default model, ``bayespelvis/data/pelvis.toml``.

    The file is the same as ``models/pelvis.toml`` of the repository (a test
    checks that they are identical).
    """
    return Path(str(resources.files("bayespelvis").joinpath("data", "pelvis.toml")))


def load_model(path: str | Path | None = None) -> ModelSpec:
    """Read and validate a model file.

    Parameters
    ----------
    path : str or Path, optional
        A ``.toml`` or ``.json`` model file; default :func:`default_model_path`.

    Returns
    -------
    ModelSpec

    Raises
    ------
    ModelError
        If the file cannot be read or parsed, or a field is missing or invalid;
        the message names the file and the field's dotted path.
    """
    p = default_model_path() if path is None else Path(path)
    if not p.is_file():
        raise ModelError(f"model file {str(p)!r} does not exist or is not a file")
    suffix = p.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise ModelError(f"model file {str(p)!r}: extension {suffix!r} must be .toml or .json")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"model file {str(p)!r} cannot be read: {exc}") from None
    try:
        raw = tomllib.loads(text) if suffix == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        msg = str(exc).splitlines()[0]
        raise ModelError(f"model file {str(p)!r} is not valid {suffix[1:].upper()}: {msg}") from None
    try:
        return parse_model(raw, path=str(p))
    except ModelError as exc:
        raise ModelError(f"{p.name}: {exc}") from None


def parse_model(raw: Mapping[str, Any], path: str = "") -> ModelSpec:
    """Validate a model description already parsed into nested mappings.

    See :func:`load_model`; the error messages start with the dotted path of the bad field.
    """
    if not isinstance(raw, Mapping):
        raise ModelError(f"<top>: expected a table, got {type(raw).__name__}")
    for key in raw:
        if key not in _TOP_LEVEL:
            raise ModelError(f"{key}: unknown section, expected one of {list(_TOP_LEVEL)}")
    model = _table(raw, "model")
    f_max = _positive(_get(model, "f_max_hz", "model"), "model.f_max_hz")
    grounding = _number(_get(model, "grounding_factor", "model"), "model.grounding_factor")
    if not grounding >= 1.0:
        raise ModelError(f"model.grounding_factor: must be >= 1 (1.01 in the paper), got {grounding}")
    geometry = _parse_geometry(_table(raw, "geometry"))
    parameters = _parse_parameters(_table(raw, "parameters"))
    return ModelSpec(
        name=_string(model.get("name", "unnamed"), "model.name"),
        description=_string(model.get("description", ""), "model.description"),
        source=_string(model.get("source", ""), "model.source"),
        f_max_hz=f_max,
        grounding_factor=grounding,
        geometry=geometry,
        parameters=parameters,
        path=path,
        reproduction=_parse_reproduction(raw.get("reproduction", {})),
    )


def _parse_reproduction(value: Any) -> dict[str, tuple[float, ...]]:
    if not isinstance(value, Mapping):
        raise ModelError(f"reproduction: expected a table, got {type(value).__name__}")
    out = {}
    for key, seq in value.items():
        if not isinstance(seq, Sequence) or isinstance(seq, str):
            raise ModelError(f"reproduction.{key}: expected a list of numbers, got {seq!r}")
        out[key] = tuple(_number(x, f"reproduction.{key}[{i}]") for i, x in enumerate(seq))
    return out


# --------------------------------------------------------------------------- parsing helpers


def _get(table: Mapping[str, Any], key: str, path: str) -> Any:
    if key not in table:
        raise ModelError(f"{path}.{key}: missing")
    return table[key]


def _table(parent: Mapping[str, Any], key: str, path: str = "") -> Mapping[str, Any]:
    full = f"{path}.{key}" if path else key
    if key not in parent:
        raise ModelError(f"{full}: missing")
    value = parent[key]
    if not isinstance(value, Mapping):
        raise ModelError(f"{full}: expected a table, got {type(value).__name__}")
    return value


def _string(value: Any, path: str) -> str:
    if not isinstance(value, str):
        raise ModelError(f"{path}: expected a string, got {value!r}")
    return value


def _number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelError(f"{path}: expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ModelError(f"{path}: must be finite, got {value!r}")
    return x


def _positive(value: Any, path: str) -> float:
    x = _number(value, path)
    if not x > 0.0:
        raise ModelError(f"{path}: must be positive, got {value!r}")
    return x


def _vec3(value: Any, path: str) -> NDArray[np.float64]:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 3:
        raise ModelError(f"{path}: expected 3 numbers [x, y, z], got {value!r}")
    return np.array([_number(v, f"{path}[{i}]") for i, v in enumerate(value)])


def _direction(value: Any, path: str) -> NDArray[np.float64]:
    v = _vec3(value, path)
    norm = float(np.linalg.norm(v))
    if norm < 1e-12:
        raise ModelError(f"{path}: direction {value!r} has zero length and cannot be normalised")
    return v / norm


def _points(value: Any, path: str) -> NDArray[np.float64]:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) == 0:
        raise ModelError(f"{path}: expected a non-empty list of points [[x, y, z], ...], got {value!r}")
    pts = np.array([_vec3(v, f"{path}[{i}]") for i, v in enumerate(value)])
    for i in range(len(pts)):
        for j in range(i):
            if np.linalg.norm(pts[i] - pts[j]) < 1e-9:
                raise ModelError(f"{path}[{i}]: coincides with {path}[{j}]")
    return pts


def _spring_pair(
    table: Mapping[str, Any], name: str, keys: tuple[str, str], path: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    t = _table(table, name, path)
    a = _vec3(_get(t, keys[0], f"{path}.{name}"), f"{path}.{name}.{keys[0]}")
    b = _vec3(_get(t, keys[1], f"{path}.{name}"), f"{path}.{name}.{keys[1]}")
    if np.linalg.norm(a - b) < 1e-9:
        raise ModelError(
            f"{path}.{name}: end points {a.tolist()} and {b.tolist()} coincide, the spring has no direction"
        )
    return a, b


def _dashpots(value: Any, path: str) -> tuple[Dashpot, ...]:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) == 0:
        raise ModelError(f"{path}: expected a non-empty list of {{point, direction}} tables")
    out = []
    for i, d in enumerate(value):
        p = f"{path}[{i}]"
        if not isinstance(d, Mapping):
            raise ModelError(f"{p}: expected a table with point and direction, got {d!r}")
        out.append(
            Dashpot(_vec3(_get(d, "point", p), f"{p}.point"), _direction(_get(d, "direction", p), f"{p}.direction"))
        )
    return tuple(out)


def _parse_geometry(g: Mapping[str, Any]) -> Geometry:
    units = _string(_get(g, "units", "geometry"), "geometry.units")
    if units != "m":
        raise ModelError(f"geometry.units: must be 'm' (SI), got {units!r}")
    cg = _table(g, "cg", "geometry")
    rg = _table(g, "radius_of_gyration", "geometry")
    gyr_il = _vec3(_get(rg, "ilium", "geometry.radius_of_gyration"), "geometry.radius_of_gyration.ilium")
    gyr_sa = _vec3(_get(rg, "sacrum", "geometry.radius_of_gyration"), "geometry.radius_of_gyration.sacrum")
    for name, v in (("ilium", gyr_il), ("sacrum", gyr_sa)):
        if np.any(v <= 0):
            raise ModelError(f"geometry.radius_of_gyration.{name}: radii must be positive, got {v.tolist()}")
    springs_t = _table(g, "springs", "geometry")
    _exact_keys(springs_t, LIGAMENTS, "geometry.springs")
    springs = {n: _spring_pair(springs_t, n, ("ilium", "sacrum"), "geometry.springs") for n in LIGAMENTS}
    sym_t = _table(g, "symphysis_springs", "geometry")
    _exact_keys(sym_t, SYMPHYSIS_LIGAMENTS, "geometry.symphysis_springs")
    sym = {n: _spring_pair(sym_t, n, ("ilium_L", "ilium_R"), "geometry.symphysis_springs") for n in SYMPHYSIS_LIGAMENTS}
    dp = _table(g, "dashpots", "geometry")
    mp = _table(g, "measurement_points", "geometry")
    drive = _table(g, "drive", "geometry")
    return Geometry(
        cg_ilium=_vec3(_get(cg, "ilium_L", "geometry.cg"), "geometry.cg.ilium_L"),
        cg_sacrum=_vec3(_get(cg, "sacrum", "geometry.cg"), "geometry.cg.sacrum"),
        gyration_ilium=gyr_il,
        gyration_sacrum=gyr_sa,
        springs=springs,
        symphysis_springs=sym,
        dashpots_sacroiliac=_dashpots(_get(dp, "sacroiliac_L", "geometry.dashpots"), "geometry.dashpots.sacroiliac_L"),
        dashpots_symphysis=_dashpots(_get(dp, "symphysis", "geometry.dashpots"), "geometry.dashpots.symphysis"),
        measurement_ilium=_points(
            _get(mp, "ilium_L", "geometry.measurement_points"), "geometry.measurement_points.ilium_L"
        ),
        measurement_sacrum=_points(
            _get(mp, "sacrum", "geometry.measurement_points"), "geometry.measurement_points.sacrum"
        ),
        drive_point=_vec3(_get(drive, "point", "geometry.drive"), "geometry.drive.point"),
        drive_direction=_direction(_get(drive, "direction", "geometry.drive"), "geometry.drive.direction"),
    )


def _exact_keys(table: Mapping[str, Any], expected: Mapping[str, str], path: str) -> None:
    for key in table:
        if key not in expected:
            raise ModelError(f"{path}.{key}: unknown ligament, expected one of {list(expected)}")


def _parse_prior(value: Any, spec_value: float, kind: str, path: str) -> Prior:
    if not isinstance(value, Mapping):
        raise ModelError(f"{path}: expected a table like {{distribution = 'uniform', lower = ..., upper = ...}}")
    dist = _string(_get(value, "distribution", path), f"{path}.distribution")
    if dist not in PRIOR_DISTRIBUTIONS:
        raise ModelError(f"{path}.distribution: {dist!r} must be one of {list(PRIOR_DISTRIBUTIONS)}")
    keys = PRIOR_DISTRIBUTIONS[dist]
    for key in value:
        if key != "distribution" and key not in keys:
            raise ModelError(f"{path}.{key}: not a parameter of a {dist} prior (expected {list(keys)})")
    params = {k: _number(_get(value, k, path), f"{path}.{k}") for k in keys}
    if dist == "uniform":
        if not params["lower"] < params["upper"]:
            raise ModelError(f"{path}: lower {params['lower']} must be below upper {params['upper']}")
        if kind != "factor" and params["lower"] <= 0:
            raise ModelError(f"{path}.lower: a {kind} must stay positive, got {params['lower']}")
        if kind == "factor" and params["lower"] < 0:
            raise ModelError(f"{path}.lower: a frequency factor must be >= 0, got {params['lower']}")
    elif dist == "lognormal":
        _positive(params["median"], f"{path}.median")
        _positive(params["sigma"], f"{path}.sigma")
    else:
        _positive(params["sd"], f"{path}.sd")
        if kind != "factor":
            raise ModelError(f"{path}.distribution: a normal prior would allow a negative {kind}; use lognormal")
    return Prior(dist, params)


def _parse_parameters(t: Mapping[str, Any]) -> tuple[ParameterSpec, ...]:
    for key in t:
        if key not in _EXPECTED_KIND:
            raise ModelError(f"parameters.{key}: unknown parameter, expected one of {list(PAPER_PARAMETERS_20)}")
    out = []
    for name in PAPER_PARAMETERS_20:
        path = f"parameters.{name}"
        entry = _table(t, name, "parameters")
        kind = _EXPECTED_KIND[name]
        unit = _string(_get(entry, "unit", path), f"{path}.unit")
        if unit != KIND_UNITS[kind]:
            raise ModelError(f"{path}.unit: a {kind} is given in {KIND_UNITS[kind]!r}, got {unit!r}")
        value = _number(_get(entry, "value", path), f"{path}.value")
        if kind == "factor":
            if value < 0:
                raise ModelError(f"{path}.value: frequency factor must be >= 0, got {value}")
        elif not value > 0:
            raise ModelError(f"{path}.value: a {kind} must be positive, got {value}")
        prior = _parse_prior(entry["prior"], value, kind, f"{path}.prior") if "prior" in entry else None
        out.append(ParameterSpec(name=name, value=value, unit=unit, kind=kind, prior=prior))
    return tuple(out)
