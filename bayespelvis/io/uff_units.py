"""Units of UFF 58 FRFs: the axis unit labels of records 8-10 and a dataset 164 units system, to SI.

Used by :mod:`bayespelvis.io.uff`. A dataset 58 states its units in the axis units labels of records 8-10
(field 6) and, for a units system other than SI, the file may carry a dataset 164 whose factors convert file
units to SI by division (a mm system has length factor 1000). The labels decide when present; without them the
164 system converts through the unit exponents of records 9-10 (implied, per the UFF definition, when a writer
left them 0: a length over a force). The FRFData returned by the reader is SI: frequency in Hz, H in m/N,
(m/s)/N or (m/s^2)/N.
"""

from __future__ import annotations

import re
import warnings
from collections import Counter
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from bayespelvis.errors import DataError

__all__ = [
    "DATA_TYPES",
    "KIND_OF_TYPE",
    "UNITS",
    "Scale",
    "System",
    "code_name",
    "dataset_scale",
    "units_note",
    "units_system",
]

KIND_OF_TYPE = {8: "receptance", 11: "mobility", 12: "accelerance"}
UNITS = {"receptance": "m", "mobility": "m/s", "accelerance": "m/s^2"}
DATA_TYPES = {0: "unknown", 1: "general", 2: "stress", 3: "strain", 5: "temperature", 6: "heat flux"}
DATA_TYPES.update({8: "displacement", 9: "reaction force", 11: "velocity", 12: "acceleration", 13: "force"})
DATA_TYPES.update({15: "pressure", 16: "mass", 17: "time", 18: "frequency", 19: "rpm", 20: "order"})


def code_name(code: int, table: dict[int, str]) -> str:
    """``"12 (acceleration)"``: a UFF code with its name from ``table``, when it has one."""
    return f"{code} ({table[code]})" if code in table else str(code)


#: Standard gravity (m/s^2, 3rd CGPM 1901): the SI value of an acceleration label "g".
_G0 = 9.80665
#: The pound-force in newtons: 0.45359237 kg (the international pound, 1959) times standard gravity.
_LBF = 0.45359237 * _G0

#: Unit labels (as :func:`normal_label` writes them) -> (dimension, SI value of one unit).
_UNIT_LABELS: dict[str, tuple[str, float]] = {
    "m": ("length", 1.0),
    "mm": ("length", 1e-3),
    "cm": ("length", 1e-2),
    "um": ("length", 1e-6),  # also µm (micro sign) and μm (Greek mu)
    "micron": ("length", 1e-6),
    "in": ("length", 0.0254),
    "ft": ("length", 0.3048),
    "g": ("acceleration", _G0),
    "s": ("time", 1.0),  # also sec
    "s^2": ("time^2", 1.0),  # also s2, s**2, s², sec^2
    "s2": ("time^2", 1.0),
    "n": ("force", 1.0),
    "kn": ("force", 1e3),
    "mn": ("force", 1e-3),  # milli-newton: labels are case-blind (old writers use upper case) and nobody uses MN
    "lbf": ("force", _LBF),
    "lb": ("force", _LBF),  # the pound of a force label is the pound-force
}
#: Frequency labels (as :func:`normal_label` writes them) -> Hz per unit.
_FREQUENCY_LABELS = {"": 1.0, "hz": 1.0, "khz": 1e3, "rad/s": 1.0 / (2.0 * np.pi), "cpm": 1.0 / 60.0, "rpm": 1.0 / 60.0}
_DIMENSION_OF_TYPE = {8: "displacement", 11: "velocity", 12: "acceleration"}
_SI_FRF_UNIT = {"receptance": "m/N", "mobility": "(m/s)/N", "accelerance": "(m/s^2)/N"}
_EXPECTED_RESPONSE = "m, mm, cm, um, in or ft, over s or s^2, or g; or one of these over N, kN, mN or lbf"


class Scale(NamedTuple):
    """How one dataset 58 becomes SI: ``H_SI = frf * H_file``, ``f_Hz = frequency * f_file``."""

    frf: float
    frf_unit: str  # the file's FRF unit, as written ("mm/N") or the dataset 164 system
    frf_si: bool
    frequency: float
    frequency_unit: str  # "Hz" when the label is Hz, empty or NONE
    overrides_164: bool  # labels that disagree with the units system of dataset 164 (the labels are used)


class System(NamedTuple):
    """The units system of a dataset 164: file units per metre and per newton (divide a file value to get SI)."""

    name: str
    length: float
    force: float


def normal_label(label: Any) -> str:
    """A units label in lower case without blanks, micro and powers spelt one way (``"µm/sec**2"`` -> ``"um/s^2"``)."""
    text = str(label).strip().lower().replace(" ", "")
    for old, new in (("µ", "u"), ("μ", "u"), ("**", "^"), ("²", "^2"), ("sec", "s")):
        text = text.replace(old, new)
    return "" if text == "none" else text


def _parse_response(text: str) -> tuple[str, float, float | None, bool] | None:
    """(dimension, SI value of one unit, SI value of its force unit or None, whether it is a length (not g)) of an
    ordinate label; None if unknown.

    A length over zero, one or two ``s`` is a displacement, velocity or acceleration; ``g`` an acceleration. A
    whole FRF unit (``"mm/N"``, ``"(m/s^2)/N"``, ``"m/s^2/N"``) ends with its force.
    """
    group = re.fullmatch(r"\(([^()]+)\)(/[^()]+)?", text)
    if group:
        text = group[1] + (group[2] or "")
    first, *rest = text.split("/")
    dimension, factor = _UNIT_LABELS.get(first, ("", 0.0))
    if dimension not in ("length", "acceleration"):
        return None
    power, force = 0, None
    for token in rest:
        kind, value = _UNIT_LABELS.get(token, ("", 0.0))
        if force is not None or kind not in ("time", "time^2", "force") or (kind != "force" and first == "g"):
            return None
        if kind == "force":
            force = value
        else:
            power += 1 if kind == "time" else 2
    if first == "g":
        return "acceleration", factor, force, False
    return (("displacement", "velocity", "acceleration")[power], factor, force, True) if power <= 2 else None


def _label_units(
    where: str, ordinate: int, kind: str, s: dict[str, Any], system: System | None
) -> tuple[float, float, str, bool] | None:
    """(SI value of the response unit, of the force unit, the FRF unit as written, whether the response is a length)
    from the ordinate and denominator labels; None when both are empty or ``NONE``.

    An empty part is in the units system of dataset 164 when the file has one, else SI: the response in the
    ordinate type's SI unit, the force in N.
    """
    num_label = str(s.get("ordinate_axis_units_lab", "")).strip()
    den_label = str(s.get("orddenom_axis_units_lab", "")).strip()
    num, den = normal_label(num_label), normal_label(den_label)
    if not num and not den:
        return None
    response, force, is_length = 1.0, None, True
    if num:
        parsed = _parse_response(num)
        if parsed is None:
            raise DataError(f"{where} has ordinate unit {num_label!r}; expected {_EXPECTED_RESPONSE}")
        found, response, force, is_length = parsed
        if found != _DIMENSION_OF_TYPE[ordinate]:
            raise DataError(
                f"{where} has ordinate type {code_name(ordinate, DATA_TYPES)} but ordinate unit {num_label!r} "
                f"(a unit of {found})"
            )
    whole = force is not None  # the ordinate label holds the whole FRF unit
    if den:
        dimension, value = _UNIT_LABELS.get(den, ("", 0.0))
        if dimension != "force":
            raise DataError(f"{where} has ordinate denominator unit {den_label!r}; expected a force: N, kN, mN or lbf")
        if whole and value != force:
            raise DataError(f"{where} has ordinate unit {num_label!r} over denominator unit {den_label!r}: two forces")
        force = value
    top, bottom = (num_label if num else UNITS[kind]), (den_label if den else "N")
    unit = num_label if whole else f"({top})/{bottom}" if "/" in top else f"{top}/{bottom}"
    if system is not None and (not num or force is None):  # the part not labelled: the 164 system's unit
        response = response if num else 1.0 / system.length
        force = force if force is not None else 1.0 / system.force
        unit += f" (the unlabelled part in units system {system.name!r} of dataset 164)"
    return response, 1.0 if force is None else force, unit, is_length


def _frequency_scale(where: str, s: dict[str, Any]) -> tuple[float, str]:
    """(Hz per file unit, the unit as written) of the abscissa label: Hz, kHz, rad/s, cpm or rpm; empty is Hz."""
    label = str(s.get("abscissa_axis_units_lab", "")).strip()
    factor = _FREQUENCY_LABELS.get(normal_label(label))
    if factor is None:
        raise DataError(f"{where} has frequency unit {label!r}; expected Hz, kHz, rad/s, cpm or rpm")
    return factor, label if factor != 1.0 else "Hz"


def units_system(p: Path, sets: list[dict[str, Any]]) -> System | None:
    """The units system of the file's datasets 164; None without one or when it is SI (both factors 1)."""
    systems: dict[tuple[float, float], str] = {}
    for s in sets:
        if s.get("type") != 164:
            continue
        name = str(s.get("units_description", "")).strip() or f"code {s.get('units_code')}"
        try:
            length, force = float(s["length"]), float(s["force"])
        except (KeyError, TypeError, ValueError):
            raise DataError(
                f"UFF file {str(p)!r}: units dataset 164 {name!r} has no valid length or force factor"
            ) from None
        if not (np.isfinite(length) and np.isfinite(force) and length > 0 and force > 0):
            raise DataError(
                f"UFF file {str(p)!r}: units dataset 164 {name!r} has length factor {length} and force factor "
                f"{force}; expected positive finite numbers"
            )
        systems.setdefault((length, force), name)
    if len(systems) > 1:
        found = ", ".join(f"{n!r} (length {le:g}, force {fo:g})" for (le, fo), n in systems.items())
        raise DataError(f"UFF file {str(p)!r}: its units datasets 164 disagree: {found}")
    if not systems:
        return None
    (length, force), name = systems.popitem()
    if np.isclose(length, 1.0, rtol=1e-12) and np.isclose(force, 1.0, rtol=1e-12):
        return None
    return System(name, length, force)


#: Largest unit exponent of records 9-10 that a length over a force can need (larger ones overflow the factors).
_MAX_EXPONENT = 3


def _system_units(where: str, s: dict[str, Any], system: System) -> tuple[float, str]:
    """(H_SI / H_file, the unit) of a dataset 58 without unit labels in the non-SI units system of dataset 164.

    ``H_SI = H_file / (L^ord_len F^ord_force) * L^den_len F^den_force`` with the 164 factors ``L``, ``F`` and the
    length and force unit exponents of records 9 (ordinate) and 10 (denominator); all 0 (not given) are those
    implied for a displacement, velocity or acceleration over a force: 1 and 0 over 0 and 1.
    """
    keys = [f"{axis}_{q}_unit_exp" for axis in ("ordinate", "orddenom") for q in ("len", "force")]
    try:
        o_len, o_force, d_len, d_force = (int(s.get(k, 0)) for k in keys)
    except (TypeError, ValueError):
        raise DataError(f"{where} has unit exponents that are not integers") from None
    unit = f"units system {system.name!r} of dataset 164 (length factor {system.length:g}, force {system.force:g})"
    if not any((o_len, o_force, d_len, d_force)):  # the UFF definition: for data types 8, 11, 12 over 13 the
        o_len, d_force = 1, 1  # exponents are implied (length over force), and writers leave them 0
    if max(abs(o_len), abs(o_force), abs(d_len), abs(d_force)) > _MAX_EXPONENT:
        raise DataError(
            f"{where} has unit exponents length {o_len}/{d_len}, force {o_force}/{d_force} (ordinate/denominator): "
            f"beyond +-{_MAX_EXPONENT}"
        )
    if (o_len - d_len, o_force - d_force) != (1, -1):
        raise DataError(
            f"{where} has unit exponents length {o_len}/{d_len}, force {o_force}/{d_force} (ordinate/denominator): "
            f"not a length over a force"
        )
    le, fo = system.length, system.force
    return le**d_len * fo**d_force / (le**o_len * fo**o_force), unit


def dataset_scale(where: str, s: dict[str, Any], system: System | None) -> Scale:
    """How a dataset 58 (``where``: its name in messages) becomes SI, from its labels, else from dataset 164."""
    ordinate = int(s["ordinate_spec_data_type"])
    kind = KIND_OF_TYPE[ordinate]
    frequency, frequency_unit = _frequency_scale(where, s)
    labels = _label_units(where, ordinate, kind, s, system)
    if labels is None:
        if system is None:
            return Scale(1.0, _SI_FRF_UNIT[kind], True, frequency, frequency_unit, False)
        frf, unit = _system_units(where, s, system)
        return Scale(frf, unit, False, frequency, frequency_unit, False)
    response, force, unit, is_length = labels
    overrides = system is not None and (
        not np.isclose(force * system.force, 1.0, rtol=1e-9)
        or (is_length and not np.isclose(response * system.length, 1.0, rtol=1e-9))
    )
    si = response == 1.0 and force == 1.0
    return Scale(response / force, unit, si, frequency, frequency_unit, overrides)


def units_note(p: Path, scales: list[Scale], kind: str, system: System | None) -> str | None:
    """Warn once naming the unit conversions applied (and once for labels overriding dataset 164).

    Returns the file's units for ``meta["units"]``, None when the file is SI.
    """
    n = len(scales)

    def found(items: list[tuple[str, float]]) -> str:
        counts = Counter(items)
        share = {key: "" if c == n else f"; {c} of {n} datasets 58" for key, c in counts.items()}
        return " and ".join(f"{unit} (x {factor:.6g}{share[unit, factor]})" for unit, factor in counts)

    frf = [(s.frf_unit, s.frf) for s in scales if not s.frf_si]
    frequency = [(s.frequency_unit, s.frequency) for s in scales if s.frequency != 1.0]
    overriding = sorted({s.frf_unit for s in scales if s.overrides_164})
    if overriding and system is not None:
        warnings.warn(
            f"UFF file {str(p)!r}: the unit labels ({', '.join(overriding)}) disagree with the units system "
            f"{system.name!r} of dataset 164 (length factor {system.length:g}, force {system.force:g}); the labels "
            f"are used",
            UserWarning,
            stacklevel=3,
        )
    if not frf and not frequency:
        return None
    done = [f"FRFs in {found(frf)} converted to {_SI_FRF_UNIT[kind]}"] if frf else []
    done += [f"frequency in {found(frequency)} to Hz"] if frequency else []
    warnings.warn(f"UFF file {str(p)!r}: {', '.join(done)}", UserWarning, stacklevel=3)
    frf_units = ", ".join(dict.fromkeys(s.frf_unit for s in scales))
    return f"FRF {frf_units}; frequency {', '.join(dict.fromkeys(s.frequency_unit for s in scales))}"
