"""The pelvis family: 3 rigid bones joined by 12 ligament springs and 8 joint dashpots (the seed paper).

This module is paper-specific: the parameter names of the bones, ligaments and
joints (``m_ili_L``, ``k_il_L`` ... ``c_p``) are fixed here, derived from the
ligament names of the geometry. Conventions (``shared/models/README.md``):

* bodies ``[ilium_L, ilium_R, sacrum]``, 6 dofs each; mass
  ``diag(m, m, m, m r_x^2, m r_y^2, m r_z^2)`` per body;
* spring between point ``a`` of body A and ``b`` of body B: ``n = (a - b)/|a - b|``,
  ``g = g_A(a, n) - g_B(b, n)``, contribution ``k g g^T``;
* dashpot at joint point ``p`` with direction ``d``: ``g = g_A(p, d) - g_B(p, d)``,
  contribution ``c g g^T``; all sacroiliac dashpots of one side share ``c_s`` of
  that side, the symphysis ones share ``c_p``;
* grounding (Section 4.1): the 6 diagonal stiffness terms of the sacrum dofs
  are multiplied by ``grounding_factor`` (1.01) -- linear in ``K``, so applied
  to each basis matrix;
* outputs: the 3 left-ilium points in x, y, z, the same mirrored on the right
  ilium, the 3 sacrum points, then the drive point along the drive direction
  (28); input: unit force on the left ilium at the drive point along the drive
  direction. Named points: ``ilium_L.p1`` ... ``sacrum.p3`` and ``drive``; a
  term may also give ``{body = "sacrum", at = [x, y, z]}``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bayespelvis.errors import ModelError
from bayespelvis.model.geometry import BODIES, DOF_LABELS, N_DOF, mirror, projection
from bayespelvis.model.spec import ModelSpec, ParameterSpec, _direction, _get, _string, _table, _vec3
from bayespelvis.model.structure import Channel, LinearMatrix, Structure

__all__ = [
    "LIGAMENTS",
    "SYMPHYSIS_LIGAMENTS",
    "Dashpot",
    "Geometry",
    "assemble",
    "check_parameters",
    "parameters",
    "parse_geometry",
    "structure_mass",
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
_MASSES = ("m_ili_L", "m_ili_R", "m_sac")
#: The sacrum is grounded by ``grounding_factor`` (Section 4.1): the model file needs one > 1.
GROUNDED_BY_FACTOR = True
_DAMPERS = ("c_s_L", "c_s_R", "c_p")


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


# --------------------------------------------------------------------------- parameters


def parameters(geometry: Geometry | None = None) -> tuple[str, ...]:
    """The 18 structural parameter names of the pelvis, in the paper's order (the same for every geometry)."""
    springs = [f"k_{s}_{side}" for side in ("L", "R") for s in LIGAMENTS.values()]
    return (*_MASSES, *springs, *(f"k_{s}" for s in SYMPHYSIS_LIGAMENTS.values()), *_DAMPERS)


def check_parameters(declared: Mapping[str, ParameterSpec], geometry: Geometry | None = None) -> None:
    """That the file declares the pelvis's 18 structural parameters with the right kinds (any geometry)."""
    for name in parameters():
        kind = "mass" if name.startswith("m_") else "damping" if name.startswith("c_") else "stiffness"
        if name not in declared:
            raise ModelError(f"parameters.{name}: missing (the pelvis geometry uses it)")
        if declared[name].kind != kind:
            raise ModelError(
                f"parameters.{name}.unit: the pelvis uses {name} as a {kind}, got unit {declared[name].unit!r}"
            )


# --------------------------------------------------------------------------- geometry


def _points(value: Any, path: str) -> NDArray[np.float64]:
    if not isinstance(value, (list, tuple)) or len(value) == 0:
        raise ModelError(f"{path}: expected a non-empty list of points [[x, y, z], ...], got {value!r}")
    pts = np.array([_bounded(_vec3(v, f"{path}[{i}]"), f"{path}[{i}]") for i, v in enumerate(value)])
    for i in range(len(pts)):
        for j in range(i):
            if np.linalg.norm(pts[i] - pts[j]) < 1e-9:
                raise ModelError(f"{path}[{i}]: coincides with {path}[{j}]")
    return pts


def _spring_pair(
    table: Mapping[str, Any], name: str, keys: tuple[str, str], path: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    t = _table(table, name, path)
    a = _bounded(_vec3(_get(t, keys[0], f"{path}.{name}"), f"{path}.{name}.{keys[0]}"), f"{path}.{name}.{keys[0]}")
    b = _bounded(_vec3(_get(t, keys[1], f"{path}.{name}"), f"{path}.{name}.{keys[1]}"), f"{path}.{name}.{keys[1]}")
    if np.linalg.norm(a - b) < 1e-9:
        raise ModelError(
            f"{path}.{name}: end points {a.tolist()} and {b.tolist()} coincide, the spring has no direction"
        )
    return a, b


def _dashpots(value: Any, path: str) -> tuple[Dashpot, ...]:
    if not isinstance(value, (list, tuple)) or len(value) == 0:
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


def _exact_keys(table: Mapping[str, Any], expected: Mapping[str, str], path: str) -> None:
    for key in table:
        if key not in expected:
            raise ModelError(f"{path}.{key}: unknown ligament, expected one of {list(expected)}")


def parse_geometry(g: Mapping[str, Any]) -> Geometry:
    """Validate the pelvis ``[geometry]`` table (errors name the dotted field)."""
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
    geometry = Geometry(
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
    _check_extent(geometry)
    return geometry


#: Bounds of a pelvis-like geometry, m: every point within this distance of the origin, radii of gyration
#: between RADIUS_MIN_M and it (a radius of 1e-300 m makes the mass matrix singular, a point at 1e300 m makes
#: the stiffness moment arms overflow).
GEOMETRY_MAX_M = 1e3
RADIUS_MIN_M = 1e-6


def _bounded(xyz: NDArray[np.float64], path: str) -> NDArray[np.float64]:
    """``xyz`` when it lies within :data:`GEOMETRY_MAX_M` of the origin (checked before any norm can overflow)."""
    if np.max(np.abs(xyz)) > GEOMETRY_MAX_M:
        raise ModelError(
            f"{path}: coordinate {float(np.max(np.abs(xyz))):g} m lies beyond {GEOMETRY_MAX_M:g} m of the origin"
        )
    return xyz


def _check_extent(g: Geometry) -> None:
    """Refuse coordinates beyond :data:`GEOMETRY_MAX_M` and radii outside [RADIUS_MIN_M, GEOMETRY_MAX_M]."""
    for name, r in (("ilium", g.gyration_ilium), ("sacrum", g.gyration_sacrum)):
        if np.any(r < RADIUS_MIN_M) or np.any(r > GEOMETRY_MAX_M):
            raise ModelError(
                f"geometry.radius_of_gyration.{name}: radii {r.tolist()} m must lie in "
                f"[{RADIUS_MIN_M:g}, {GEOMETRY_MAX_M:g}] m"
            )
    points: list[tuple[str, NDArray[np.float64]]] = [
        ("geometry.cg.ilium_L", g.cg_ilium),
        ("geometry.cg.sacrum", g.cg_sacrum),
        ("geometry.drive.point", g.drive_point),
        ("geometry.measurement_points.ilium_L", g.measurement_ilium),
        ("geometry.measurement_points.sacrum", g.measurement_sacrum),
    ]
    for table, pairs in (("springs", g.springs), ("symphysis_springs", g.symphysis_springs)):
        points += [(f"geometry.{table}.{name}", np.array(ab)) for name, ab in pairs.items()]
    for joint, dashpots in (("sacroiliac_L", g.dashpots_sacroiliac), ("symphysis", g.dashpots_symphysis)):
        points += [(f"geometry.dashpots.{joint}[{i}].point", d.point) for i, d in enumerate(dashpots)]
    for path, xyz in points:
        _bounded(xyz, path)


# --------------------------------------------------------------------------- assembly


def _centres(g: Geometry) -> dict[str, NDArray[np.float64]]:
    return {"ilium_L": g.cg_ilium, "ilium_R": mirror(g.cg_ilium), "sacrum": g.cg_sacrum}


def _spring_vectors(g: Geometry) -> list[tuple[str, NDArray[np.float64]]]:
    cg = _centres(g)
    out = []
    for side, body in (("L", "ilium_L"), ("R", "ilium_R")):
        for lig, short in LIGAMENTS.items():
            a, b = g.springs[lig]
            if side == "R":
                a, b = mirror(a), mirror(b)
            n = (a - b) / np.linalg.norm(a - b)
            out.append(
                (f"k_{short}_{side}", projection(body, a, n, cg[body]) - projection("sacrum", b, n, cg["sacrum"]))
            )
    for lig, short in SYMPHYSIS_LIGAMENTS.items():
        a, b = g.symphysis_springs[lig]
        n = (a - b) / np.linalg.norm(a - b)
        out.append(
            (f"k_{short}", projection("ilium_L", a, n, cg["ilium_L"]) - projection("ilium_R", b, n, cg["ilium_R"]))
        )
    return out


def _dashpot_vectors(g: Geometry) -> list[tuple[str, NDArray[np.float64]]]:
    cg = _centres(g)
    out = []
    for side, body in (("L", "ilium_L"), ("R", "ilium_R")):
        for d in g.dashpots_sacroiliac:
            p, n = (d.point, d.direction) if side == "L" else (mirror(d.point), mirror(d.direction))
            out.append((f"c_s_{side}", projection(body, p, n, cg[body]) - projection("sacrum", p, n, cg["sacrum"])))
    for d in g.dashpots_symphysis:
        gl = projection("ilium_L", d.point, d.direction, cg["ilium_L"])
        out.append(("c_p", gl - projection("ilium_R", d.point, d.direction, cg["ilium_R"])))
    return out


def _named_points(g: Geometry) -> dict[str, tuple[str, NDArray[np.float64]]]:
    out: dict[str, tuple[str, NDArray[np.float64]]] = {}
    for body, pts in (
        ("ilium_L", g.measurement_ilium),
        ("ilium_R", mirror(g.measurement_ilium)),
        ("sacrum", g.measurement_sacrum),
    ):
        for i, p in enumerate(pts):
            out[f"{body}.p{i + 1}"] = (body, p)
    out["drive"] = ("ilium_L", g.drive_point)
    return out


def _channels(g: Geometry) -> tuple[tuple[Channel, ...], Channel]:
    axes = np.eye(3)
    out: list[Channel] = []
    node = 0
    for name, (body, p) in _named_points(g).items():
        if name == "drive":
            continue
        node += 1
        for axis, n in zip("xyz", axes, strict=True):
            out.append(Channel(f"{name}.{axis}", body, p, n, node))
    drive = Channel("drive", "ilium_L", g.drive_point, g.drive_direction, node + 1)
    return (*out, drive), drive


def _point_rows_of(g: Geometry) -> Any:
    cg = _centres(g)
    named = _named_points(g)

    def point_rows(ref: Any, path: str) -> NDArray[np.float64]:
        if isinstance(ref, str):
            if ref not in named:
                raise ModelError(f"{path}: unknown point {ref!r}, expected one of {list(named)}")
            body, p = named[ref]
        elif isinstance(ref, Mapping):
            body = _string(_get(ref, "body", path), f"{path}.body")
            if body not in BODIES:
                raise ModelError(f"{path}.body: {body!r} must be one of {list(BODIES)}")
            p = _vec3(_get(ref, "at", path), f"{path}.at")
        else:
            raise ModelError(f"{path}: expected a point name or {{body = ..., at = [x, y, z]}}, got {ref!r}")
        return np.array([projection(body, p, n, cg[body]) for n in np.eye(3)])

    return point_rows


def assemble(spec: ModelSpec) -> Structure:
    """``M``, grounded ``K``, factored ``C``, the 28 outputs, the input and the point map of the pelvis."""
    g: Geometry = spec.geometry
    mass_basis = np.zeros((3, N_DOF, N_DOF))
    for k, (body, gyr) in enumerate(
        (("ilium_L", g.gyration_ilium), ("ilium_R", g.gyration_ilium), ("sacrum", g.gyration_sacrum))
    ):
        s = 6 * BODIES.index(body)
        mass_basis[k, s : s + 6, s : s + 6] = np.diag(np.r_[1.0, 1.0, 1.0, gyr**2])
    mass = LinearMatrix("M", _MASSES, mass_basis)

    springs = _spring_vectors(g)
    sac = np.arange(12, 18)
    k_basis = np.array([np.outer(v, v) for _, v in springs])
    k_basis[:, sac, sac] *= spec.grounding_factor
    stiffness = LinearMatrix("K", tuple(n for n, _ in springs), k_basis)

    dashpots = _dashpot_vectors(g)
    factors = np.array([v for _, v in dashpots])
    weights = np.array([[1.0 if n == grp else 0.0 for n, _ in dashpots] for grp in _DAMPERS])
    c_basis = np.einsum("pi,ij,ik->pjk", weights, factors, factors)
    damping = LinearMatrix("C", _DAMPERS, c_basis, factors=factors, weights=weights)

    outputs, drive = _channels(g)
    cg = _centres(g)
    output_map = np.array([projection(c.body, c.point, c.direction, cg[c.body]) for c in outputs])
    input_vector = projection(drive.body, drive.point, drive.direction, cg[drive.body])
    named = tuple(_named_points(g))
    return Structure(
        matrices=(mass, stiffness, damping),
        outputs=outputs,
        output_map=output_map,
        input_vector=input_vector,
        drive=drive,
        dof_labels=DOF_LABELS,
        point_rows=_point_rows_of(g),
        point_names=named,
        measurement_points=tuple(n for n in named if n != "drive"),
    )


def structure_mass(model: Any) -> float:
    """The three bones' mass (kg) at the nominal parameters: the family's ``structure_mass``
    (:mod:`bayespelvis.model.families`; the pelvis's sensor-mass prior stays 0-20 g, 1 % of it is 16 g)."""
    space = model.parameters
    return float(sum(space.nominal[space.index(n)] for n in _MASSES))
