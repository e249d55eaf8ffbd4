"""The library of candidate physics: each a model-file fragment (a term or an output law) with a physical prior.

A candidate *family* is one kind of missing physics; it is screened as one or
more *sub-candidates*, each adding one parameter ``psi`` whose null value
(``psi_0``) is the baseline model (the effect absent). Parameters that are
undefined at ``psi_0`` (a resonator's frequency when its mass is 0, a power
law's exponent when its coefficient is 0) are held on a grid, one
sub-candidate per grid value; the family's statistic is the largest over its
sub-candidates and its null distribution is simulated as such
(:mod:`bayespelvis.diagnose.detect`).

=========================  ==============================================  ===============================
family                     fragment (law; tested parameter)                prior of the tested parameter
=========================  ==============================================  ===============================
``sensor_mass``            ``point_mass`` at every measurement point       uniform from 0 to 20 g
                           (moves with it in x, y, z); mass                (accelerometers weigh 1-15 g) or
                                                                           to 1 % of the structure's mass
                                                                           where that is more (a heavy
                                                                           structure carries a heavy
                                                                           sensor; :func:`sensor_mass_upper`)
``support_stiffness``      ``grounded_spring`` x, y, z at the points of    uniform 0-2e5 N/m (up to the
                           one body; stiffness                             stiffest ligament of Table 1)
``stiffness_frequency_law`` ``power_law_stiffness`` ``g (w/w_max)^a K``,   uniform 0-0.5; ``a`` on
                           ``a`` in {0.5, 2} (1 is the paper's law); ``g`` {0.5, 2}, prior uniform 0-3
``structural_damping``     ``loss_factor`` ``j eta K``; ``eta``            uniform 0-0.1 (soft tissue)
``time_delay``             output ``time_delay`` on all channels; ``tau``  uniform 0-1 ms
``attached_resonator``     ``resonator`` at a measurement point along x,   uniform 0-50 g; ``f_r`` on a
                           y or z to ground; mass                          log grid 5-500 Hz (prior uniform
                                                                           5-550 Hz), ``zeta`` 0.05 (prior
                                                                           uniform 0.01-0.3)
``channel_gain``           output ``channel_gain`` on one channel; gain    uniform 0.8-1.2 (two-sided)
=========================  ==============================================  ===============================

A family whose law the model already has (a model file with sensor masses) is
not screened. The verdicts ``"none"`` (nothing missing) and ``"unexplained"``
(a misfit no candidate explains) complete the list.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.outputs import ChannelGain, TimeDelay
from bayespelvis.model.terms import LossFactor, PowerLawStiffness, Resonator

__all__ = ["FAMILIES", "FAMILY_OFFERED", "SubCandidate", "library", "sensor_mass_upper"]

#: The candidate families, in the order of the report.
FAMILIES: tuple[str, ...] = (
    "sensor_mass",
    "support_stiffness",
    "stiffness_frequency_law",
    "structural_damping",
    "time_delay",
    "attached_resonator",
    "channel_gain",
    "rotary_inertia",  # offered by a structure family (the beam: model.families.beam.candidates)
)
#: The families a structure family offers (screened only for the models of that family).
FAMILY_OFFERED: tuple[str, ...] = ("rotary_inertia",)
_RESONATOR_GRID_HZ = tuple(float(f) for f in np.geomspace(5.0, 500.0, 14))
_POWER_LAW_EXPONENTS = (0.5, 2.0)
#: The sensor-mass prior's upper bound, kg (accelerometers weigh 1-15 g) ...
_SENSOR_MASS_MAX_KG = 0.02
#: ... or this fraction of the structure's mass where that is more (:func:`sensor_mass_upper`).
_SENSOR_MASS_FRACTION = 0.01


@dataclass(frozen=True)
class SubCandidate:
    """One screened version of a candidate family: a model-file fragment adding one tested parameter.

    Attributes
    ----------
    family : str
        One of :data:`FAMILIES`.
    label : str
        Human-readable detail (``"sacrum"``, ``"ilium_L.p2.z, 120 Hz"``).
    fragment : dict
        Model-file sections to add (``parameters`` and ``terms`` or ``output_laws``).
    parameter : str
        The tested parameter ``psi``.
    null_value : float
        ``psi_0``, the baseline (effect absent).
    one_sided : bool
        Whether only ``psi > psi_0`` is physical.
    held : dict of str to float
        Other added parameters and the values they are held at while screening.
    screen_fragment : dict, optional
        A fragment that holds this sub-candidate and its grid neighbours at once (a bank of
        resonators at one point, one mass each), so that one Jacobian screens them all; its
        tested parameter is :attr:`screen_parameter`. The refit uses :attr:`fragment`.
    screen_parameter : str
        The tested parameter's name in :attr:`screen_fragment`.
    """

    family: str
    label: str
    fragment: dict[str, Any]
    parameter: str
    null_value: float
    one_sided: bool
    held: dict[str, float] = field(default_factory=dict)
    screen_fragment: dict[str, Any] | None = None
    screen_parameter: str = ""


def _uniform(value: float, unit: str, lower: float, upper: float) -> dict[str, Any]:
    return {"value": value, "unit": unit, "prior": {"distribution": "uniform", "lower": lower, "upper": upper}}


def _has(model: PelvisModel, kind: type) -> bool:
    return any(isinstance(t, kind) for t in (*model.terms, *model.output_laws))


def sensor_mass_upper(model: PelvisModel) -> float:
    """Upper bound (kg) of the ``sensor_mass`` prior: 20 g, or 1 % of the structure's mass where that is more.

    Accelerometers weigh 1-15 g; a heavy structure (a steel beam of 20 kg) is tested with a heavier one, up to
    the rule of thumb of modal testing that keeps a sensor's mass a small fraction of the structure's. The
    structure's mass at the nominal parameters is the family's ``structure_mass(model)``
    (:mod:`bayespelvis.model.families`); a family without one keeps 20 g.

    Parameters
    ----------
    model : PelvisModel

    Returns
    -------
    float
    """
    from bayespelvis.model.families import get_family

    mass_of = getattr(get_family(model.spec.family), "structure_mass", None)
    total = float(mass_of(model)) if mass_of is not None else 0.0
    return max(_SENSOR_MASS_MAX_KG, _SENSOR_MASS_FRACTION * total)


def _structural(model: PelvisModel, points: tuple[str, ...], bodies: dict[str, list[str]]) -> list[SubCandidate]:
    out = []
    if not any(t.law == "point_mass" for t in model.spec.terms):
        upper = sensor_mass_upper(model)
        out.append(
            SubCandidate(
                "sensor_mass",
                "every measurement point",
                {
                    "parameters": {"m_sensor": _uniform(0.25 * upper, "kg", 0.0, upper)},
                    "terms": [
                        {"law": "point_mass", "name": "sensors", "parameter": "m_sensor", "points": list(points)}
                    ],
                },
                "m_sensor",
                0.0,
                True,
            )
        )
    for body, pts in bodies.items():
        name = f"k_support_{body}"
        terms = [
            {"law": "grounded_spring", "name": f"support_{body}_{p}_{a}", "parameter": name, "point": p, "direction": d}
            for p in pts
            for a, d in zip("xyz", np.eye(3).tolist(), strict=True)
        ]
        out.append(
            SubCandidate(
                "support_stiffness",
                body,
                {"parameters": {name: _uniform(1e4, "N/m", 0.0, 2e5)}, "terms": terms},
                name,
                0.0,
                True,
            )
        )
    if not _has(model, PowerLawStiffness):
        for a in _POWER_LAW_EXPONENTS:
            frag = {
                "parameters": {"g_power": _uniform(0.1, "1", 0.0, 0.5), "a_power": _uniform(a, "1", 0.0, 3.0)},
                "terms": [{"law": "power_law_stiffness", "coefficient": "g_power", "exponent": "a_power"}],
            }
            out.append(
                SubCandidate("stiffness_frequency_law", f"exponent {a:g}", frag, "g_power", 0.0, True, {"a_power": a})
            )
    if not _has(model, LossFactor):
        frag = {
            "parameters": {"eta": _uniform(0.01, "1", 0.0, 0.1)},
            "terms": [{"law": "loss_factor", "parameter": "eta"}],
        }
        out.append(SubCandidate("structural_damping", "loss factor on K", frag, "eta", 0.0, True))
    return out


def _resonator_fragment(point: str, direction: list[float], f_hz: float, suffix: str = "") -> dict[str, Any]:
    m, f, z = f"m_res{suffix}", f"f_res{suffix}", f"z_res{suffix}"
    return {
        "parameters": {
            m: _uniform(0.01, "kg", 0.0, 0.05),
            f: _uniform(f_hz, "Hz", 5.0, 550.0),
            z: _uniform(0.05, "1", 0.01, 0.3),
        },
        "terms": [
            {
                "law": "resonator",
                "name": f"resonator{suffix}",
                "mass": m,
                "frequency": f,
                "damping": z,
                "point": point,
                "direction": direction,
            }
        ],
    }


def _resonators(model: PelvisModel, points: tuple[str, ...]) -> list[SubCandidate]:
    if _has(model, Resonator):
        return []
    out = []
    for p in points:
        for a, d in zip("xyz", np.eye(3).tolist(), strict=True):
            bank: dict[str, Any] = {"parameters": {}, "terms": []}
            for k, f in enumerate(_RESONATOR_GRID_HZ):
                part = _resonator_fragment(p, d, f, f"_{k}")
                bank["parameters"].update(part["parameters"])
                bank["terms"].extend(part["terms"])
            held_bank = {f"f_res_{k}": f for k, f in enumerate(_RESONATOR_GRID_HZ)}
            held_bank.update({f"m_res_{k}": 0.0 for k in range(len(_RESONATOR_GRID_HZ))})
            for k, f in enumerate(_RESONATOR_GRID_HZ):
                out.append(
                    SubCandidate(
                        "attached_resonator",
                        f"{p}.{a}, {f:.3g} Hz",
                        _resonator_fragment(p, d, f),
                        "m_res",
                        0.0,
                        True,
                        {"f_res": f, "z_res": 0.05, **held_bank},
                        bank,
                        f"m_res_{k}",
                    )
                )
    return out


def _measurement_chain(model: PelvisModel) -> list[SubCandidate]:
    out = []
    if not _has(model, TimeDelay):
        frag = {
            "parameters": {"tau": _uniform(1e-4, "s", 0.0, 1e-3)},
            "output_laws": [{"law": "time_delay", "parameter": "tau"}],
        }
        out.append(SubCandidate("time_delay", "all channels", frag, "tau", 0.0, True))
    if not _has(model, ChannelGain):
        for i, c in enumerate(model.outputs):
            name = f"gain_{i}"
            frag = {
                "parameters": {name: _uniform(1.0, "1", 0.8, 1.2)},
                "output_laws": [{"law": "channel_gain", "parameter": name, "channels": [c.label]}],
            }
            out.append(SubCandidate("channel_gain", c.label, frag, name, 1.0, False))
    return out


def library(model: PelvisModel) -> list[SubCandidate]:
    """Every sub-candidate of :data:`FAMILIES` for a model.

    Families whose law the model already has are left out, and so is a sub-candidate whose parameter the model
    already declares (an effect found in an earlier round is not screened again).
    """
    structure_points = model.measurement_points
    bodies: dict[str, list[str]] = {}  # points grouped by their first name component (the pelvis: the bone)
    for name in structure_points:
        bodies.setdefault(name.split(".")[0], []).append(name)
    declared = set(model.parameters.names)
    subs = [
        *_structural(model, structure_points, bodies),
        *_resonators(model, structure_points),
        *_measurement_chain(model),
        *_family_candidates(model),
    ]
    # a fragment re-declaring a parameter would override the model's own entry and duplicate its terms
    return [c for c in subs if not declared & _fragment_parameters(c)]


def _family_candidates(model: PelvisModel) -> list[SubCandidate]:
    """The structure family's own candidates (``candidates(model)`` of its module, when it has one)."""
    from bayespelvis.model.families import get_family

    offer = getattr(get_family(model.spec.family), "candidates", None)
    return [SubCandidate(**c) for c in offer(model)] if offer is not None else []


def _fragment_parameters(c: SubCandidate) -> set[str]:
    """Parameters a sub-candidate's fragments declare (its refit and its screening fragment)."""
    return set(c.fragment.get("parameters", {})) | set((c.screen_fragment or {}).get("parameters", {}))
