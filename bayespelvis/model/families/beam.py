"""The beam family: a straight beam in bending, finite elements along its axis (Euler-Bernoulli or Timoshenko).

The beam lies on the x axis from 0 to ``length`` and bends in the plane of x and
the ``direction`` axis (``"z"`` by default). Every name of a physical property
is the file's: the geometry names the parameter of each property, the file
declares it (unit, nominal, prior), so the same family describes any beam.

Kinematics (exact Timoshenko theory, split so that every matrix stays linear in its parameters)
    transverse displacement ``w = w_b + w_s``, cross-section rotation ``psi = w_b'``,
    shear strain ``gamma = w' - psi = w_s'``. Energies::

        T = 1/2 int rho_A (w_b + w_s)'^2 + 1/2 int rho_I (w_b')^2          (dots: time derivatives)
        V = 1/2 int EI (w_b'')^2 + 1/2 int kGA (w_s')^2

    ``w_b`` is interpolated by Hermite cubics (nodal ``w_b``, ``theta = w_b'``),
    ``w_s`` linearly (nodal ``w_s``); the split leaves one constant shared by
    ``w_b`` and ``w_s``, removed by ``w_s = 0`` at one node (the gauge). Without
    ``shear_stiffness`` the ``w_s`` dofs are absent: the Euler-Bernoulli beam
    (with ``rotary_inertia``: the Rayleigh beam). With it, ``rotary_inertia`` is
    required (a shear-deformable beam without rotary inertia has a massless dof).
    ``M = sum rho_A M_A + sum rho_I M_I``, ``K = sum EI K_B + sum kGA K_S`` (+ end
    springs), ``C = sum c_v M_A`` (distributed viscous damping, optional; the
    file's ``loss_factor`` term gives structural damping). Element matrices are
    integrated by 5-point Gauss-Legendre quadrature (exact for these polynomials):
    the Hermite bending and consistent-mass matrices are the textbook ones.

Sections
    ``bending_stiffness``, ``mass_per_length`` (and ``shear_stiffness``,
    ``rotary_inertia``, ``viscous_damping``) name parameters for a uniform beam;
    ``[[geometry.sections]]`` with ``to = x_end`` give a piecewise beam, each
    section its own names (sections may share a name).

Ends (``[geometry.ends.left]`` at x = 0, ``[geometry.ends.right]`` at x = length)
    ``support = "free" | "clamped" | "pinned" | "elastic"``; an elastic end names
    a ``translational`` (N/m) and/or a ``rotational`` (N m/rad) spring to ground.

Mesh
    nodes at 0, ``length``, every section end and every named point; each
    interval between them is cut into ``round(elements x interval / length)``
    elements (at least 1): ``elements`` is the element count of the whole beam.

Measurement layout (``[geometry.measurement]``)
    ``layout = "roving_hammer"``: one accelerometer at ``sensor``, the hammer at
    each of ``points``. By reciprocity (``M, K, C`` symmetric) the FRF "response
    at the sensor, force at point p" equals "response at p, force at the sensor":
    the model's outputs are the displacements at ``points`` (labels ``p.z``), its
    input a unit force at the sensor; the only measurement point (where an
    accelerometer sits, for a ``point_mass`` term at ``"measurement"``) is the sensor.
    A UFF file of a roving-hammer test (one response, several references) is read
    in that form (:func:`bayespelvis.io.uff.read_uff`).

    ``layout = "roving_accelerometer"``: the hammer at ``drive``, the accelerometer
    moved to each of ``points``. Each FRF sees another structure (the sensor's
    mass sits where it measures), so the model holds one copy of the beam per
    FRF (block-diagonal ``M, K, C`` with shared parameters, the force applied to
    every copy): output ``j`` is the displacement at ``points[j]`` in copy ``j``.
    The measurement points are ``"sensor@p"`` (the accelerometer at ``p``, in the
    copy of that FRF); a term at any other point would tie the copies together
    and is refused.

    ``layout = "fixed"``: accelerometers at every one of ``points``, the force at ``drive``.

Points for terms: a name of ``[geometry.points]`` (``x`` in metres), ``{at = x}``
(anywhere on the beam, interpolated by the element's shape functions), or a
measurement point. The rows of :attr:`~bayespelvis.model.structure.Structure.point_rows`
give the displacement of the beam axis along x, y, z: the bending direction
carries ``w``; the other two are zero (axial and out-of-plane motion are not modelled).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bayespelvis.errors import ModelError
from bayespelvis.model.spec import ModelSpec, ParameterSpec, _get, _number, _positive, _string, _table
from bayespelvis.model.structure import Channel, LinearMatrix, Structure

__all__ = [
    "END_SUPPORTS",
    "LAYOUTS",
    "PROPERTY_KINDS",
    "BeamGeometry",
    "End",
    "Section",
    "assemble",
    "candidates",
    "check_parameters",
    "parameters",
    "parse_geometry",
    "structure_mass",
]

#: Section property -> the kind its parameter must have (:data:`bayespelvis.model.spec.UNIT_KINDS`).
PROPERTY_KINDS: dict[str, str] = {
    "bending_stiffness": "bending_stiffness",
    "mass_per_length": "mass_per_length",
    "shear_stiffness": "shear_stiffness",
    "rotary_inertia": "rotary_inertia",
    "viscous_damping": "damping_per_length",
}
_REQUIRED = ("bending_stiffness", "mass_per_length")
#: End spring -> kind.
SPRING_KINDS: dict[str, str] = {"translational": "stiffness", "rotational": "rotational_stiffness"}
END_SUPPORTS = ("free", "clamped", "pinned", "elastic")
LAYOUTS = ("roving_hammer", "roving_accelerometer", "fixed")
#: Most elements a beam may have: 200 take minutes for ``modes`` on 2 cores, 500 run out of 24 GB (a fuzz pass).
MAX_ELEMENTS = 200
#: Longest beam (the pelvis file's bound on coordinates); 1e10 m gave 0 Hz modes and 1e300 m an overflow.
MAX_LENGTH_M = 1000.0
_GEOMETRY_KEYS = ("units", "length", "elements", "direction", "sections", "ends", "points", "measurement", "x_offset")
_AXES = "xyz"
# Gauss-Legendre points on [0, 1]: 5 points integrate degree 9 exactly (the Hermite products are degree 6).
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(5)
_GAUSS_X, _GAUSS_W = 0.5 * (_GAUSS_X + 1.0), 0.5 * _GAUSS_W
_NODE_DOFS = 3  # w_b, theta, w_s per node (the w_s dofs eliminated for Euler-Bernoulli)


@dataclass(frozen=True)
class Section:
    """A stretch ``[start, end]`` (m) of uniform section: property -> parameter name."""

    start: float
    end: float
    names: dict[str, str]


@dataclass(frozen=True)
class End:
    """An end of the beam: ``support`` (:data:`END_SUPPORTS`) and spring parameter names (elastic)."""

    support: str
    springs: dict[str, str]


@dataclass(frozen=True)
class BeamGeometry:
    """The parsed ``[geometry]`` of a beam (module docstring).

    Attributes
    ----------
    length : float, m
    elements : int
        Element count of the whole beam (before the nodes at points and section ends).
    direction : str
        Bending direction, ``"y"`` or ``"z"``.
    sections : tuple of Section
        Covering ``[0, length]`` in order.
    ends : (End, End)
        At x = 0 and x = length.
    points : dict of str to float, m
        Named points along the axis.
    layout : str
        One of :data:`LAYOUTS`.
    fixed_point : str
        The sensor (roving hammer) or the drive (roving accelerometer, fixed).
    roving : tuple of str
        The hammer's points (roving hammer) or the sensors' points.
    shear, rotary : bool
        Whether the sections name a shear stiffness (Timoshenko) / a rotary inertia.
    """

    length: float
    elements: int
    direction: str
    sections: tuple[Section, ...]
    ends: tuple[End, End]
    points: dict[str, float]
    layout: str
    fixed_point: str
    roving: tuple[str, ...]
    shear: bool
    rotary: bool


# --------------------------------------------------------------------------- parsing


def _name_of(table: Mapping[str, Any], key: str, path: str) -> str:
    name = _string(table[key], f"{path}.{key}")
    if not name.isidentifier():
        raise ModelError(f"{path}.{key}: expected a parameter name, got {name!r}")
    return name


def _section_names(t: Mapping[str, Any], path: str) -> dict[str, str]:
    names = {k: _name_of(t, k, path) for k in PROPERTY_KINDS if k in t}
    for k in _REQUIRED:
        if k not in names:
            raise ModelError(f"{path}.{k}: missing (the name of the section's {k.replace('_', ' ')} parameter)")
    return names


def _sections(g: Mapping[str, Any], length: float) -> tuple[Section, ...]:
    if "sections" not in g:
        return (Section(0.0, length, _section_names(g, "geometry")),)
    for k in PROPERTY_KINDS:
        if k in g:
            raise ModelError(f"geometry.{k}: give the properties in [[geometry.sections]] or here, not both")
    raw = g["sections"]
    if not isinstance(raw, Sequence) or isinstance(raw, str) or not raw:
        raise ModelError("geometry.sections: expected a non-empty list of [[geometry.sections]] tables")
    out, start = [], 0.0
    for i, t in enumerate(raw):
        path = f"geometry.sections[{i}]"
        if not isinstance(t, Mapping):
            raise ModelError(f"{path}: expected a table with 'to' and the property names, got {t!r}")
        for key in t:
            if key != "to" and key not in PROPERTY_KINDS:
                raise ModelError(f"{path}.{key}: unknown key, expected 'to' or one of {list(PROPERTY_KINDS)}")
        end = _number(_get(t, "to", path), f"{path}.to")
        if not start < end <= length * (1 + 1e-12):
            raise ModelError(f"{path}.to: {end:g} m must lie in ({start:g}, {length:g}] m (sections in order)")
        out.append(Section(start, min(end, length), _section_names(t, path)))
        start = end
    if abs(start - length) > 1e-9 * length:
        raise ModelError(f"geometry.sections[{len(raw) - 1}].to: the last section must end at the length {length:g} m")
    return tuple(out)


def _end(g: Mapping[str, Any], side: str) -> End:
    path = f"geometry.ends.{side}"
    ends = g.get("ends", {})
    if not isinstance(ends, Mapping):
        raise ModelError(f"geometry.ends: expected a table with 'left' and 'right', got {ends!r}")
    for key in ends:
        if key not in ("left", "right"):
            raise ModelError(f"geometry.ends.{key}: unknown end, expected 'left' (x = 0) or 'right' (x = length)")
    t = ends.get(side, {"support": "free"})
    if not isinstance(t, Mapping):
        raise ModelError(f"{path}: expected a table with 'support', got {t!r}")
    for key in t:
        if key != "support" and key not in SPRING_KINDS:
            raise ModelError(f"{path}.{key}: unknown key, expected 'support' or one of {list(SPRING_KINDS)}")
    support = _string(t.get("support", "free"), f"{path}.support")
    if support not in END_SUPPORTS:
        raise ModelError(f"{path}.support: {support!r} must be one of {list(END_SUPPORTS)}")
    springs = {k: _name_of(t, k, path) for k in SPRING_KINDS if k in t}
    if support == "elastic" and not springs:
        raise ModelError(f"{path}: an elastic end names a 'translational' and/or a 'rotational' spring parameter")
    if support != "elastic" and springs:
        raise ModelError(f"{path}.{next(iter(springs))}: springs belong to an elastic end (support = 'elastic')")
    return End(support, springs)


def _points(g: Mapping[str, Any], length: float) -> dict[str, float]:
    t = _table(g, "points", "geometry")
    out = {}
    for name, x in t.items():
        path = f"geometry.points.{name}"
        if not name.isidentifier():
            raise ModelError(f"{path}: a point name must be an identifier, got {name!r}")
        v = _number(x, path)
        if not 0.0 <= v <= length:
            raise ModelError(f"{path}: {v:g} m is off the beam [0, {length:g}] m")
        out[name] = v
    if not out:
        raise ModelError("geometry.points: the beam declares no point")
    return out


def _layout(g: Mapping[str, Any], points: Mapping[str, float]) -> tuple[str, str, tuple[str, ...]]:
    path = "geometry.measurement"
    t = _table(g, "measurement", "geometry")
    layout = _string(_get(t, "layout", path), f"{path}.layout")
    if layout not in LAYOUTS:
        raise ModelError(f"{path}.layout: {layout!r} must be one of {list(LAYOUTS)}")
    key = "sensor" if layout == "roving_hammer" else "drive"
    for k in t:
        if k not in ("layout", key, "points"):
            raise ModelError(f"{path}.{k}: not a key of layout {layout!r} (expected {['layout', key, 'points']})")
    fixed = _string(_get(t, key, path), f"{path}.{key}")
    if fixed not in points:
        raise ModelError(f"{path}.{key}: unknown point {fixed!r}, expected one of {list(points)}")
    roving = _get(t, "points", path)
    if not isinstance(roving, Sequence) or isinstance(roving, str) or not roving:
        raise ModelError(f"{path}.points: expected a non-empty list of point names, got {roving!r}")
    for i, p in enumerate(roving):
        if p not in points:
            raise ModelError(f"{path}.points[{i}]: unknown point {p!r}, expected one of {list(points)}")
        if list(roving).index(p) != i:
            raise ModelError(f"{path}.points[{i}]: {p!r} is listed twice")
    return layout, fixed, tuple(roving)


def parse_geometry(g: Mapping[str, Any]) -> BeamGeometry:
    """Validate the beam's ``[geometry]`` table (errors name the dotted field)."""
    for key in g:
        if key not in _GEOMETRY_KEYS and key not in PROPERTY_KINDS:
            raise ModelError(f"geometry.{key}: unknown key, expected one of {[*_GEOMETRY_KEYS, *PROPERTY_KINDS]}")
    units = _string(g.get("units", "m"), "geometry.units")
    if units != "m":
        raise ModelError(f"geometry.units: must be 'm' (SI), got {units!r}")
    length = _positive(_get(g, "length", "geometry"), "geometry.length")
    if not length <= MAX_LENGTH_M:
        raise ModelError(f"geometry.length: {length:g} m lies beyond {MAX_LENGTH_M:g} m")
    elements = g.get("elements", 20)
    if isinstance(elements, bool) or not isinstance(elements, int) or not 1 <= elements <= MAX_ELEMENTS:
        raise ModelError(f"geometry.elements: expected an integer in [1, {MAX_ELEMENTS}], got {elements!r}")
    direction = _string(g.get("direction", "z"), "geometry.direction")
    if direction not in ("y", "z"):
        raise ModelError(
            f"geometry.direction: the bending direction must be 'y' or 'z' (the axis is x), got {direction!r}"
        )
    sections = _sections(g, length)
    shear = {("shear_stiffness" in s.names) for s in sections}
    rotary = {("rotary_inertia" in s.names) for s in sections}
    if len(shear) > 1 or len(rotary) > 1:
        raise ModelError("geometry.sections: every section or none names a shear_stiffness (and a rotary_inertia)")
    if shear == {True} and rotary == {False}:
        raise ModelError(
            "geometry.rotary_inertia: a shear-deformable (Timoshenko) beam needs a rotary inertia "
            "(else a dof is massless)"
        )
    points = _points(g, length)
    layout, fixed, roving = _layout(g, points)
    return BeamGeometry(
        length=length,
        elements=int(elements),
        direction=direction,
        sections=sections,
        ends=(_end(g, "left"), _end(g, "right")),
        points=points,
        layout=layout,
        fixed_point=fixed,
        roving=roving,
        shear=shear == {True},
        rotary=rotary == {True},
    )


# --------------------------------------------------------------------------- parameters


def _kinds(geometry: BeamGeometry) -> dict[str, str]:
    """Parameter name -> required kind, in the order of first use."""
    out: dict[str, str] = {}
    for s in geometry.sections:
        for prop, name in s.names.items():
            out.setdefault(name, PROPERTY_KINDS[prop])
    for e in geometry.ends:
        for spring, name in e.springs.items():
            out.setdefault(name, SPRING_KINDS[spring])
    return out


def parameters(geometry: BeamGeometry) -> tuple[str, ...]:
    """The parameter names the geometry uses (sections, then end springs)."""
    return tuple(_kinds(geometry))


def check_parameters(declared: Mapping[str, ParameterSpec], geometry: BeamGeometry) -> None:
    """That the file declares every parameter the geometry names, with the kind of its property."""
    for name, kind in _kinds(geometry).items():
        if name not in declared:
            raise ModelError(f"parameters.{name}: missing (the beam geometry uses it as a {kind.replace('_', ' ')})")
        if declared[name].kind != kind:
            from bayespelvis.model.spec import UNIT_KINDS

            unit = next(u for u, k in UNIT_KINDS.items() if k == kind)
            raise ModelError(
                f"parameters.{name}.unit: the beam uses {name} as a {kind.replace('_', ' ')} ({unit!r}), "
                f"got unit {declared[name].unit!r}"
            )


# --------------------------------------------------------------------------- elements


def _shapes(xi: NDArray[np.float64], h: float) -> tuple[NDArray[np.float64], ...]:
    """Hermite cubics of ``w_b`` (value, d/dx, d2/dx2) and linear shapes of ``w_s`` (value, d/dx) at ``xi``.

    Returns arrays of shape (n_xi, 4) (dofs ``w1, theta1, w2, theta2``) and (n_xi, 2) (``ws1, ws2``).
    """
    x = np.asarray(xi, dtype=float)[:, None]
    n = np.hstack([1 - 3 * x**2 + 2 * x**3, h * (x - 2 * x**2 + x**3), 3 * x**2 - 2 * x**3, h * (-(x**2) + x**3)])
    dn = np.hstack([-6 * x + 6 * x**2, h * (1 - 4 * x + 3 * x**2), 6 * x - 6 * x**2, h * (-2 * x + 3 * x**2)]) / h
    ddn = np.hstack([-6 + 12 * x, h * (-4 + 6 * x), 6 - 12 * x, h * (-2 + 6 * x)]) / h**2
    lin = np.hstack([1 - x, x])
    dlin = np.hstack([-np.ones_like(x), np.ones_like(x)]) / h
    return n, dn, ddn, lin, dlin


def element_matrices(h: float) -> dict[str, NDArray[np.float64]]:
    """Element matrices per unit property on the dofs ``[w_b1, theta1, w_b2, theta2, w_s1, w_s2]``.

    Parameters
    ----------
    h : float, m
        Element length.

    Returns
    -------
    dict of str to (6, 6) ndarray
        ``"mass_per_length"`` (``int (w_b + w_s)^2``, also the viscous damping's), ``"rotary_inertia"``
        (``int w_b'^2``), ``"bending_stiffness"`` (``int w_b''^2``), ``"shear_stiffness"`` (``int w_s'^2``).
    """
    n, dn, ddn, lin, dlin = _shapes(_GAUSS_X, h)
    w = h * _GAUSS_W
    z4, z2 = np.zeros_like(n), np.zeros_like(lin)
    disp = np.hstack([n, lin])
    slope = np.hstack([dn, z2])
    curv = np.hstack([ddn, z2])
    strain = np.hstack([z4, dlin])
    out = {
        "mass_per_length": disp.T @ (w[:, None] * disp),
        "rotary_inertia": slope.T @ (w[:, None] * slope),
        "bending_stiffness": curv.T @ (w[:, None] * curv),
        "shear_stiffness": strain.T @ (w[:, None] * strain),
    }
    out["viscous_damping"] = out["mass_per_length"]
    return out


# --------------------------------------------------------------------------- mesh and constraints


@dataclass(frozen=True)
class _Mesh:
    """Nodes (m), the section of each element, and the reduction ``q_full = T q``."""

    nodes: NDArray[np.float64]
    section: NDArray[np.intp]
    transform: NDArray[np.float64]  # (3 n_nodes, n_dof)
    labels: tuple[str, ...]


def _nodes(geometry: BeamGeometry) -> NDArray[np.float64]:
    length = geometry.length
    breaks = {0.0, length, *(s.end for s in geometry.sections), *geometry.points.values()}
    b = np.array(sorted(breaks))
    b = b[np.r_[True, np.diff(b) > 1e-9 * length]]
    parts = []
    for x0, x1 in itertools.pairwise(b):
        k = max(1, round(geometry.elements * (x1 - x0) / length))
        parts.append(np.linspace(x0, x1, k + 1)[:-1])
    return np.r_[np.concatenate(parts), length]


def _constraints(geometry: BeamGeometry, n_nodes: int) -> dict[int, dict[int, float]]:
    """Eliminated dofs: ``q[d] = sum_j c_j q[j]`` (``{}``: ``q[d] = 0``), full-dof indices."""
    wb, th, ws = (lambda i: _NODE_DOFS * i), (lambda i: _NODE_DOFS * i + 1), (lambda i: _NODE_DOFS * i + 2)
    end_nodes = (0, n_nodes - 1)
    held = [i for i, e in zip(end_nodes, geometry.ends, strict=True) if e.support in ("clamped", "pinned")]
    out: dict[int, dict[int, float]] = {}
    if not geometry.shear:
        out.update({ws(i): {} for i in range(n_nodes)})
    else:
        out[ws(held[0] if held else 0)] = {}  # the gauge: w_b and w_s share a constant
    for i, e in zip(end_nodes, geometry.ends, strict=True):
        if e.support in ("clamped", "pinned"):  # w = w_b + w_s = 0
            out[wb(i)] = {} if ws(i) in out else {ws(i): -1.0}
        if e.support == "clamped":  # psi = theta = 0
            out[th(i)] = {}
    return out


def _mesh(geometry: BeamGeometry) -> _Mesh:
    nodes = _nodes(geometry)
    mid = 0.5 * (nodes[:-1] + nodes[1:])
    ends = np.array([s.end for s in geometry.sections])
    section = np.minimum(np.searchsorted(ends, mid), len(ends) - 1).astype(np.intp)
    n_full = _NODE_DOFS * nodes.size
    cons = _constraints(geometry, nodes.size)
    free = [d for d in range(n_full) if d not in cons]
    t = np.zeros((n_full, len(free)))
    t[free, np.arange(len(free))] = 1.0
    for d, combo in cons.items():
        for j, c in combo.items():
            t[d] += c * t[j]
    kinds = ("w", "theta", "ws")
    labels = tuple(f"n{d // _NODE_DOFS}.{kinds[d % _NODE_DOFS]}" for d in free)
    return _Mesh(nodes, section, t, labels)


def _element_dofs(e: int) -> NDArray[np.intp]:
    a, b = _NODE_DOFS * e, _NODE_DOFS * (e + 1)
    return np.array([a, a + 1, b, b + 1, a + 2, b + 2], dtype=np.intp)


def _bases(geometry: BeamGeometry, mesh: _Mesh) -> dict[str, dict[str, NDArray[np.float64]]]:
    """Reduced basis matrices ``dA/dtheta_p`` of ``M``, ``K``, ``C`` per parameter name (end springs not included)."""
    n_full = mesh.transform.shape[0]
    target = {
        "mass_per_length": "M",
        "rotary_inertia": "M",
        "bending_stiffness": "K",
        "shear_stiffness": "K",
        "viscous_damping": "C",
    }
    full: dict[str, dict[str, NDArray[np.float64]]] = {"M": {}, "K": {}, "C": {}}
    for e in range(mesh.nodes.size - 1):
        mats = element_matrices(float(mesh.nodes[e + 1] - mesh.nodes[e]))
        idx = _element_dofs(e)
        for prop, name in geometry.sections[mesh.section[e]].names.items():
            part = full[target[prop]].setdefault(name, np.zeros((n_full, n_full)))
            part[np.ix_(idx, idx)] += mats[prop]
    t = mesh.transform
    return {m: {name: t.T @ a @ t for name, a in parts.items()} for m, parts in full.items()}


def _w_row(geometry: BeamGeometry, mesh: _Mesh, x: float) -> NDArray[np.float64]:
    """Row ``r`` with ``w(x) = r q`` (reduced dofs): the element's shape functions at ``x``."""
    e = int(np.clip(np.searchsorted(mesh.nodes, x, side="right") - 1, 0, mesh.nodes.size - 2))
    h = float(mesh.nodes[e + 1] - mesh.nodes[e])
    n, _, _, lin, _ = _shapes(np.array([(x - mesh.nodes[e]) / h]), h)
    row = np.zeros(mesh.transform.shape[0])
    row[_element_dofs(e)] = np.r_[n[0], lin[0]]
    row[np.abs(row) < 1e-14] = 0.0
    return np.asarray(row @ mesh.transform)


def _end_springs(geometry: BeamGeometry, mesh: _Mesh) -> dict[str, NDArray[np.float64]]:
    """``K`` parts of the elastic ends' springs, per parameter name."""
    out: dict[str, NDArray[np.float64]] = {}
    n = mesh.transform.shape[1]
    for node, end in zip((0, mesh.nodes.size - 1), geometry.ends, strict=True):
        for spring, name in end.springs.items():
            if spring == "translational":
                g = _w_row(geometry, mesh, float(mesh.nodes[node]))
            else:
                g = mesh.transform[_NODE_DOFS * node + 1]
            out[name] = out.get(name, np.zeros((n, n))) + np.outer(g, g)
    return out


# --------------------------------------------------------------------------- assembly


def _copies(geometry: BeamGeometry) -> int:
    return len(geometry.roving) if geometry.layout == "roving_accelerometer" else 1


def _in_copy(row: NDArray[np.float64], copy: int, n_copies: int) -> NDArray[np.float64]:
    out = np.zeros((n_copies, row.size))
    out[copy] = row
    return out.ravel()


def _point_rows_of(geometry: BeamGeometry, mesh: _Mesh) -> Any:
    """``point_rows(ref, path) -> (3, n_dof)``: x, y, z displacement of a point of the beam's axis."""
    n_copies = _copies(geometry)
    axis = _AXES.index(geometry.direction)
    roving = geometry.layout == "roving_accelerometer"  # its measurement points, one copy of the beam per FRF
    sensors = {f"sensor@{p}": j for j, p in enumerate(geometry.roving)} if roving else {}

    def rows_of(w: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.zeros((3, w.size))
        out[axis] = w
        return out

    def point_rows(ref: Any, path: str) -> NDArray[np.float64]:
        if isinstance(ref, str) and ref in sensors:
            p = geometry.roving[sensors[ref]]
            return rows_of(_in_copy(_w_row(geometry, mesh, geometry.points[p]), sensors[ref], n_copies))
        if isinstance(ref, str):
            if ref not in geometry.points:
                raise ModelError(f"{path}: unknown point {ref!r}, expected one of {[*geometry.points, *sensors]}")
            x = geometry.points[ref]
        elif isinstance(ref, Mapping) and set(ref) == {"at"}:
            x = _number(ref["at"], f"{path}.at")
            if not 0.0 <= x <= geometry.length:
                raise ModelError(f"{path}.at: {x:g} m is off the beam [0, {geometry.length:g}] m")
        else:
            raise ModelError(f"{path}: expected a point name or {{at = x}} (m along the beam), got {ref!r}")
        if n_copies > 1:
            raise ModelError(
                f"{path}: with layout 'roving_accelerometer' the model holds one copy of the beam per FRF; a term at "
                f"{ref!r} would tie them together (attach it at a measurement point 'sensor@...' or make it an end)"
            )
        return rows_of(_w_row(geometry, mesh, x))

    return point_rows


def _linear(name: str, parts: Mapping[str, NDArray[np.float64]], n_copies: int, n: int) -> LinearMatrix:
    names = tuple(parts)
    eye = np.eye(n_copies)
    basis = np.array([np.kron(eye, parts[p]) for p in names]) if names else np.zeros((0, n, n))
    if name == "C" and not names:
        # no dashpot: C = 0 as one rank-one factor that no parameter weighs (the modal route needs a factored C
        # of rank >= 1; its Woodbury term is then exactly zero)
        factor = np.zeros((1, n))
        factor[0, 0] = 1.0
        return LinearMatrix("C", (), basis, factors=factor, weights=np.zeros((0, 1)))
    return LinearMatrix(name, names, basis)


def _channels(geometry: BeamGeometry, mesh: _Mesh) -> tuple[tuple[Channel, ...], Channel, NDArray[np.float64]]:
    """Output channels, the drive channel and the output map (reciprocal for a roving hammer)."""
    n_copies = _copies(geometry)
    axis = np.eye(3)[_AXES.index(geometry.direction)]
    node = {p: i + 1 for i, p in enumerate(geometry.points)}
    outputs, rows = [], []
    for j, p in enumerate(geometry.roving):
        x = geometry.points[p]
        body = f"beam@{p}" if n_copies > 1 else "beam"
        outputs.append(Channel(f"{p}.{geometry.direction}", body, np.array([x, 0.0, 0.0]), axis, node[p]))
        rows.append(_in_copy(_w_row(geometry, mesh, x), j if n_copies > 1 else 0, n_copies))
    x0 = geometry.points[geometry.fixed_point]
    drive = Channel("drive", "beam", np.array([x0, 0.0, 0.0]), axis, len(node) + 1)
    return tuple(outputs), drive, np.array(rows)


def assemble(spec: ModelSpec) -> Structure:
    """``M``, ``K``, ``C``, the outputs, the input and the point map of the beam (module docstring)."""
    g: BeamGeometry = spec.geometry
    mesh = _mesh(g)
    n_copies = _copies(g)
    n1 = mesh.transform.shape[1]
    n = n1 * n_copies
    bases = _bases(g, mesh)
    springs = _end_springs(g, mesh)
    for name, part in springs.items():
        bases["K"][name] = bases["K"].get(name, np.zeros((n1, n1))) + part
    matrices = tuple(_linear(m, bases[m], n_copies, n) for m in ("M", "K", "C"))
    outputs, drive, output_map = _channels(g, mesh)
    w_drive = _w_row(g, mesh, g.points[g.fixed_point])
    input_vector = np.tile(w_drive, n_copies)
    labels = mesh.labels if n_copies == 1 else tuple(f"{p}:{d}" for p in g.roving for d in mesh.labels)
    if g.layout == "roving_hammer":
        measurement: tuple[str, ...] = (g.fixed_point,)
    elif g.layout == "fixed":
        measurement = g.roving
    else:
        measurement = tuple(f"sensor@{p}" for p in g.roving)
    names = (*g.points, *(m for m in measurement if m not in g.points))
    return Structure(
        matrices=matrices,
        outputs=outputs,
        output_map=output_map,
        input_vector=input_vector,
        drive=drive,
        dof_labels=labels,
        point_rows=_point_rows_of(g, mesh),
        point_names=names,
        measurement_points=measurement,
    )


def nodes(spec: ModelSpec) -> NDArray[np.float64]:
    """Positions (m) of the mesh's nodes along the beam (for convergence studies and plots)."""
    return _mesh(spec.geometry).nodes.copy()


# --------------------------------------------------------------------------- candidate physics for diagnose


def structure_mass(model: Any) -> float:
    """The beam's mass (kg) at the nominal parameters: ``sum rho_A (section length)`` (terms not included).

    Scales the prior of diagnose's ``sensor_mass`` candidate
    (:func:`bayespelvis.diagnose.candidates.sensor_mass_upper`).

    Parameters
    ----------
    model : PelvisModel
        A model of the beam family.

    Returns
    -------
    float
    """
    g: BeamGeometry = model.spec.geometry
    space = model.parameters
    return float(sum(space.nominal[space.index(s.names["mass_per_length"])] * (s.end - s.start) for s in g.sections))


def candidates(model: Any) -> list[dict[str, Any]]:
    """The beam's own candidate physics for ``diagnose``: model-file fragments with a physical prior.

    ``rotary_inertia``: a Euler-Bernoulli beam without rotary inertia gains one,
    ``rho_I`` on every section (``M += rho_I int w'^2``). To first order in
    ``(r / L)^2`` (``r`` the radius of gyration of the section) shear deformation
    lowers the bending frequencies as a rotary inertia ``rho_A r^2 E / (k G)``
    does (Timoshenko 1921; about 3 times the section's own rotary inertia for a
    metal), so the tested parameter is the *effective* rotary inertia of both
    effects; the shear stiffness itself has its null at infinity and is not
    screened (refit the Timoshenko model, ``shear_stiffness`` + ``rotary_inertia``,
    once this candidate is found). Prior: uniform from 0 to ``rho_A L^2 / 400``
    (``4 rho_A r^2`` with the factor 4 of shear: ``r / L`` up to 1/40; without
    shear, 1/20), ``rho_A`` the largest nominal mass per length.

    Parameters
    ----------
    model : PelvisModel
        A model of the beam family.

    Returns
    -------
    list of dict
        Keyword arguments of :class:`bayespelvis.diagnose.candidates.SubCandidate`.
    """
    g: BeamGeometry = model.spec.geometry
    if g.rotary or g.shear:
        return []
    raw = model.spec.raw["geometry"]
    name = "rho_I_eff"
    space = model.parameters
    rho_a = max(float(space.nominal[space.index(s.names["mass_per_length"])]) for s in g.sections)
    upper = rho_a * g.length**2 / 400.0
    if "sections" in raw:
        geometry = {**raw, "sections": [{**s, "rotary_inertia": name} for s in raw["sections"]]}
    else:
        geometry = {**raw, "rotary_inertia": name}
    prior = {"distribution": "uniform", "lower": 0.0, "upper": upper}
    fragment = {
        "geometry": geometry,
        "parameters": {name: {"value": upper / 20.0, "unit": "kg m", "prior": prior}},
    }
    label = "effective: rotary inertia and shear, first order in (r/L)^2"
    return [
        {
            "family": "rotary_inertia",
            "label": label,
            "fragment": fragment,
            "parameter": name,
            "null_value": 0.0,
            "one_sided": True,
        }
    ]
