"""Model files: read and validate a model description (TOML or JSON).

A model file declares the physics; no parameter name is known to the code
beyond what the file says:

``[model]``
    ``name``, ``description``, ``source``, ``family`` (the structure family
    that assembles ``M, K, C``, the outputs and the input from ``[geometry]``;
    :mod:`bayespelvis.model.families`), ``f_max_hz`` (``omega_max`` of the
    frequency laws), family constants (``grounding_factor`` of the pelvis),
    ``default_version``, ``lines`` (the lines of a recording that ``update`` and
    ``sample`` fit by default, :class:`LineRule`), ``noise_kind`` (the FRF kind
    in which the measurement noise has one amplitude ``g`` over the lines,
    :data:`NOISE_KINDS`; default ``"receptance"``, the paper's Eq. 8), ``cost_weights``
    (``[a, b]`` of the updating cost's real and imaginary parts, Eq. 6; default
    :func:`default_cost_weights`: the paper's ``[1, 10]`` for the pelvis family, else ``[1, 1]``,
    the Gaussian likelihood's), and optionally
    ``extends = "base.toml"``: the file adds to (and overrides) a base file, see
    :func:`load_model`.
``[parameters.NAME]``
    ``value`` (nominal, SI), ``unit`` (which fixes the kind, :data:`UNIT_KINDS`),
    ``prior`` (uniform, normal, lognormal, halfnormal; :data:`PRIOR_DISTRIBUTIONS`),
    ``fixed`` (never free unless a version names it), ``description``.
``[[terms]]``
    Terms of the dynamic stiffness from the registry of
    :mod:`bayespelvis.model.terms` (``law = "inertia"``, ``"point_mass"`` ...),
    each naming its own parameters.
``[[output_laws]]``
    Effects after ``H = T Z^-1 b`` (:mod:`bayespelvis.model.outputs`).
``[versions.NAME]``
    ``free = [names]`` or ``free = "all"`` (every parameter not marked fixed):
    the parameters a fit or a posterior varies; the others keep their nominal.

:func:`load_model` checks every field and raises :class:`ModelError` naming the
first bad field by its dotted path (``parameters.k_il_L.prior.lower``,
``terms[5].parameter``). References that need the assembled structure (point
names, channel labels) are checked by :func:`bayespelvis.model.assembly.build_model`,
with the same kind of path.
"""

from __future__ import annotations

import copy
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

__all__ = [
    "KIND_LOWER",
    "NOISE_KINDS",
    "POSITIVE_KINDS",
    "PRIOR_DISTRIBUTIONS",
    "UNIT_KINDS",
    "LawSpec",
    "LineRule",
    "ModelSpec",
    "ParameterSpec",
    "Prior",
    "VersionSpec",
    "builtin_model_path",
    "default_cost_weights",
    "default_line_rule",
    "default_model_path",
    "extended",
    "load_model",
    "parse_model",
]

#: SI unit of a parameter -> its kind. The kind fixes the physical support (:data:`KIND_LOWER`).
UNIT_KINDS: dict[str, str] = {
    "kg": "mass",
    "N/m": "stiffness",
    "N s/m": "damping",
    "1": "factor",
    "s": "time",
    "Hz": "frequency",
    # distributed properties of line structures (the beam family)
    "N m^2": "bending_stiffness",
    "kg/m": "mass_per_length",
    "N": "shear_stiffness",
    "kg m": "rotary_inertia",
    "N m/rad": "rotational_stiffness",
    "N s/m^2": "damping_per_length",
}
#: Lower end of the physical support of each kind, and whether it is open (value must exceed it).
KIND_LOWER: dict[str, tuple[float, bool]] = {
    "mass": (0.0, False),
    "stiffness": (0.0, False),
    "damping": (0.0, False),
    "factor": (0.0, False),
    "time": (0.0, False),
    "frequency": (0.0, True),
    "bending_stiffness": (0.0, False),
    "mass_per_length": (0.0, False),
    "shear_stiffness": (0.0, False),
    "rotary_inertia": (0.0, False),
    "rotational_stiffness": (0.0, False),
    "damping_per_length": (0.0, False),
}
#: Kinds whose nominal must be > 0 (physical scales; a specimen and the fits scale them by the nominal).
POSITIVE_KINDS = (
    "mass",
    "stiffness",
    "damping",
    "bending_stiffness",
    "mass_per_length",
    "shear_stiffness",
    "rotary_inertia",
    "rotational_stiffness",
    "damping_per_length",
)
#: Prior families a model file may declare, with their required keys.
PRIOR_DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("lower", "upper"),
    "lognormal": ("median", "sigma"),
    "normal": ("mean", "sd"),
    "halfnormal": ("scale",),
}

_TOP_LEVEL = ("model", "geometry", "parameters", "terms", "output_laws", "versions", "reproduction")
_MODEL_KEYS = (
    "name",
    "description",
    "source",
    "family",
    "f_max_hz",
    "grounding_factor",
    "default_version",
    "lines",
    "noise_kind",
    "cost_weights",
    "extends",
)
#: FRF kinds in which Eq. 8 noise may have a constant amplitude (``[model] noise_kind``; the keys of
#: :data:`bayespelvis.frf.data.KIND_POWER`, which the model layer cannot import).
NOISE_KINDS = ("receptance", "mobility", "accelerance")
#: ``[model] lines`` keys of a band rule.
_LINE_KEYS = ("band", "max_lines")
#: Most lines a band rule may ask for by default (a 28 x 20000-line Jacobian of 40 parameters is ~360 MB).
MAX_RULE_LINES = 20000
#: ``[model] f_max_hz`` range (Hz): the modal grid's 0.05 Hz lines from 0 to ``f_max_hz`` hold 21 to 1024001 lines
#: (51.2 kHz: an analyser's widest common band).
F_MAX_RANGE_HZ = (1.0, 51200.0)
#: Least share of a normal prior's mass inside its kind's support (below it the truncated prior is an exponential tail).
MIN_NORMAL_MASS = 1e-6
_PARAMETER_KEYS = ("value", "unit", "prior", "fixed", "description")
_MAX_EXTENDS = 8


@dataclass(frozen=True)
class Prior:
    """Prior of one parameter, as declared in the model file.

    Parameters
    ----------
    distribution : {"uniform", "lognormal", "normal", "halfnormal"}
        Family. ``normal`` is truncated to the physical support of the kind
        (e.g. a mass >= 0); ``halfnormal`` lives on ``[0, inf)``.
    params : dict of str to float
        ``lower, upper`` (uniform), ``median, sigma`` (lognormal, sigma of the
        natural log), ``mean, sd`` (normal), ``scale`` (halfnormal); SI units.
    """

    distribution: str
    params: dict[str, float]

    def support(self) -> tuple[float, float]:
        """``(lower, upper)`` of the prior before truncation to the kind's support."""
        p = self.params
        if self.distribution == "uniform":
            return p["lower"], p["upper"]
        if self.distribution in ("lognormal", "halfnormal"):
            return 0.0, math.inf
        return -math.inf, math.inf


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter of the model file: nominal value (SI), unit, kind, prior, fixed flag."""

    name: str
    value: float
    unit: str
    kind: str
    prior: Prior | None
    fixed: bool = False
    description: str = ""


@dataclass(frozen=True)
class LawSpec:
    """One ``[[terms]]`` or ``[[output_laws]]`` entry, validated against its law's keys.

    Attributes
    ----------
    law : str
        Registry name.
    table : dict
        The entry as written (``law`` included).
    path : str
        Where it sits in the file, e.g. ``"terms[5]"``, for error messages.
    """

    law: str
    table: dict[str, Any]
    path: str


@dataclass(frozen=True)
class VersionSpec:
    """A named set of free parameters (``[versions.NAME]``)."""

    name: str
    free: tuple[str, ...]


@dataclass(frozen=True)
class LineRule:
    """Which lines of a recording a fit takes by default (``[model] lines`` of the file).

    ``lines = "updating"``: the paper's updating grid (0-550 Hz every 10 Hz), the lines the ``--case`` runs
    simulate, taken from the recording. ``lines = {band = [F_MIN, F_MAX], max_lines = N}``: the recording's own
    lines in the band (Hz), every k-th with the smallest ``k`` that keeps at most ``N`` (default 1000). Without
    the key: the family's default (:func:`default_line_rule`).

    Attributes
    ----------
    updating : bool
        The updating-grid rule.
    band : (float, float) or None, Hz
    max_lines : int
    """

    updating: bool
    band: tuple[float, float] | None = None
    max_lines: int = 1000

    def __post_init__(self) -> None:
        if self.updating:
            return
        if self.band is None or len(self.band) != 2 or not 0.0 <= self.band[0] < self.band[1] < np.inf:
            raise ModelError(f"model.lines.band: must be [F_MIN, F_MAX] with 0 <= F_MIN < F_MAX, got {self.band!r}")
        if isinstance(self.max_lines, bool) or not isinstance(self.max_lines, int) or self.max_lines < 10:
            raise ModelError(f"model.lines.max_lines: expected an integer >= 10, got {self.max_lines!r}")

    def describe(self) -> str:
        """The rule in words, for outputs."""
        if self.updating or self.band is None:
            return "the updating grid's lines, 0-550 Hz every 10 Hz, as the --case runs use"
        return f"the model file's lines: {self.band[0]:g}-{self.band[1]:g} Hz, at most {self.max_lines}"


def _parse_noise_kind(value: Any) -> str:
    """``[model] noise_kind``: one of :data:`NOISE_KINDS`."""
    if not isinstance(value, str) or value not in NOISE_KINDS:
        raise ModelError(f"model.noise_kind: expected one of {list(NOISE_KINDS)}, got {value!r}")
    return value


def default_cost_weights(family: str) -> tuple[float, float]:
    """The default ``cost_weights`` of a family: the paper's Eq. 6 ``(1, 10)`` for the pelvis, else ``(1, 1)``."""
    return (1.0, 10.0) if family == "pelvis" else (1.0, 1.0)


def _parse_cost_weights(value: Any) -> tuple[float, float]:
    """``[model] cost_weights``: ``[a, b]``, finite, >= 0, not both 0."""
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
        raise ModelError(f"model.cost_weights: expected [A, B] (the real and imaginary parts' weights), got {value!r}")
    a, b = (_number(v, f"model.cost_weights[{i}]") for i, v in enumerate(value))
    if not (a >= 0 and b >= 0 and a + b > 0):
        raise ModelError(f"model.cost_weights: must be finite, >= 0 and not both 0, got {list(value)!r}")
    return (a, b)


def default_line_rule(family: str, f_max_hz: float) -> LineRule:
    """The default rule of a family: the paper's updating grid for the pelvis, else 0 to ``f_max_hz``, 1000 lines."""
    if family == "pelvis":
        return LineRule(updating=True)
    return LineRule(updating=False, band=(0.0, float(f_max_hz)), max_lines=1000)


def _parse_lines(value: Any, family: str, f_max_hz: float) -> LineRule:
    """``[model] lines``: ``"updating"`` or ``{band = [lo, hi], max_lines = N}``."""
    if value is None:
        return default_line_rule(family, f_max_hz)
    if isinstance(value, str):
        if value != "updating":
            raise ModelError(f'model.lines: expected "updating" or a table {{band, max_lines}}, got {value!r}')
        return LineRule(updating=True)
    if not isinstance(value, Mapping):
        raise ModelError(f'model.lines: expected "updating" or a table {{band, max_lines}}, got {value!r}')
    for key in value:
        if key not in _LINE_KEYS:
            raise ModelError(f"model.lines.{key}: unknown key, expected one of {list(_LINE_KEYS)}")
    band = _get(value, "band", "model.lines")
    if not isinstance(band, Sequence) or isinstance(band, str) or len(band) != 2:
        raise ModelError(f"model.lines.band: expected [F_MIN, F_MAX] in Hz, got {band!r}")
    lo, hi = (_number(b, f"model.lines.band[{i}]") for i, b in enumerate(band))
    if lo < 0 or not lo < hi:
        raise ModelError(f"model.lines.band: must be 0 <= F_MIN < F_MAX, got {band!r}")
    n = value.get("max_lines", 1000)
    if isinstance(n, bool) or not isinstance(n, int) or not 10 <= n <= MAX_RULE_LINES:
        raise ModelError(f"model.lines.max_lines: expected an integer in [10, {MAX_RULE_LINES}], got {n!r}")
    return LineRule(updating=False, band=(lo, hi), max_lines=n)


@dataclass(frozen=True)
class ModelSpec:
    """A validated model file.

    Attributes
    ----------
    name, description, source : str
        Identification and provenance.
    family : str
        Structure family (:mod:`bayespelvis.model.families`).
    f_max_hz : float, Hz
        ``omega_max = 2 pi f_max_hz`` of the frequency laws (Eqs. 2-3).
    grounding_factor : float
        A family constant (the pelvis: sacrum diagonal stiffness x 1.01, Section 4.1).
    geometry : object
        The family's parsed ``[geometry]``.
    parameters : tuple of ParameterSpec
        In the order of the file (a base file's first).
    terms, output_laws : tuple of LawSpec
    versions : tuple of VersionSpec
        In the order of the file.
    default_version : str
        The version commands use when none is given.
    lines : LineRule
        The lines of a recording that fits take by default.
    cost_weights : (float, float)
        ``(a, b)`` of Eq. 6, the updating cost's weights of the residuals' real and imaginary parts (default
        :func:`default_cost_weights`: ``(1, 10)`` for the pelvis, the paper's; else ``(1, 1)``, least squares
        that are the Gaussian likelihood's).
    noise_kind : str
        The FRF kind in which Eq. 8 noise has one amplitude ``g`` at every line (:data:`NOISE_KINDS`; the
        paper: ``"receptance"``). An impact test's noise is nearer constant in the kind the sensor measures
        (accelerance for an accelerometer): in receptance its amplitude is then ``g / omega^p``.
    path : str
        File the spec was read from ("" if parsed from a mapping).
    reproduction : dict of str to tuple of float
        Optional ``[reproduction]`` table (how well a geometry reproduces published tables).
    raw : dict
        The description as read (with its base merged in): what :func:`extended` adds to.
    """

    name: str
    description: str
    source: str
    family: str
    f_max_hz: float
    grounding_factor: float
    geometry: Any
    parameters: tuple[ParameterSpec, ...]
    terms: tuple[LawSpec, ...]
    output_laws: tuple[LawSpec, ...]
    versions: tuple[VersionSpec, ...]
    default_version: str
    lines: LineRule = field(default_factory=lambda: LineRule(updating=True))
    noise_kind: str = "receptance"
    cost_weights: tuple[float, float] = (1.0, 1.0)
    path: str = ""
    reproduction: dict[str, tuple[float, ...]] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def parameter(self, name: str) -> ParameterSpec:
        """The :class:`ParameterSpec` called ``name``."""
        for p in self.parameters:
            if p.name == name:
                return p
        raise ModelError(f"parameters.{name}: not in the model")

    def version(self, name: str) -> VersionSpec:
        """The :class:`VersionSpec` called ``name``."""
        for v in self.versions:
            if v.name == name:
                return v
        raise ModelError(f"version {name!r} is not in the model; its versions: {[v.name for v in self.versions]}")


def default_model_path() -> Path:
    """Path of the embedded default model, ``bayespelvis/data/pelvis.toml`` (= ``models/pelvis.toml``)."""
    return builtin_model_path("pelvis.toml")


def builtin_model_path(name: str) -> Path:
    """Path of a model file shipped with the package (``bayespelvis/data/NAME``)."""
    return Path(str(resources.files("bayespelvis").joinpath("data", name)))


def load_model(path: str | Path | None = None) -> ModelSpec:
    """Read and validate a model file.

    A file with ``[model] extends = "base.toml"`` is merged onto its base (a path
    relative to the file, else a model shipped with the package): ``[model]``
    keys and ``[parameters.NAME]`` entries override or add, ``[[terms]]`` and
    ``[[output_laws]]`` append, ``[versions.NAME]`` override; the base's versions
    that the file does not redefine gain every parameter the file adds that is
    not ``fixed`` (an added physical effect is free in every version) and lose
    every parameter the file marks ``fixed``; a version of the file itself that
    names a fixed parameter is refused.

    Parameters
    ----------
    path : str or Path, optional
        A ``.toml`` or ``.json`` model file; default :func:`default_model_path`. A bare
        file name that does not exist here names a model shipped with the package
        (``pelvis.toml``, ``pelvis-sensors.toml``, ``pelvis-delay.toml``).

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
    if not p.exists() and p.parent == Path() and builtin_model_path(p.name).is_file():
        p = builtin_model_path(p.name)  # a model shipped with the package, by name: --model pelvis-sensors.toml
    raw = _read_raw(p, depth=0)
    try:
        return parse_model(raw, path=str(p))
    except ModelError as exc:
        raise ModelError(f"{p.name}: {exc}") from None


def _read_file(p: Path) -> dict[str, Any]:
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
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, RecursionError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ModelError(f"model file {str(p)!r} is not valid {suffix[1:].upper()}: {msg}") from None
    if not isinstance(raw, dict):
        raise ModelError(f"{p.name}: <top>: expected a table, got {type(raw).__name__}")
    return raw


def _read_raw(p: Path, depth: int) -> dict[str, Any]:
    raw = _read_file(p)
    model = raw.get("model", {})
    base_name = model.get("extends") if isinstance(model, Mapping) else None
    if base_name is None:
        return raw
    if not isinstance(base_name, str) or not base_name:
        raise ModelError(f"{p.name}: model.extends: expected a file name, got {base_name!r}")
    if depth >= _MAX_EXTENDS:
        raise ModelError(f"{p.name}: model.extends: more than {_MAX_EXTENDS} levels (a cycle?)")
    base_path = p.parent / base_name
    if not base_path.is_file() and builtin_model_path(base_name).is_file():
        base_path = builtin_model_path(base_name)
    if not base_path.is_file():
        raise ModelError(f"{p.name}: model.extends: {base_name!r} is neither beside the file nor a built-in model")
    if base_path.resolve() == p.resolve():
        raise ModelError(f"{p.name}: model.extends: {base_name!r} is the file itself")
    base = _read_raw(base_path, depth + 1)
    try:
        return merge_raw(base, raw)
    except ModelError as exc:
        raise ModelError(f"{p.name}: {exc}") from None


def merge_raw(base: Mapping[str, Any], child: Mapping[str, Any]) -> dict[str, Any]:
    """The raw description of a file that extends ``base`` (see :func:`load_model`)."""
    out: dict[str, Any] = copy.deepcopy(dict(base))
    child = copy.deepcopy(dict(child))
    for key, value in child.items():
        if key in ("model", "parameters") and isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = {**out[key], **value}
        elif key in ("terms", "output_laws") and isinstance(value, list) and isinstance(out.get(key), list):
            out[key] = [*out[key], *value]
        elif key == "versions" and isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    if isinstance(out.get("model"), dict):
        out["model"].pop("extends", None)
    added = [
        n
        for n, e in (child.get("parameters") or {}).items()
        if n not in (base.get("parameters") or {}) and not (isinstance(e, Mapping) and e.get("fixed") is True)
    ]
    held = [n for n, e in (child.get("parameters") or {}).items() if isinstance(e, Mapping) and e.get("fixed") is True]
    own_versions = child.get("versions") or {}
    if (added or held) and isinstance(out.get("versions"), Mapping):
        versions = dict(out["versions"])
        for name, v in versions.items():
            if name in own_versions or not isinstance(v, Mapping) or not isinstance(v.get("free"), list):
                continue
            free = [*(n for n in v["free"] if n not in held), *added]
            if not free:
                raise ModelError(
                    f"versions.{name}: every parameter it frees is marked fixed = true here ({', '.join(held)}); "
                    f"redefine [versions.{name}]"
                )
            versions[name] = {**v, "free": free}
        out["versions"] = versions
    return out


def parse_model(raw: Mapping[str, Any], path: str = "") -> ModelSpec:
    """Validate a model description already parsed into nested mappings.

    See :func:`load_model`; the error messages start with the dotted path of the bad field.
    """
    from bayespelvis.model.families import get_family
    from bayespelvis.model.outputs import OUTPUT_LAWS
    from bayespelvis.model.terms import LAWS

    if not isinstance(raw, Mapping):
        raise ModelError(f"<top>: expected a table, got {type(raw).__name__}")
    for key in raw:
        if key not in _TOP_LEVEL:
            raise ModelError(f"{key}: unknown section, expected one of {list(_TOP_LEVEL)}")
    model = _table(raw, "model")
    for key in model:
        if key not in _MODEL_KEYS:
            raise ModelError(f"model.{key}: unknown key, expected one of {list(_MODEL_KEYS)}")
    family_name = _string(model.get("family", "pelvis"), "model.family")
    family = get_family(family_name, "model.family")
    f_max = _f_max(_get(model, "f_max_hz", "model"))
    grounding = _grounding(model.get("grounding_factor", 1.0), family)
    geometry = family.parse_geometry(_table(raw, "geometry"))
    parameters = _parse_parameters(_table(raw, "parameters"))
    declared = {p.name: p for p in parameters}
    family.check_parameters(declared, geometry)
    terms = _parse_laws(raw.get("terms", []), "terms", LAWS, declared)
    output_laws = _parse_laws(raw.get("output_laws", []), "output_laws", OUTPUT_LAWS, declared)
    _check_all_used(parameters, family.parameters(geometry), terms, output_laws)
    versions = _parse_versions(raw.get("versions"), parameters)
    default_version = _string(model.get("default_version", versions[-1].name), "model.default_version")
    if default_version not in {v.name for v in versions}:
        raise ModelError(
            f"model.default_version: {default_version!r} is not one of the versions {[v.name for v in versions]}"
        )
    return ModelSpec(
        name=_string(model.get("name", "unnamed"), "model.name"),
        description=_string(model.get("description", ""), "model.description"),
        source=_string(model.get("source", ""), "model.source"),
        family=family_name,
        f_max_hz=f_max,
        grounding_factor=grounding,
        geometry=geometry,
        parameters=parameters,
        terms=terms,
        output_laws=output_laws,
        versions=versions,
        default_version=default_version,
        lines=_parse_lines(model.get("lines"), family_name, f_max),
        noise_kind=_parse_noise_kind(model.get("noise_kind", "receptance")),
        cost_weights=_parse_cost_weights(model.get("cost_weights", default_cost_weights(family_name))),
        path=path,
        reproduction=_parse_reproduction(raw.get("reproduction", {})),
        raw=copy.deepcopy(dict(raw)),
    )


def _f_max(value: Any) -> float:
    f_max = _positive(value, "model.f_max_hz")
    lo, hi = F_MAX_RANGE_HZ
    if not lo <= f_max <= hi:
        raise ModelError(
            f"model.f_max_hz: {f_max:g} Hz is outside [{lo:g}, {hi:g}] Hz (omega_max of Eqs. 2-3 and the top of "
            f"the 0.05 Hz recording grid)"
        )
    return f_max


def _grounding(value: Any, family: Any) -> float:
    """``grounding_factor``: >= 1; > 1 for a family grounded by it (the pelvis: at 1 it is free, modes at 0 Hz)."""
    grounding = _number(value, "model.grounding_factor")
    if not grounding >= 1.0:
        raise ModelError(f"model.grounding_factor: must be >= 1 (1.01 in the paper), got {grounding}")
    if getattr(family, "GROUNDED_BY_FACTOR", False) and not grounding > 1.0:
        raise ModelError(
            f"model.grounding_factor: must be > 1 (1.01 in the paper), got {grounding}: at 1 the structure is "
            "not grounded and its rigid-body modes are at 0 Hz"
        )
    return grounding


def extended(spec: ModelSpec, fragment: Mapping[str, Any], name: str | None = None) -> ModelSpec:
    """A model file that extends ``spec`` by ``fragment`` (parameters, terms, output laws), validated.

    The merge is that of ``[model] extends``: the fragment's parameters that are
    not fixed become free in every version of the base.

    Parameters
    ----------
    spec : ModelSpec
    fragment : mapping
        Sections of a model file, e.g. ``{"parameters": {...}, "terms": [...]}``.
    name : str, optional
        Name of the new model (default ``"<base>+<fragment>"``).
    """
    raw = merge_raw(spec.raw, fragment)
    raw.setdefault("model", {})["name"] = name or f"{spec.name}+extended"
    return parse_model(raw, path=spec.path)


def _parse_reproduction(value: Any) -> dict[str, tuple[float, ...]]:
    if not isinstance(value, Mapping):
        raise ModelError(f"reproduction: expected a table, got {type(value).__name__}")
    out = {}
    for key, seq in value.items():
        if not isinstance(seq, Sequence) or isinstance(seq, str):
            raise ModelError(f"reproduction.{key}: expected a list of numbers, got {seq!r}")
        out[key] = tuple(_number(x, f"reproduction.{key}[{i}]") for i, x in enumerate(seq))
    return out


# --------------------------------------------------------------------------- parameters, priors, versions


def _parse_parameters(t: Mapping[str, Any]) -> tuple[ParameterSpec, ...]:
    if not t:
        raise ModelError("parameters: the model declares no parameter")
    out = []
    for name, entry in t.items():
        path = f"parameters.{name}"
        if not name.isidentifier():
            raise ModelError(f"{path}: a parameter name must be an identifier (letters, digits, _), got {name!r}")
        if not isinstance(entry, Mapping):
            raise ModelError(f"{path}: expected a table with value, unit and prior, got {entry!r}")
        for key in entry:
            if key not in _PARAMETER_KEYS:
                raise ModelError(f"{path}.{key}: unknown key, expected one of {list(_PARAMETER_KEYS)}")
        unit = _string(_get(entry, "unit", path), f"{path}.unit")
        if unit not in UNIT_KINDS:
            raise ModelError(
                f"{path}.unit: {unit!r} is not an SI unit the model knows, expected one of {list(UNIT_KINDS)}"
            )
        kind = UNIT_KINDS[unit]
        value = _number(_get(entry, "value", path), f"{path}.value")
        _check_in_kind(value, kind, f"{path}.value")
        prior = _parse_prior(entry["prior"], kind, f"{path}.prior") if "prior" in entry else None
        if prior is not None:
            lo, hi = prior.support()
            if prior.distribution == "lognormal" and not value > 0:
                raise ModelError(f"{path}.value: a lognormal prior needs a nominal > 0, got {value:g}")
            if not lo <= value <= hi:
                raise ModelError(
                    f"{path}.value: the nominal {value:g} lies outside its prior's support [{lo:g}, {hi:g}]"
                )
        fixed = entry.get("fixed", False)
        if not isinstance(fixed, bool):
            raise ModelError(f"{path}.fixed: expected true or false, got {fixed!r}")
        desc = _string(entry.get("description", ""), f"{path}.description")
        out.append(ParameterSpec(name, value, unit, kind, prior, fixed, desc))
    return tuple(out)


def _check_in_kind(value: float, kind: str, path: str) -> None:
    lower, open_ = KIND_LOWER[kind]
    if kind in POSITIVE_KINDS and not value > lower:
        raise ModelError(f"{path}: a {kind} must be positive, got {value}")
    if open_ and not value > lower:
        raise ModelError(f"{path}: a {kind} must be positive, got {value}")
    if not value >= lower:
        raise ModelError(f"{path}: a {kind} must be >= {lower:g}, got {value}")


def _parse_prior(value: Any, kind: str, path: str) -> Prior:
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
    lower, _ = KIND_LOWER[kind]
    if dist == "uniform":
        if not params["lower"] < params["upper"]:
            raise ModelError(f"{path}: lower {params['lower']} must be below upper {params['upper']}")
        if params["lower"] < lower:
            raise ModelError(f"{path}.lower: a {kind} must stay >= {lower:g}, got {params['lower']}")
    elif dist == "lognormal":
        _positive(params["median"], f"{path}.median")
        _positive(params["sigma"], f"{path}.sigma")
    elif dist == "normal":
        _positive(params["sd"], f"{path}.sd")
        _check_normal_mass(params["mean"], params["sd"], kind, path)
    else:
        _positive(params["scale"], f"{path}.scale")
    return Prior(dist, params)


def _check_normal_mass(mean: float, sd: float, kind: str, path: str) -> None:
    """A normal prior truncated to ``[lower, inf)`` of its kind must hold some of its mass there."""
    lower, _ = KIND_LOWER[kind]
    z = (lower - mean) / sd
    inside = 0.5 * math.erfc(z / math.sqrt(2.0))
    if not inside >= MIN_NORMAL_MASS:
        raise ModelError(
            f"{path}: a normal prior of mean {mean:g} and sd {sd:g} holds {inside:.1e} of its mass above a {kind}'s "
            f"bound {lower:g} ({z:.1f} sd above its mean): give a mean inside the support"
        )


def _parse_versions(value: Any, parameters: tuple[ParameterSpec, ...]) -> tuple[VersionSpec, ...]:
    names = [p.name for p in parameters]
    not_fixed = tuple(p.name for p in parameters if not p.fixed)
    if value is None:
        if not not_fixed:
            raise ModelError("versions: every parameter is fixed and no version names any")
        return (VersionSpec("all", not_fixed),)
    if not isinstance(value, Mapping) or not value:
        raise ModelError(f"versions: expected a table of [versions.NAME] tables, got {value!r}")
    out = []
    for vname, v in value.items():
        path = f"versions.{vname}"
        if not isinstance(v, Mapping):
            raise ModelError(f"{path}: expected a table with 'free', got {v!r}")
        for key in v:
            if key not in ("free", "description"):
                raise ModelError(f"{path}.{key}: unknown key, expected 'free' or 'description'")
        free = _get(v, "free", path)
        if free == "all":
            free_names = not_fixed
        elif isinstance(free, Sequence) and not isinstance(free, str):
            free_names = tuple(_string(x, f"{path}.free[{i}]") for i, x in enumerate(free))
            for i, n in enumerate(free_names):
                if n not in names:
                    raise ModelError(f"{path}.free[{i}]: {n!r} is not a declared parameter")
                if free_names.index(n) != i:
                    raise ModelError(f"{path}.free[{i}]: {n!r} is listed twice")
                if n not in not_fixed:
                    raise ModelError(
                        f"{path}.free[{i}]: {n!r} is declared fixed = true (parameters.{n}); remove it from the "
                        "list or the mark"
                    )
        else:
            raise ModelError(f'{path}.free: expected a list of parameter names or "all", got {free!r}')
        if not free_names:
            raise ModelError(f"{path}.free: the version frees no parameter")
        out.append(VersionSpec(str(vname), free_names))
    return tuple(out)


def _parse_laws(
    value: Any, section: str, registry: Mapping[str, Any], declared: Mapping[str, ParameterSpec]
) -> tuple[LawSpec, ...]:
    if not isinstance(value, Sequence) or isinstance(value, str):
        raise ModelError(f"{section}: expected a list of [[{section}]] tables, got {value!r}")
    out = []
    names: set[str] = set()
    for i, entry in enumerate(value):
        path = f"{section}[{i}]"
        if not isinstance(entry, Mapping):
            raise ModelError(f"{path}: expected a table with 'law', got {entry!r}")
        law = _string(_get(entry, "law", path), f"{path}.law")
        if law not in registry:
            raise ModelError(f"{path}.law: unknown law {law!r}, expected one of {sorted(registry)}")
        cls = registry[law]
        allowed = ("law", "name", *cls.parameter_keys, *cls.other_keys)
        for key in entry:
            if key not in allowed:
                raise ModelError(f"{path}.{key}: not a key of law {law!r} (expected {list(allowed)})")
        for key in cls.parameter_keys:
            ref = _string(_get(entry, key, path), f"{path}.{key}")
            if ref not in declared:
                raise ModelError(f"{path}.{key}: {ref!r} is not a declared parameter ([parameters.{ref}] is missing)")
            kinds = cls.parameter_kinds.get(key)
            if kinds is not None and declared[ref].kind not in kinds:
                raise ModelError(
                    f"{path}.{key}: parameter {ref!r} is a {declared[ref].kind} ({declared[ref].unit}); "
                    f"law {law!r} needs a {' or '.join(kinds)}"
                )
        name = _string(entry.get("name", law), f"{path}.name")
        if name in names:
            raise ModelError(f"{path}.name: {name!r} is used by another entry of [[{section}]]; give it a name")
        names.add(name)
        out.append(LawSpec(law, dict(entry), path))
    return tuple(out)


def _check_all_used(
    parameters: tuple[ParameterSpec, ...],
    family_parameters: tuple[str, ...],
    terms: tuple[LawSpec, ...],
    output_laws: tuple[LawSpec, ...],
) -> None:
    from bayespelvis.model.outputs import OUTPUT_LAWS
    from bayespelvis.model.terms import LAWS

    used = set(family_parameters)
    for spec in terms:
        used.update(spec.table[k] for k in LAWS[spec.law].parameter_keys)
    for spec in output_laws:
        used.update(spec.table[k] for k in OUTPUT_LAWS[spec.law].parameter_keys)
    for p in parameters:
        if p.name not in used:
            raise ModelError(f"parameters.{p.name}: declared but used by no term, output law or the geometry")


# --------------------------------------------------------------------------- parsing helpers (shared by the families)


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
    try:
        x = float(value)
    except OverflowError:
        raise ModelError(f"{path}: must be finite, got {value!r}") from None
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
    big = float(np.max(np.abs(v)))
    norm = big * float(np.linalg.norm(v / big)) if big > 0 else 0.0  # no overflow for components near 1e308
    if not norm > 1e-12:
        raise ModelError(f"{path}: direction {value!r} has zero length and cannot be normalised")
    return v / norm
