"""Reconstruction of the unpublished pelvis geometry from the paper's Tables 3 and 4 (issue 15).

Run: ``.venv/bin/python analysis/reconstruct_geometry.py [--out DIR] [--starts N] [--workers N] [--seed S]``.

The paper prints 252 modal numbers (Table 3: 18 frequencies, Table 4: 18 damping ratios, 7 cases) to 0.01 Hz
and 0.01 %; its geometry is not published. This script asks how well any geometry of the model class of
``models/pelvis.toml`` (3 rigid bones, 12 ligament springs, 8 joint dashpots, left-right mirror symmetry,
Table 1 parameters) can reproduce them:

1. **Targets.** Each printed number ``v`` stands for the interval ``v +- 0.005`` (a uniform rounding error of
   half the last digit). A model value is *within print* when it lies in that interval; the residual of one
   entry is its distance to the value in units of the half digit, ``r = (x - v) / 0.005``, so within print is
   ``|r| <= 1``. Added as a guide: the case-1 damping of each mode implied by the ``f_c = 1`` columns
   (:func:`implied_case1_damping`; ``zeta(case) = a_r zeta_1 / sqrt(b_r)`` for proportional damping, Eqs. 2-3
   seen through Eqs. 9-15, which fixes the low modes' ``zeta_1`` up to 47 times more finely than its digits).
2. **Search.** The 66 numbers of :data:`FIELDS` (centres of gravity, radii of gyration, ligament attachment
   points, dashpot points and directions) within :func:`bounds`, fitted from Latin-hypercube starts by
   ``scipy.optimize.least_squares`` on a dead-zone residual (zero inside the printed interval, so a fit that
   reaches print stops improving there, plus a small quadratic term that keeps the problem well posed): case 1
   first (cheap), then the best and the shared geometry on all 7 cases (:func:`search`).
3. **Bound.** At the shared and the best geometry's mode shapes: whether any layout of the paper's 8 dashpots
   (3 per sacroiliac joint with their mirrors, 2 in the symphysis) gives modes 1-6 first-order damping within
   the interval the ``f_c`` columns imply (:func:`damping_bound`: a numerical separating-hyperplane
   certificate), with the exact dashpot-only fit, the damping-only fit and sampled geometries as checks.

Writes ``reconstruct_geometry.json`` (both geometries' errors per table entry and per case, the bound and the
checks, the best geometry's numbers) and one file per fit (``starts/``, kept: a rerun resumes) into ``--out``.
See ``docs/geometry.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
import warnings
from collections.abc import Callable, Sequence
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bayespelvis._threads import apply_blas_policy
from bayespelvis.errors import BayespelvisError, ConvergenceWarning
from bayespelvis.frf.modal_damping import undamped_modes
from bayespelvis.io.files import atomic_output
from bayespelvis.modal.fixed_point import fixed_point_modes
from bayespelvis.model.assembly import build_model
from bayespelvis.model.cases import CASES
from bayespelvis.model.families import pelvis
from bayespelvis.model.families.pelvis import LIGAMENTS, Dashpot, Geometry
from bayespelvis.model.paper import paper_tables, table3_frequencies_hz, table4_percent
from bayespelvis.model.spec import ModelSpec, load_model
from bayespelvis.update.search import latin_hypercube

#: Cases of Table 2, in table column order.
ALL_CASES: tuple[int, ...] = tuple(sorted(CASES))
#: Half the printed last digit of Tables 3 (Hz) and 4 (%).
HALF_DIGIT = 0.005
#: Relative tolerance of the first-order relation between the f_c columns and the case-1 damping.
IMPLIED_RTOL = 0.03
#: Weight of the quadratic term beside the dead-zone residual.
QUADRATIC_WEIGHT = 0.05
#: Anatomical bounds: attachment and dashpot points within this of the shared reconstruction, per coordinate (m).
POINT_BOX_M = 0.02
#: Centres of gravity within this of the shared reconstruction, per coordinate (m).
CG_BOX_M = 0.01
#: Radii of gyration within this fraction of the shared reconstruction's.
GYRATION_RTOL = 0.25
#: The neighbourhood of the shared geometry that half the starts are drawn from (fraction of the box).
NEAR_FRACTION = 0.3
#: Left-side points stay at least this far left of the mid-sagittal plane (m).
MIDPLANE_GAP_M = 0.001


# --------------------------------------------------------------------------- parametrisation


def _fields() -> tuple[tuple[str, str], ...]:
    """(name, kind) of the 66 geometry numbers; kind is ``point``, ``cg``, ``gyration`` or ``angle``."""
    out: list[tuple[str, str]] = [(f"cg.ilium_L.{a}", "cg") for a in "xyz"]
    out += [(f"cg.sacrum.{a}", "cg") for a in "yz"]
    out += [(f"gyration.{b}.{a}", "gyration") for b in ("ilium", "sacrum") for a in "xyz"]
    for lig in LIGAMENTS:
        out += [(f"springs.{lig}.{end}.{a}", "point") for end in ("ilium", "sacrum") for a in "xyz"]
    out += [(f"symphysis_horizontal.ilium_L.{a}", "point") for a in "yz"]
    out += [(f"symphysis_vertical.{end}.{a}", "point") for end in ("ilium_L", "ilium_R") for a in "yz"]
    for i in range(3):
        out += [(f"dashpots.sacroiliac_L[{i}].point.{a}", "point") for a in "xyz"]
        out += [(f"dashpots.sacroiliac_L[{i}].direction.{a}", "angle") for a in ("azimuth", "elevation")]
    for i in range(2):
        out += [(f"dashpots.symphysis[{i}].point.{a}", "point") for a in "yz"]
    return tuple(out)


#: The geometry numbers the search varies (name, kind), in vector order.
FIELDS: tuple[tuple[str, str], ...] = _fields()


def _angles(d: NDArray[np.float64]) -> tuple[float, float]:
    d = d / np.linalg.norm(d)
    return float(np.arctan2(d[1], d[0])), float(np.arcsin(np.clip(d[2], -1.0, 1.0)))


def _direction(azimuth: float, elevation: float) -> NDArray[np.float64]:
    return np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])


def to_vector(g: Geometry) -> NDArray[np.float64]:
    """The 66 numbers of :data:`FIELDS` of a geometry (m, and rad for directions)."""
    x: list[float] = [*g.cg_ilium, *g.cg_sacrum[1:], *g.gyration_ilium, *g.gyration_sacrum]
    for lig in LIGAMENTS:
        a, b = g.springs[lig]
        x += [*a, *b]
    x += list(g.symphysis_springs["symphysis_horizontal"][0][1:])
    v_l, v_r = g.symphysis_springs["symphysis_vertical"]
    x += [*v_l[1:], *v_r[1:]]
    for d in g.dashpots_sacroiliac:
        x += [*d.point, *_angles(d.direction)]
    for d in g.dashpots_symphysis:
        x += list(d.point[1:])
    return np.array(x)


def to_geometry(x: Sequence[float], base: Geometry) -> Geometry:
    """``base`` with the 66 numbers of :data:`FIELDS` replaced by ``x`` (measurement points and drive kept)."""
    x = np.asarray(x, dtype=float)
    it = iter(x)

    def take(n: int) -> NDArray[np.float64]:
        return np.array([next(it) for _ in range(n)])

    cg_ilium = take(3)
    cg_sacrum = np.r_[base.cg_sacrum[0], take(2)]
    gyr_ilium, gyr_sacrum = take(3), take(3)
    springs = {lig: (take(3), take(3)) for lig in LIGAMENTS}
    hl = np.r_[base.symphysis_springs["symphysis_horizontal"][0][0], take(2)]
    vl = np.r_[base.symphysis_springs["symphysis_vertical"][0][0], take(2)]
    vr = np.r_[base.symphysis_springs["symphysis_vertical"][1][0], take(2)]
    symphysis = {"symphysis_horizontal": (hl, hl * np.array([-1.0, 1.0, 1.0])), "symphysis_vertical": (vl, vr)}
    sacroiliac = []
    for _ in base.dashpots_sacroiliac:
        p, (az, el) = take(3), take(2)
        sacroiliac.append(Dashpot(point=p, direction=_direction(az, el)))
    sym = tuple(
        Dashpot(point=np.r_[d.point[0], take(2)], direction=d.direction.copy()) for d in base.dashpots_symphysis
    )
    return dataclasses.replace(
        base,
        cg_ilium=cg_ilium,
        cg_sacrum=cg_sacrum,
        gyration_ilium=gyr_ilium,
        gyration_sacrum=gyr_sacrum,
        springs=springs,
        symphysis_springs=symphysis,
        dashpots_sacroiliac=tuple(sacroiliac),
        dashpots_symphysis=sym,
    )


def bounds(x0: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The search box about the shared reconstruction ``x0`` (the module's constants state it)."""
    lo, hi = np.empty_like(x0), np.empty_like(x0)
    for i, (name, kind) in enumerate(FIELDS):
        if kind == "angle":
            half = np.pi if name.endswith("azimuth") else 0.5 * np.pi
            centre = x0[i] if name.endswith("azimuth") else 0.0
            lo[i], hi[i] = centre - half, centre + half
        elif kind == "gyration":
            lo[i], hi[i] = x0[i] * (1.0 - GYRATION_RTOL), x0[i] * (1.0 + GYRATION_RTOL)
        else:
            box = CG_BOX_M if kind == "cg" else POINT_BOX_M
            lo[i], hi[i] = x0[i] - box, x0[i] + box
            if name.endswith(".x") and "symphysis" not in name and x0[i] > 0:
                lo[i] = max(lo[i], MIDPLANE_GAP_M)
    return lo, hi


# --------------------------------------------------------------------------- tables


def model_tables(
    spec: ModelSpec, g: Geometry, cases: Sequence[int] = ALL_CASES
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Tables 3 (Hz) and 4 (%) of geometry ``g`` with the file's parameters, (18, n_cases) each.

    The paper's fixed-point solver (Eqs. 9-15) at each case of Table 2 (``cases``, 1-based); NaN where the
    geometry or the solver fails (coincident spring ends, a singular pencil) or a mode does not converge.
    """
    f = np.full((18, len(cases)), np.nan)
    z = np.full_like(f, np.nan)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # an unconverged mode is NaN below
        try:
            model = build_model(dataclasses.replace(spec, geometry=g))
        except (BayespelvisError, np.linalg.LinAlgError, ValueError):
            return f, z
        for j, case in enumerate(cases):
            try:
                r = fixed_point_modes(model, CASES[case].theta(model))
            except (BayespelvisError, np.linalg.LinAlgError, ValueError):
                continue
            f[:, j] = np.where(r.converged, r.frequency_hz, np.nan)
            z[:, j] = np.where(r.converged, 100.0 * r.damping_ratio, np.nan)
    return f, z


#: The ``f_c = 1`` columns of Table 2 (cases 3: f_k = 0, and 7: f_k = 1), 0-based.
FC_COLUMNS = (2, 6)


def _gain(f: NDArray[np.float64]) -> NDArray[np.float64]:
    """``zeta(case) / zeta_1`` of proportional damping at the frequencies ``f`` (18, 7), columns :data:`FC_COLUMNS`.

    The frozen pencil of Eqs. 9-10 is ``M, a_r C, b_r K`` with ``a_r = 1 + f_c omega_max / (4 omega_r)`` (Eq. 2)
    and ``b_r = 1 + f_k omega_r / (4 omega_max)`` (Eq. 3), ``omega_r`` the case's converged damped frequency
    ``|Im lambda_r|`` (Table 3, or a model's own): the damping ratio
    (Eq. 15) of proportional damping is ``a_r zeta_1 / sqrt(b_r)``.
    """
    f_max = float(paper_tables()["f_max_hz"])
    cols = list(FC_COLUMNS)
    f_c = np.array([CASES[c + 1].f_c for c in cols])
    f_k = np.array([CASES[c + 1].f_k for c in cols])
    fr = f[:, cols]
    return np.asarray((1.0 + f_c * f_max / (4.0 * fr)) / np.sqrt(1.0 + f_k * fr / (4.0 * f_max)))


def implied_case1_damping() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Case-1 damping (%) of each mode implied by the ``f_c = 1`` columns (cases 3, 7), and its tolerance.

    ``zeta_1 = zeta(case) / gain`` (:func:`_gain`, the printed frequencies) averaged over the two columns; the
    tolerance is the rounding of the printed ``zeta(case)`` carried through, plus :data:`IMPLIED_RTOL` of the value.
    The search's guide; :func:`implied_interval` is the bound's.
    """
    gain = _gain(table3_frequencies_hz())
    implied = (table4_percent()[:, list(FC_COLUMNS)] / gain).mean(axis=1)
    tol = HALF_DIGIT / gain.mean(axis=1) + IMPLIED_RTOL * implied
    return implied, tol


def implied_interval(
    deviation_min: NDArray[np.float64], deviation_max: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Interval (%) of the first-order case-1 damping that gives the printed ``f_c = 1`` columns, per mode (18,).

    The exact ``zeta(case) = gain zeta_1 (1 + delta)`` with the layout's deviation ``delta`` in
    ``[deviation_min, deviation_max]`` (:func:`first_order_deviation`; the interval is widened to contain 0) must
    lie within the printed value +- 0.005, with the gain taken at the printed frequency +- 0.005 Hz (Table 3's
    rounding): ``zeta_1`` in ``[(v - 0.005) / (gain_max (1 + d_max)), (v + 0.005) / (gain_min (1 + d_min))]``,
    intersected over cases 3 and 7. Empty (``hi <= lo``) when no ``zeta_1`` gives both columns.
    """
    f3 = table3_frequencies_hz()
    gain_max, gain_min = _gain(f3 - HALF_DIGIT), _gain(f3 + HALF_DIGIT)  # the gain falls with the frequency
    v = table4_percent()[:, list(FC_COLUMNS)]
    d_min = np.minimum(np.asarray(deviation_min, dtype=float), 0.0)
    d_max = np.maximum(np.zeros(len(v)) if deviation_max is None else np.asarray(deviation_max, dtype=float), 0.0)
    lo = ((v - HALF_DIGIT) / (gain_max * (1.0 + d_max)[:, None])).max(axis=1)
    hi = ((v + HALF_DIGIT) / (gain_min * (1.0 + d_min)[:, None])).min(axis=1)
    return lo, hi


def first_order_deviation(f: NDArray[np.float64], z: NDArray[np.float64]) -> NDArray[np.float64]:
    """A model's own ``zeta(case) / (gain zeta_1) - 1`` per mode and ``f_c = 1`` column (18, 2), from its tables
    (:func:`model_tables`, all cases; :func:`_gain` at its own frequencies). Zero for proportional damping."""
    return np.asarray(z[:, list(FC_COLUMNS)] / (_gain(f) * z[:, [0]]) - 1.0)


def residuals(f: NDArray[np.float64], z: NDArray[np.float64], cases: Sequence[int] = ALL_CASES) -> NDArray[np.float64]:
    """Signed errors of the model tables of ``cases`` in half digits (Table 3, then Table 4, each (18, n_cases)
    row-major), then those of the case-1 damping against the implied one (18) in units of its tolerance.

    ``cases`` must start with case 1.
    """
    cols = [c - 1 for c in cases]
    f3, z4 = table3_frequencies_hz()[:, cols], table4_percent()[:, cols]
    implied, tol = implied_case1_damping()
    return np.concatenate([((f - f3) / HALF_DIGIT).ravel(), ((z - z4) / HALF_DIGIT).ravel(), (z[:, 0] - implied) / tol])


def dead_zone(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Least-squares residual that is zero within print (``|r| <= 1``), plus the small quadratic term."""
    r = np.where(np.isfinite(r), r, 1e3)
    return np.concatenate([np.sign(r) * np.maximum(np.abs(r) - 1.0, 0.0), QUADRATIC_WEIGHT * r])


def objective(
    spec: ModelSpec, base: Geometry, cases: Sequence[int] = ALL_CASES
) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """The search's residual vector of the 66 numbers (:func:`dead_zone` of :func:`residuals`)."""

    def fun(x: NDArray[np.float64]) -> NDArray[np.float64]:
        f, z = model_tables(spec, to_geometry(x, base), cases)
        return dead_zone(residuals(f, z, cases))

    return fun


# --------------------------------------------------------------------------- dashpot bound

#: Geometries of the whole box at which the report checks the bound, whatever their frequencies.
SAMPLED_GEOMETRIES = 40
#: Largest first-order deviation of a low mode at which a sampled geometry's bound is computed.
DEVIATION_MAX = 0.2
#: Random dashpot layouts over which :func:`deviation_range` measures the first order's deviation.
LAYOUTS = 40
#: Modes whose damping the bound examines (the near-rigid modes on the grounding springs, 1-6).
LOW_MODES = 6


@dataclasses.dataclass(frozen=True)
class JointField:
    """Relative displacement of a joint's two bodies in the low modes, as a function of the point.

    ``u_r(p) = A_r @ [1, p]`` (3,) is the displacement of body A minus body B at point ``p`` in mass-normalised
    undamped mode r, affine in ``p`` (rigid bodies); ``A`` is (n_modes, 3, 4). ``scale[r] = c / (2 omega_r)``
    turns ``(n . u_r)^2`` into the first-order modal damping ratio one dashpot of direction ``n`` adds.
    ``mirrored`` holds the field of the mirror joint (its dashpot at ``(-p_x, p_y, p_z)``, direction mirrored),
    which adds to the same dashpot; ``None`` for the symphysis.
    """

    fields: NDArray[np.float64]
    mirrored: NDArray[np.float64] | None
    scale: NDArray[np.float64]

    def matrices(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n_points, n_modes, 3, 3): ``scale_r (u_r u_r^T + P u'_r u'_r^T P)`` at each of the points (n_points, 3)."""
        ph = np.concatenate([np.ones((len(p), 1)), p], axis=1)
        u = np.einsum("rik,nk->nri", self.fields, ph)
        out = np.einsum("nri,nrj->nrij", u, u)
        if self.mirrored is not None:
            pm = ph * np.array([1.0, -1.0, 1.0, 1.0])
            um = np.einsum("rik,nk->nri", self.mirrored, pm) * np.array([-1.0, 1.0, 1.0])
            out = out + np.einsum("nri,nrj->nrij", um, um)
        return out * self.scale[None, :, None, None]

    def restrict(self, modes: Sequence[int]) -> JointField:
        """The field of the low modes ``modes`` (0-based) only."""
        idx = list(modes)
        mirrored = None if self.mirrored is None else self.mirrored[idx]
        return JointField(self.fields[idx], mirrored, self.scale[idx])


def _low_modes(spec: ModelSpec, g: Geometry) -> tuple[Any, NDArray[np.float64], NDArray[np.float64]]:
    """The model of ``g``, and the omega (rad/s) and mass-normalised undamped shapes (18, 6) of modes 1-6 (case 1)."""
    model = build_model(dataclasses.replace(spec, geometry=g))
    w2, phi = (a[0] for a in undamped_modes(model, CASES[1].theta(model)[None]))
    return model, np.sqrt(w2[:LOW_MODES]), phi[:, :LOW_MODES]


def low_mode_damping(spec: ModelSpec, g: Geometry) -> NDArray[np.float64]:
    """First-order case-1 damping (%) of modes 1-6, ``100 phi_r^T C phi_r / (2 omega_r)``."""
    model, omega, phi = _low_modes(spec, g)
    c = model.matrix("C", CASES[1].theta(model))
    return np.asarray(100.0 * np.einsum("ir,ij,jr->r", phi, c, phi) / (2.0 * omega))


def _joint_fields(spec: ModelSpec, g: Geometry) -> tuple[JointField, JointField, NDArray[np.float64]]:
    """The sacroiliac (with its mirror) and symphysis fields of the low modes, and the modes' omega (rad/s)."""
    _, omega, phi = _low_modes(spec, g)
    point_rows = pelvis.assemble(dataclasses.replace(spec, geometry=g)).point_rows

    def field(a: str, b: str) -> NDArray[np.float64]:
        # u(p) is affine in p: evaluate at the origin and the unit points
        def u(p: NDArray[np.float64]) -> NDArray[np.float64]:
            at = [float(v) for v in p]
            rows = point_rows({"body": a, "at": at}, "bound") - point_rows({"body": b, "at": at}, "bound")
            return np.asarray(rows @ phi)  # (3, modes)

        u0 = u(np.zeros(3))
        cols = [u(e) - u0 for e in np.eye(3)]
        return np.stack([u0, *cols], axis=-1).transpose(1, 0, 2)  # (modes, 3, 4)

    values = {p.name: p.value for p in spec.parameters}
    if values["c_s_L"] != values["c_s_R"]:
        raise ValueError("the bound assumes the mirror symmetry of Table 1: c_s_L = c_s_R")
    si = JointField(field("ilium_L", "sacrum"), field("ilium_R", "sacrum"), values["c_s_L"] / (2.0 * omega))
    sym = JointField(field("ilium_L", "ilium_R"), None, values["c_p"] / (2.0 * omega))
    return si, sym, omega


def _sphere(n: int) -> NDArray[np.float64]:
    """``n`` unit vectors of a Fibonacci lattice on the half sphere (a direction and its opposite are one dashpot)."""
    k = np.arange(n) + 0.5
    z = k / n
    phi = np.pi * (1.0 + 5.0**0.5) * k
    r = np.sqrt(1.0 - z**2)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _box_grid(lo: NDArray[np.float64], hi: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    axes = [np.linspace(a, b, n) if b > a else np.array([a]) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _columns(joint: JointField, points: NDArray[np.float64], directions: NDArray[np.float64]) -> NDArray[np.float64]:
    """First-order damping (fraction) one dashpot adds to each low mode, (n_points * n_directions, n_modes)."""
    mats = joint.matrices(points)
    return np.einsum("di,nrij,dj->ndr", directions, mats, directions).reshape(-1, mats.shape[1])


def _support(
    joint: JointField, y: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]
) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """``max over p in [lo, hi], |n| = 1 of sum_r y_r (first-order damping of mode r)``: a grid, then local refinement.

    The inner maximum over ``n`` is the largest eigenvalue of ``sum_r y_r scale_r U_r(p)``; the outer one over
    the box is found on an 11-point grid per axis and polished by L-BFGS-B from the 5 best grid points.
    Returns the maximum, its point and its direction.
    """
    from scipy.optimize import minimize

    def lam(p: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        w, v = np.linalg.eigh(np.einsum("r,rij->ij", y, joint.matrices(p[None, :])[0]))
        return float(w[-1]), v[:, -1]

    grid = _box_grid(lo, hi, 11)
    mats = np.einsum("r,nrij->nij", y, joint.matrices(grid))
    top = np.linalg.eigvalsh(mats)[:, -1]
    best_p, best = grid[int(np.argmax(top))], float(top.max())
    free = hi > lo
    for i in np.argsort(top)[-5:]:

        def neg(q: NDArray[np.float64], base: NDArray[np.float64] = grid[i]) -> float:
            p = base.copy()
            p[free] = q
            return -lam(p)[0]

        res = minimize(neg, grid[i][free], method="L-BFGS-B", bounds=list(zip(lo[free], hi[free], strict=True)))
        if -res.fun > best:
            best_p = grid[i].copy()
            best_p[free] = res.x
            best = -float(res.fun)
    return best, best_p, lam(best_p)[1]


@dataclasses.dataclass(frozen=True)
class Separation:
    """A certificate that no dashpot layout gives the low modes their target damping, or its absence.

    For weights ``y`` (one per mode, ``sum |y| = 1``, in units of each mode's tolerance) every layout of
    ``n_si`` sacroiliac dashpots (each with its mirror) and ``n_sym`` symphysis dashpots gives
    ``y . zeta / tol <= n_si alpha + n_sym beta``, where ``alpha`` (``beta``) is the largest ``y . zeta / tol`` one
    dashpot anywhere in its region adds; every damping vector within the targets' tolerance has
    ``y . zeta / tol >= y . target / tol - 1``. ``margin`` is the difference: when it is positive no layout
    reaches the targets (at first order in the damping, for the geometry's mode shapes).
    """

    margin: float
    weights: NDArray[np.float64]
    alpha: float
    beta: float
    rounds: int


def separation(
    si: JointField,
    sym: JointField,
    target: NDArray[np.float64],
    tol: NDArray[np.float64],
    boxes: tuple[tuple[NDArray[np.float64], NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]],
    counts: tuple[int, int] = (3, 2),
    max_rounds: int = 60,
) -> Separation:
    """The best separating weights of the targets from the damping any layout of the dashpots can give.

    A linear programme over a dictionary of single dashpots (grid points times directions) gives weights and
    per-dashpot maxima; the maxima are then recomputed over the continuous regions (:func:`_support`) and the
    dashpot that attains them added to the dictionary, until they agree (cutting planes). The returned margin
    uses the continuous maxima, so a positive margin is a certificate, not a dictionary artefact.

    Parameters
    ----------
    si, sym : JointField
        Sacroiliac (with mirror) and symphysis fields of the modes examined.
    target, tol : (n_modes,) ndarray
        Target first-order damping ratios (fractions) and their tolerances.
    boxes : ((lo, hi), (lo, hi))
        Regions (m) of the sacroiliac and symphysis dashpot points.
    counts : (int, int)
        Dashpots per sacroiliac joint, in the symphysis.
    """
    from scipy.optimize import linprog

    n = len(target)
    (si_lo, si_hi), (sy_lo, sy_hi) = boxes
    dirs = _sphere(48)
    cols = [_columns(si, _box_grid(si_lo, si_hi, 4), dirs) / tol, _columns(sym, _box_grid(sy_lo, sy_hi, 4), dirs) / tol]
    t = target / tol
    n_si, n_sym = counts
    margin_row = np.r_[-t + 1.0, t + 1.0, n_si, n_sym, 1.0]
    for rounds in range(1, max_rounds + 1):
        a_ub = np.vstack(
            [
                np.hstack([cols[0], -cols[0], -np.ones((len(cols[0]), 1)), np.zeros((len(cols[0]), 2))]),
                np.hstack(
                    [
                        cols[1],
                        -cols[1],
                        np.zeros((len(cols[1]), 1)),
                        -np.ones((len(cols[1]), 1)),
                        np.zeros((len(cols[1]), 1)),
                    ]
                ),
                margin_row[None, :],
            ]
        )
        res = linprog(
            np.r_[np.zeros(2 * n + 2), -1.0],
            A_ub=a_ub,
            b_ub=np.zeros(len(a_ub)),
            A_eq=np.r_[np.ones(2 * n), 0.0, 0.0, 0.0][None, :],
            b_eq=[1.0],
            bounds=[(0, None)] * (2 * n) + [(None, None)] * 3,
            method="highs",
        )
        if res.status != 0:
            raise RuntimeError(f"separation LP failed: {res.message}")
        y = res.x[:n] - res.x[n : 2 * n]
        alpha, p_a, n_a = _support(si, y / tol, si_lo, si_hi)
        beta, p_b, n_b = _support(sym, y / tol, sy_lo, sy_hi)
        gap = max(alpha - res.x[2 * n], beta - res.x[2 * n + 1])
        if gap <= 1e-6 * max(1.0, abs(alpha), abs(beta)) or rounds == max_rounds:
            break
        cols[0] = np.vstack([cols[0], _columns(si, p_a[None, :], n_a[None, :]) / tol])
        cols[1] = np.vstack([cols[1], _columns(sym, p_b[None, :], n_b[None, :]) / tol])
    margin = float(y @ t - np.abs(y).sum() - n_si * alpha - n_sym * beta)
    return Separation(margin, y, alpha, beta, rounds)


def dashpot_boxes(base: Geometry) -> Any:
    """Regions of the dashpot points: the bounding box of the search's boxes (sacroiliac), the symphysis plane."""
    p = np.array([d.point for d in base.dashpots_sacroiliac])
    s = np.array([d.point for d in base.dashpots_symphysis])
    si_lo = np.maximum(p.min(axis=0) - POINT_BOX_M, [MIDPLANE_GAP_M, -np.inf, -np.inf])
    si = (si_lo, p.max(axis=0) + POINT_BOX_M)
    sym = (np.r_[0.0, s.min(axis=0)[1:] - POINT_BOX_M], np.r_[0.0, s.max(axis=0)[1:] + POINT_BOX_M])
    return si, sym


def random_layout(base: Geometry, g: Geometry, rng: np.random.Generator) -> Geometry:
    """``g`` with its 5 dashpots at random points of :func:`dashpot_boxes` and random directions."""

    def draw(lo: NDArray[np.float64], hi: NDArray[np.float64]) -> Dashpot:
        n = rng.normal(size=3)
        return Dashpot(rng.uniform(lo, hi), n / np.linalg.norm(n))

    (si_lo, si_hi), (sy_lo, sy_hi) = dashpot_boxes(base)
    return dataclasses.replace(
        g,
        dashpots_sacroiliac=tuple(draw(si_lo, si_hi) for _ in g.dashpots_sacroiliac),
        dashpots_symphysis=tuple(draw(sy_lo, sy_hi) for _ in g.dashpots_symphysis),
    )


def deviation_range(
    spec: ModelSpec, base: Geometry, g: Geometry, rng: np.random.Generator, n_layouts: int = LAYOUTS
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range (min, max) (18,) of the first-order deviation over ``g``'s own (``n_layouts = 0``) or ``n_layouts``
    random dashpot layouts (exact tables of cases 1, 3, 7, both ``f_c = 1`` columns)."""
    cases = (1, *(c + 1 for c in FC_COLUMNS))
    found = []
    for layout in [g] if n_layouts == 0 else [random_layout(base, g, rng) for _ in range(n_layouts)]:
        f, z = model_tables(spec, layout, cases)
        full_f, full_z = np.full((18, 7), np.nan), np.full((18, 7), np.nan)
        full_f[:, [c - 1 for c in cases]], full_z[:, [c - 1 for c in cases]] = f, z
        found.append(first_order_deviation(full_f, full_z))
    d = np.array(found)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN modes (no tables): NaN, handled by the callers
        return np.nanmin(d, axis=(0, 2)), np.nanmax(d, axis=(0, 2))


def _margin_at(
    si: JointField,
    sym: JointField,
    boxes: Any,
    d_min: NDArray[np.float64],
    modes: Sequence[int],
    d_max: NDArray[np.float64] | None = None,
) -> Separation:
    """:func:`separation` of the interval :func:`implied_interval` of ``modes``; margin ``inf`` when it is empty."""
    lo, hi = implied_interval(d_min, d_max)
    idx = list(modes)
    t, e = (lo + hi)[idx] / 200.0, (hi - lo)[idx] / 200.0
    if not np.all(e > 0.0):  # cases 3 and 7 disagree for a mode: no zeta_1 gives both
        return Separation(float("inf"), np.full(len(idx), np.nan), np.nan, np.nan, 0)
    return separation(si.restrict(idx), sym.restrict(idx), t, e, boxes)


def _finite(x: float) -> float | None:
    """``x`` for JSON: ``None`` when not finite (an empty interval's margin)."""
    return float(x) if np.isfinite(x) else None


def tolerable_deviation(si: JointField, sym: JointField, boxes: Any, rtol: float = 0.02) -> float:
    """Largest uniform ``-delta`` (all six low modes) at which the six stay out of reach (bisection); 0 if none,
    0.5 meaning at least 0.5."""
    six = range(LOW_MODES)

    def out(d: float) -> bool:
        return _margin_at(si, sym, boxes, np.full(18, -d), six).margin > 0.0

    if not out(0.0):
        return 0.0
    lo, hi = 0.0, 0.5
    if out(hi):
        return hi
    while hi - lo > rtol * max(hi, 1e-3):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if out(mid) else (lo, mid)
    return lo


def damping_bound(spec: ModelSpec, base: Geometry, g: Geometry, rng: np.random.Generator) -> dict[str, Any]:
    """What the paper's 8 dashpots can give modes 1-6 at geometry ``g``'s mode shapes, against the f_c columns.

    * Per mode: the largest first-order damping any layout gives (all dashpots at the best point and direction
      for that mode alone).
    * Jointly, with the first order's deviation in ``[delta_own, 0]`` (``g``'s own layout's, measured): the
      separation margin (:func:`separation`) of the six modes' interval (:func:`implied_interval`), in units of
      its half-widths, its weights and the smallest sets of modes already out of reach.
    * The largest uniform deviation at which the six stay out of reach (:func:`tolerable_deviation`), against
      the range measured over :data:`LAYOUTS` random layouts at ``g``'s mode shapes.
    """
    si, sym, omega = _joint_fields(spec, g)
    boxes = dashpot_boxes(base)
    own, own_max = deviation_range(spec, base, g, rng, n_layouts=0)
    measured = deviation_range(spec, base, g, rng)
    lo, hi = implied_interval(own, own_max)
    capacity = []
    for r in range(LOW_MODES):
        one = np.eye(LOW_MODES)[r]
        capacity.append(3 * _support(si, one, *boxes[0])[0] + 2 * _support(sym, one, *boxes[1])[0])
    whole = _margin_at(si, sym, boxes, own, range(LOW_MODES), own_max)
    at_measured = _margin_at(si, sym, boxes, measured[0], range(LOW_MODES), measured[1])
    minimal: list[tuple[int, ...]] = []
    for k in range(1, LOW_MODES + 1):
        for sub in combinations(range(LOW_MODES), k):
            if any(set(m) <= set(sub) for m in minimal):
                continue
            if _margin_at(si, sym, boxes, own, sub, own_max).margin > 0.0:
                minimal.append(sub)
    return {
        "frequency_hz": (omega / (2.0 * np.pi)).tolist(),
        "own_deviation": [own[:LOW_MODES].tolist(), own_max[:LOW_MODES].tolist()],
        "interval_percent": [lo[:LOW_MODES].tolist(), hi[:LOW_MODES].tolist()],
        "capacity_percent": (100.0 * np.array(capacity)).tolist(),
        "margin_in_half_widths": _finite(whole.margin),
        "empty_interval": not np.isfinite(whole.margin),
        "margin_at_random_layout_range": _finite(at_measured.margin),
        "certificate_weights": whole.weights.tolist(),
        "unreachable": whole.margin > 0.0,
        "minimal_unreachable_mode_sets": [[m + 1 for m in sub] for sub in minimal],
        "tolerable_uniform_deviation": tolerable_deviation(si, sym, boxes),
        "random_layout_deviation_range": [measured[0][:LOW_MODES].tolist(), measured[1][:LOW_MODES].tolist()],
    }


def dashpot_only_exact_fit(
    spec: ModelSpec, base: Geometry, rng: np.random.Generator, n_starts: int = 6, max_nfev: int = 150
) -> dict[str, Any]:
    """The 19 dashpot numbers alone fitted to the exact damping of modes 1-6 in cases 1, 3 and 7 (the shared
    springs and inertia), from the shared layout and random starts: the nonlinear counter-check of the bound.

    Returns the worst error (half digits) of each fit's 18 damping values.
    """
    from scipy.optimize import least_squares

    x0 = to_vector(base)
    lo, hi = bounds(x0)
    idx = np.array([i for i, (name, _) in enumerate(FIELDS) if name.startswith("dashpots")])
    cases = (1, *(c + 1 for c in FC_COLUMNS))
    printed = table4_percent()[:LOW_MODES][:, [c - 1 for c in cases]]

    def fun(xd: NDArray[np.float64]) -> NDArray[np.float64]:
        x = x0.copy()
        x[idx] = xd
        _, z = model_tables(spec, to_geometry(x, base), cases)
        return dead_zone(((z[:LOW_MODES] - printed) / HALF_DIGIT).ravel())

    worst, status = [], []
    for xd in np.vstack([x0[idx], latin_hypercube(n_starts - 1, lo[idx], hi[idx], rng)]):
        res = least_squares(fun, xd, bounds=(lo[idx], hi[idx]), x_scale=(hi - lo)[idx] / 10.0, max_nfev=max_nfev)
        worst.append(float(np.max(np.abs(res.fun[: printed.size])) + 1.0))
        status.append(int(res.status))  # 0: the evaluation limit, > 0: converged
    return {"worst_half_digits": worst, "status": status, "max_nfev": max_nfev}


# --------------------------------------------------------------------------- search


def summary(f: NDArray[np.float64], z: NDArray[np.float64]) -> dict[str, Any]:
    """Errors of model tables against the printed ones: per case, worst entries, how many within print."""
    f3, z4 = table3_frequencies_hz(), table4_percent()
    df, dz = f - f3, z - z4
    inside = (np.abs(df) <= HALF_DIGIT) & (np.abs(dz) <= HALF_DIGIT)
    outside = [
        {"table": t, "mode": int(r) + 1, "case": int(c) + 1, "printed": float(p[r, c]), "model": float(m[r, c])}
        for t, d, p, m in (("3", df, f3, f), ("4", dz, z4, z))
        for r, c in zip(*np.nonzero(~(np.abs(d) <= HALF_DIGIT)), strict=True)
    ]
    return {
        "within_print": int(np.sum(np.abs(df) <= HALF_DIGIT) + np.sum(np.abs(dz) <= HALF_DIGIT)),
        "of": int(df.size + dz.size),
        "modes_all_within_print": int(np.sum(inside.all(axis=1))),
        "max_abs_freq_err_hz_per_case": np.nanmax(np.abs(df), axis=0).tolist(),
        "max_rel_freq_err_per_case": np.nanmax(np.abs(df) / f3, axis=0).tolist(),
        "max_abs_damping_err_pp_per_case": np.nanmax(np.abs(dz), axis=0).tolist(),
        "outside": sorted(outside, key=lambda e: -abs(e["model"] - e["printed"])),
    }


def local_fit(x0: NDArray[np.float64], max_nfev: int, cases: Sequence[int] = ALL_CASES) -> dict[str, Any]:
    """One trust-region fit of the 66 numbers from ``x0`` to the tables of ``cases``; its errors there."""
    from scipy.optimize import least_squares

    spec = load_model()
    base = spec.geometry
    lo, hi = bounds(to_vector(base))
    t0 = time.perf_counter()
    res = least_squares(
        objective(spec, base, cases),
        np.clip(x0, lo, hi),
        bounds=(lo, hi),
        x_scale=(hi - lo) / 10.0,
        max_nfev=max_nfev,
    )
    f, z = model_tables(spec, to_geometry(res.x, base), cases)
    r = residuals(f, z, cases)[: 2 * f.size]
    return {
        "cases": list(cases),
        "cost": float(res.cost),
        "nfev": int(res.nfev),
        "wall_s": time.perf_counter() - t0,
        "max_abs_residual_half_digits": float(np.nanmax(np.abs(r))),
        "within_print": int(np.sum(np.abs(r) <= 1.0)),
        "of": int(r.size),
        "x": res.x.tolist(),
    }


def _write(path: Path, obj: Any) -> None:
    """Write JSON atomically (a run interrupted or running twice leaves whole files only)."""
    with atomic_output(path, "result file") as tmp:
        tmp.write_text(json.dumps(obj, indent=1) + "\n")


def starts(n: int, seed: int, near: float = NEAR_FRACTION) -> NDArray[np.float64]:
    """The shared geometry, then Latin-hypercube points: half in the box shrunk by ``near`` about the shared
    geometry (its neighbourhood), half in the whole box (seeded)."""
    x0 = to_vector(load_model().geometry)
    lo, hi = bounds(x0)
    rng = np.random.default_rng(seed)
    k = (n - 1) // 2
    close = latin_hypercube(k, x0 + near * (lo - x0), x0 + near * (hi - x0), rng)
    far = latin_hypercube(max(n - 1 - k, 0), lo, hi, rng)
    return np.vstack([x0, close, far])[:n]


def _stage(
    folder: Path,
    name: str,
    xs: NDArray[np.float64],
    ids: Sequence[int],
    workers: int,
    max_nfev: int,
    cases: Sequence[int],
) -> list[dict[str, Any]]:
    """Local fits from ``xs`` (one file each, ``folder/{name}_{id}.json``; those on disk are kept: a rerun resumes)."""
    from concurrent.futures import ProcessPoolExecutor

    path = {i: folder / f"{name}_{i:03d}.json" for i in ids}
    todo = [(i, x) for i, x in zip(ids, xs, strict=True) if not path[i].exists()]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        fits = pool.map(local_fit, [x for _, x in todo], [max_nfev] * len(todo), [tuple(cases)] * len(todo))
        for (i, _), r in zip(todo, fits, strict=True):
            _write(path[i], {"start": i, **r})
            print(
                f"{time.strftime('%H:%M:%S')} {name} {i}: cost {r['cost']:.4g}, "
                f"{r['within_print']}/{r['of']} within print, {r['wall_s']:.0f} s",
                flush=True,
            )
    return [json.loads(path[i].read_text()) for i in ids]


def search(out: Path, n_starts: int, n_polish: int, workers: int, seed: int, nfev: tuple[int, int]) -> dict[str, Any]:
    """Two stages: every start fitted to case 1 (whose f_c-implied damping carries the f_c columns to first
    order), then the best ``n_polish`` of them and the shared geometry fitted to all 7 cases."""
    folder = out / "starts"
    folder.mkdir(parents=True, exist_ok=True)
    xs = starts(n_starts, seed)
    first = _stage(folder, "case1", xs, range(n_starts), workers, nfev[0], (1,))
    chosen = sorted(range(1, n_starts), key=lambda i: first[i]["cost"])[:n_polish]
    polish_x = np.array([xs[0]] + [first[i]["x"] for i in chosen])
    second = _stage(folder, "all", polish_x, [0, *chosen], workers, nfev[1], ALL_CASES)
    return {"seed": seed, "case1": first, "all": second}


def damping_only_fit(spec: ModelSpec, base: Geometry, max_nfev: int = 150) -> dict[str, Any]:
    """The 66 numbers fitted to the implied damping of modes 1-6 alone (first order), from the shared geometry.

    Shows whether the dashpot pattern can give those six values at all when the frequencies are left free,
    and what that costs the case-1 tables.
    """
    from scipy.optimize import least_squares

    x0 = to_vector(base)
    lo, hi = bounds(x0)
    implied, tol = implied_case1_damping()

    def fun(x: NDArray[np.float64]) -> NDArray[np.float64]:
        with np.errstate(all="ignore"):
            try:
                z = low_mode_damping(spec, to_geometry(x, base))
            except (BayespelvisError, np.linalg.LinAlgError, ValueError):
                z = np.full(LOW_MODES, np.nan)
        return dead_zone((z - implied[:LOW_MODES]) / tol[:LOW_MODES])

    res = least_squares(fun, x0, bounds=(lo, hi), x_scale=(hi - lo) / 10.0, max_nfev=max_nfev)
    g = to_geometry(res.x, base)
    f, z = model_tables(spec, g, (1,))
    return {
        "implied_residual_in_tolerances": (
            (low_mode_damping(spec, g) - implied[:LOW_MODES]) / tol[:LOW_MODES]
        ).tolist(),
        "case1_freq_err_hz": (f[:, 0] - table3_frequencies_hz()[:, 0]).tolist(),
        "case1_damping_err_pp": (z[:, 0] - table4_percent()[:, 0]).tolist(),
    }


def sampled_bounds(spec: ModelSpec, base: Geometry, n: int, rng: np.random.Generator) -> dict[str, Any]:
    """Separation margins (half-widths) of the six low modes' interval at ``n`` geometries drawn from the whole
    search box (Latin hypercube), whatever their frequencies, each with its own layout's deviation; positive = out
    of reach there. Counted apart: geometries without tables (the model or the solver fails), those whose own
    deviation exceeds :data:`DEVIATION_MAX` in a low mode (close low modes: the first order does not hold), and
    those whose interval is empty (no ``zeta_1`` gives both ``f_c = 1`` columns).
    """
    margins: list[float] = []
    count = {"no_tables": 0, "deviation_above_max": 0, "empty_interval": 0}
    for x in latin_hypercube(n, *bounds(to_vector(base)), rng):
        g = to_geometry(x, base)
        own, own_max = deviation_range(spec, base, g, rng, n_layouts=0)
        d = np.r_[own[:LOW_MODES], own_max[:LOW_MODES]]
        if not np.all(np.isfinite(d)):
            count["no_tables"] += 1
        elif np.abs(d).max() > DEVIATION_MAX:
            count["deviation_above_max"] += 1
        else:
            si, sym, _ = _joint_fields(spec, g)
            m = _margin_at(si, sym, dashpot_boxes(base), own, range(LOW_MODES), own_max).margin
            if np.isfinite(m):
                margins.append(m)
            else:
                count["empty_interval"] += 1
    return {"margins": margins, **count}


def _geometry_report(spec: ModelSpec, base: Geometry, g: Geometry, rng: np.random.Generator) -> dict[str, Any]:
    implied, tol = implied_case1_damping()
    low = low_mode_damping(spec, g)
    return {
        "tables": summary(*model_tables(spec, g)),
        "low_mode_damping_percent": low.tolist(),
        "implied_residual_in_tolerances": ((low - implied[:LOW_MODES]) / tol[:LOW_MODES]).tolist(),
        "damping_bound": damping_bound(spec, base, g, rng),
    }


def report(runs: dict[str, Any]) -> dict[str, Any]:
    """The lowest-cost fit's and the shared geometry's tables and dashpot bound, every start's result, the chosen
    geometry (the fit only when all 252 numbers are within print), the damping-only fit and the sampled bound."""
    spec = load_model()
    base = spec.geometry
    best = min(runs["all"], key=lambda r: r["cost"])
    g_best = to_geometry(np.array(best["x"]), base)

    def brief(rs: list[dict[str, Any]]) -> list[dict[str, Any]]:
        keys = ("start", "cost", "within_print", "of", "max_abs_residual_half_digits", "nfev", "wall_s")
        return [{k: r[k] for k in keys} for r in rs]

    best_report = _geometry_report(spec, base, g_best, np.random.default_rng(runs["seed"]))
    return {
        "targets": "Tables 3-4 (252 numbers, each +-0.005) and the case-1 damping the f_c = 1 columns imply",
        "bounds": {
            "point_box_m": POINT_BOX_M,
            "cg_box_m": CG_BOX_M,
            "gyration_rtol": GYRATION_RTOL,
            "midplane_gap_m": MIDPLANE_GAP_M,
            "implied_rtol": IMPLIED_RTOL,
        },
        "seed": runs["seed"],
        "stage_case1": brief(runs["case1"]),
        "stage_all": brief(runs["all"]),
        "shared": _geometry_report(spec, base, base, np.random.default_rng(runs["seed"])),
        "best": {"start": best["start"], **best_report, "x": best["x"]},
        "fields": [n for n, _ in FIELDS],
        "chosen": "best" if best_report["tables"]["within_print"] == best_report["tables"]["of"] else "shared",
        "damping_only_fit": damping_only_fit(spec, base),
        "dashpot_only_exact_fit": dashpot_only_exact_fit(spec, base, np.random.default_rng(runs["seed"] + 2)),
        "sampled_bound": sampled_bounds(spec, base, SAMPLED_GEOMETRIES, np.random.default_rng(runs["seed"] + 1)),
    }


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/reconstruct_geometry"))
    ap.add_argument("--starts", type=int, default=14, help="starts of the case-1 stage (the first: the shared one)")
    ap.add_argument("--polish", type=int, default=2, help="best case-1 fits refitted to all 7 cases (with the shared)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=15)
    ap.add_argument("--nfev", type=int, nargs=2, default=(800, 200), help="evaluations per fit of each stage")
    a = ap.parse_args(argv)
    apply_blas_policy()  # one BLAS thread per process (18-dof matrices), inherited by the workers
    runs = search(a.out, a.starts, a.polish, a.workers, a.seed, tuple(a.nfev))
    _write(a.out / "reconstruct_geometry.json", report(runs))
    print(f"wrote {a.out / 'reconstruct_geometry.json'}")


if __name__ == "__main__":
    main()
