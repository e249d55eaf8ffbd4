"""UFF 58 files of FRFs (via pyuff), with node coordinates (2411) and frames (2420).

Written files hold one dataset 2420 (coordinate systems: 1 the global frame,
then one per node that measures along an oblique direction, whose x axis is
that direction), one dataset 2411 (the nodes: coordinates in metres, each with
its displacement coordinate system) and one dataset 58 per FRF (function type
4, FRF; abscissa Hz; ordinate displacement/velocity/acceleration over force;
complex double precision, binary 58b by default so that values read back
bit-identical). ID lines carry the label and ``key=value`` provenance: line 3
the Eq. 8 noise amplitude ``g=`` (in the FRFs' unit), line 4 the FRF kind and
count ``n_frf=``. Files are written atomically (:mod:`bayespelvis.io.files`).

Reading takes complex FRFs over frequency only and refuses, in one line naming
the dataset and the value, what would otherwise be analysed as garbage: other
function types (time responses, spectra), ordinates that are not displacement,
velocity or acceleration over force, real-only values, several references
(except a roving-hammer file: one response and one reference per FRF, read by reciprocity as responses at the
reference nodes for a force at the response node), repeated channels or labels, a truncated file (a last
dataset without its closing ``-1``, fewer values than a header says, fewer FRFs than ``n_frf=``),
values that are not finite or absurd, and a ``g=`` that is not a positive finite
number below the largest ``|H|``. An unknown (0) abscissa or denominator type is
accepted as frequency / force with a warning that says so.

Units. What is returned is SI (frequency in Hz; m/N, (m/s)/N, (m/s^2)/N), whatever the file's units, each dataset
58 converted by its own factor:

- The axis units labels (records 8-10, field 6) decide when given. Frequency: Hz, kHz, rad/s (rad/sec), cpm or
  rpm. Response: a length (m, mm, cm, um/µm/micron, in, ft), over s for a velocity, over s^2 (s2, s**2, sec^2)
  for an acceleration, or g (9.80665 m/s^2); its dimension must be the ordinate type's. Force: N, kN, mN, lbf
  (lb). A writer may put the whole FRF unit in the ordinate label (``mm/N``, ``(m/s^2)/N``, ``g/N``) and ``NONE``
  in the denominator. Labels are read case-blind; an empty or ``NONE`` part is SI, so files without labels (and
  the ``m`` / ``N`` / ``Hz`` files written here) read as before, without a warning.
- A dataset 164 (units system) whose length or force factor is not 1 converts the datasets 58 without labels
  through their unit exponents, ``H_SI = H_file L^den_len F^den_force / (L^ord_len F^ord_force)`` (the spec: a
  file value divided by its factor is SI); all four exponents 0 (not given) are those the UFF definition implies
  for an FRF, a length over a force. Node coordinates (2411) are converted by the length factor. Labels win over
  dataset 164, with a warning when they disagree with it.
- A label not in these lists, a response whose dimension is not the ordinate type's, or a ``g=`` over datasets
  in different units is refused in one line naming the label; never guessed.

Every conversion is named in one warning (``FRFs in mm/N (x 0.001) converted to m/N, frequency in kHz (x 1000)
to Hz``), ``g=`` is converted with the FRFs, and ``meta["units"]`` records the file's units.
"""

from __future__ import annotations

import gc
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pyuff

from bayespelvis.errors import DataError, first_line
from bayespelvis.frf.data import FRFData, check_frequency_axis
from bayespelvis.io.files import atomic_output, check_output_path
from bayespelvis.io.uff_units import (
    DATA_TYPES,
    KIND_OF_TYPE,
    UNITS,
    Scale,
    code_name,
    dataset_scale,
    units_note,
    units_system,
)

__all__ = ["read_uff", "write_uff"]

# UFF specific data types (record 8-10 field 1)
_ORDINATE_TYPE = {"receptance": 8, "mobility": 11, "accelerance": 12}
_FREQUENCY = 18
_FORCE = 13


def _meta_line(items: dict[str, Any]) -> str:
    text = " ".join(f"{k}={v}" for k, v in items.items() if v is not None)
    if len(text) > 80:
        raise DataError(f"UFF ID line longer than 80 characters: {text!r}")
    return text or "NONE"


def write_uff(path: str | os.PathLike[str], data: FRFData, binary: bool = True) -> Path:
    """Write FRFs to a UFF file (replaces a regular file of that name).

    Parameters
    ----------
    path : str or path-like
    data : FRFData
    binary : bool
        58b binary double precision (default, exact round trip) or ASCII 58
        (``%20.11e``, 12 significant digits).

    Returns
    -------
    Path
        The file written. The file is written under a temporary name and moved
        in place (:func:`bayespelvis.io.files.atomic_output`), so an interrupted
        write never leaves a truncated file.

    Raises
    ------
    DataError
        If the FRF kind cannot be written (``"unknown"``), the values are ones :func:`read_uff` refuses
        (not finite, ``|H| > 1e100``, an FRF zero at every line, every imaginary part zero: an undamped
        model's), or pyuff fails to write a dataset.
    ParameterError
        If ``path`` exists and is not a regular file (a device, a folder), or cannot be written.
    """
    if data.kind not in _ORDINATE_TYPE:
        raise DataError(f"cannot write FRFs of kind {data.kind!r} to UFF 58")
    check_output_path(path, "UFF file")
    # what the reader would refuse is not written (an undamped model's real FRFs, |H| beyond 1e100, zeros)
    _check_values(Path(path), data.frequency_hz, data.H, data.labels, what="UFF file not written:")
    sets = _datasets(data, binary)
    with atomic_output(path, "UFF file") as tmp, warnings.catch_warnings():
        # pyuff 2.5 reopens the file for each binary 58b block and drops the handle, which CPython
        # closes (and flushes) at once when the call returns, with a ResourceWarning; nothing is lost.
        warnings.simplefilter("ignore", ResourceWarning)
        try:
            pyuff.UFF(str(tmp)).write_sets(sets, mode="overwrite")
        except Exception as exc:  # pyuff's bare excepts turn anything, Ctrl-C included, into Exception("Error ...")
            cause = exc.__context__
            if isinstance(cause, KeyboardInterrupt):
                raise KeyboardInterrupt from None
            why = f" ({first_line(cause)})" if cause is not None else ""
            raise DataError(f"UFF file {str(path)!r} cannot be written: pyuff: {first_line(exc)}{why}") from None
        gc.collect()
    return Path(path)


def _datasets(data: FRFData, binary: bool) -> list[dict[str, Any]]:
    """The datasets 2420 (frames), 2411 (nodes) and 58 (one per FRF) of a file."""
    frames = {node: d for node, d in data.node_directions.items() if not np.allclose(d, np.eye(3))}
    cs_labels = [1, *range(2, 2 + len(frames))]
    cs_of_node = {node: 2 + i for i, node in enumerate(frames)}
    matrices = [np.vstack([np.eye(3), np.zeros(3)])]
    matrices += [np.vstack([d, np.zeros(3)]) for d in frames.values()]
    sets: list[dict[str, Any]] = [
        pyuff.prepare_2420(
            Part_UID=1,
            Part_Name="bayespelvis",
            CS_sys_labels=cs_labels,
            CS_types=[0] * len(cs_labels),
            CS_colors=[8] * len(cs_labels),
            CS_names=["global", *[f"node{n}" for n in frames]],
            CS_matrices=matrices,
        )
    ]
    if data.node_coordinates:
        nodes = sorted(data.node_coordinates)
        xyz = np.array([data.node_coordinates[n] for n in nodes])
        sets.append(
            pyuff.prepare_2411(
                node_nums=np.array(nodes),
                def_cs=np.ones(len(nodes), dtype=int),
                disp_cs=np.array([cs_of_node.get(n, 1) for n in nodes]),
                color=np.full(len(nodes), 8),
                x=xyz[:, 0],
                y=xyz[:, 1],
                z=xyz[:, 2],
            )
        )
    meta = dict(data.meta)
    line2 = _meta_line({k: meta.get(k) for k in ("model", "case")})  # provenance; the truth is never written here
    line3 = _meta_line({"g": repr(float(data.noise_g)) if data.noise_g is not None else None, "seed": meta.get("seed")})
    line4 = _meta_line({"grid": meta.get("grid"), "kind": data.kind, "n_frf": data.n_out})
    unit = UNITS[data.kind]
    for i in range(data.n_out):
        sets.append(
            pyuff.prepare_58(
                binary=1 if binary else 0,
                id1=data.labels[i][:80],
                id2=line2,
                id3=line3,
                id4=line4,
                id5="bayespelvis",
                func_type=4,
                ver_num=0,
                load_case_id=0,
                rsp_ent_name="pelvis",
                rsp_node=int(data.response_nodes[i]),
                rsp_dir=int(data.response_dirs[i]),
                ref_ent_name="pelvis",
                ref_node=int(data.reference_node),
                ref_dir=int(data.reference_dir),
                abscissa_spacing=0,
                abscissa_spec_data_type=_FREQUENCY,
                abscissa_axis_units_lab="Hz",
                ordinate_spec_data_type=_ORDINATE_TYPE[data.kind],
                ordinate_axis_units_lab=unit,
                orddenom_spec_data_type=_FORCE,
                orddenom_axis_units_lab="N",
                z_axis_spec_data_type=0,
                data=data.H[i].astype(np.complex128),
                x=data.frequency_hz.astype(np.float64),
            )
        )
    return sets


def _parse_meta(lines: list[str], p: Path) -> dict[str, str]:
    """The ``key=value`` items of the ID lines; a key given twice with two values is refused (which one holds?)."""
    out: dict[str, str] = {}
    for line in lines:
        for token in str(line).split():
            if "=" in token:
                k, v = token.split("=", 1)
                if out.get(k, v) != v:
                    raise DataError(f"UFF file {str(p)!r}: its ID lines give {k}= twice ({out[k]} and {v})")
                out[k] = v
    return out


def _coerce(value: str) -> Any:
    for cast in (int, float):
        try:
            return cast(value)
        except ValueError:
            pass
    return value


def _is_tag(data: bytes, i: int) -> bool:
    """pyuff's rule for a ``    -1`` delimiter: followed by the end of the file, a line end, or blanks to column 80."""
    j = i + 6
    return (
        j == len(data)
        or (j < len(data) and data[j] in (10, 13))
        or (i + 80 < len(data) and data[j : i + 80] == b" " * 74)
    )


def _check_complete(p: Path, data: bytes) -> None:
    """Refuse a file whose last dataset has no closing ``    -1`` (a truncated file; pyuff drops it silently)."""
    tags = []
    i = data.find(b"    -1")
    while i != -1:
        if _is_tag(data, i):
            tags.append(i)
        i = data.find(b"    -1", i + 1)
    if len(tags) % 2:
        raise DataError(
            f"UFF file {str(p)!r} is truncated: its last dataset (from byte {tags[-1]} of {len(data)}) "
            f"has no closing '    -1' line"
        )


def _read_sets(p: Path) -> list[dict[str, Any]]:
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise DataError(f"UFF file {str(p)!r} cannot be read: {exc.strerror or exc}") from None
    _check_complete(p, raw)
    uff = None
    try:
        uff = pyuff.UFF(str(p))
        types = list(uff.get_set_types())
        sets = uff.read_sets() if types else []
    except Exception as exc:  # pyuff raises bare Exceptions on malformed files
        where = "" if uff is None else _unreadable_set(uff, raw)
        raise DataError(f"UFF file {str(p)!r} cannot be read{where}: {first_line(exc)}") from None
    return [sets] if isinstance(sets, dict) else list(sets)


def _unreadable_set(uff: Any, raw: bytes) -> str:
    """Where pyuff fails: `` at dataset N (type T, line L)`` for the first dataset it cannot read, else ``""``.

    Each dataset is read alone; its line is that of its type, after the opening ``-1`` (pyuff's block offsets).
    """
    try:
        types = [int(t) for t in uff.get_set_types()]
    except Exception:  # the blocks themselves cannot be told apart
        return ""
    blocks = getattr(uff, "_block_ind", None)
    for i, t in enumerate(types):
        try:
            uff.read_sets(i)
        except Exception:
            line = "" if blocks is None else f", line {raw[: int(blocks[i][0])].count(b'\n') + 2}"
            return f" at dataset {i + 1} (type {t}{line})"
    return ""


_FUNCTION_TYPES = {0: "general or unknown", 1: "time response", 2: "auto spectrum", 3: "cross spectrum"}
_FUNCTION_TYPES.update({5: "transmissibility", 6: "coherence", 9: "power spectral density", 12: "spectrum"})
_FRF_FUNCTION = 4
_COMPLEX_ORDINATES = (5, 6)  # ord_data_type: 5 complex single, 6 complex double; 2 and 4 are real
_ABSCISSA_UNKNOWN = 0


def _int_field(p: Path, i: int, s: dict[str, Any], key: str) -> int:
    try:
        return int(s[key])
    except (KeyError, TypeError, ValueError):
        raise DataError(f"UFF file {str(p)!r}: dataset 58 number {i} has no valid {key!r}") from None


_ASSUMED = {
    "abscissa": "abscissa type 0 (unknown) taken as frequency in Hz",
    "denominator": "ordinate denominator type 0 (unknown) taken as force (13)",
}


def _where(p: Path, i: int, s: dict[str, Any]) -> str:
    return f"UFF file {str(p)!r}: dataset 58 number {i} ({str(s.get('id1', '')).strip()!r})"


def _check_dataset(p: Path, i: int, s: dict[str, Any]) -> set[str]:
    """Refuse a dataset 58 that is not a complex FRF over frequency; returns the assumptions made (keys of _ASSUMED)."""
    where = _where(p, i, s)
    func = _int_field(p, i, s, "func_type")
    if func != _FRF_FUNCTION:
        kind = code_name(func, _FUNCTION_TYPES)
        raise DataError(f"{where} has function type {kind}, not 4 (frequency response function)")
    ordinate = _int_field(p, i, s, "ordinate_spec_data_type")
    if ordinate not in KIND_OF_TYPE:
        raise DataError(
            f"{where} has ordinate type {code_name(ordinate, DATA_TYPES)}, not displacement (8), velocity (11) or "
            f"acceleration (12): not a receptance, mobility or accelerance"
        )
    assumed = set()
    abscissa = _int_field(p, i, s, "abscissa_spec_data_type")
    if abscissa == _ABSCISSA_UNKNOWN:
        assumed.add("abscissa")
    elif abscissa != _FREQUENCY:
        raise DataError(f"{where} has abscissa type {code_name(abscissa, DATA_TYPES)}, not 18 (frequency)")
    denominator = _int_field(p, i, s, "orddenom_spec_data_type")
    if denominator == 0:
        assumed.add("denominator")
    elif denominator != _FORCE:
        raise DataError(f"{where} has ordinate denominator type {code_name(denominator, DATA_TYPES)}, not 13 (force)")
    if _int_field(p, i, s, "ord_data_type") not in _COMPLEX_ORDINATES:
        raise DataError(f"{where} holds real-only values (ordinate data type {s['ord_data_type']}); an FRF is complex")
    n_pts = _int_field(p, i, s, "num_pts")
    x, h = np.asarray(s.get("x")), np.asarray(s.get("data"))
    if x.ndim != 1 or h.shape != x.shape or x.size != n_pts:
        raise DataError(f"{where} holds {h.size} values where its header says {n_pts} (a truncated or damaged file)")
    return assumed


def _frequency_axis(p: Path, frfs: list[dict[str, Any]], scales: list[Scale]) -> np.ndarray:
    """The one frequency axis (Hz) of the datasets 58: finite, the same for all (to 1e-12 across units)."""
    axes = []
    for i, (s, scale) in enumerate(zip(frfs, scales, strict=True), start=1):
        xi = np.asarray(s["x"], dtype=float)
        if not np.all(np.isfinite(xi)):
            k = int(np.flatnonzero(~np.isfinite(xi))[0])
            raise DataError(
                f"UFF file {str(p)!r}: dataset 58 number {i} has frequency {xi[k]} as its abscissa value {k + 1} of"
                f" {xi.size}"
            )
        axes.append(xi * scale.frequency)
    x = axes[0]
    for i, (xi, scale) in enumerate(zip(axes[1:], scales[1:], strict=True), start=2):
        other_unit = scale.frequency != scales[0].frequency
        if xi.shape != x.shape or not (
            np.array_equal(xi, x) or (other_unit and np.allclose(xi, x, rtol=1e-12, atol=0))
        ):
            raise DataError(f"UFF file {str(p)!r}: dataset 58 number {i} has another frequency axis than the first")
    return x


def _roving_hammer(frfs: list[dict[str, Any]]) -> bool:
    """Whether the FRFs share one response (node, direction) and have several references (a roving hammer)."""
    try:
        responses = {(int(s["rsp_node"]), int(s["rsp_dir"])) for s in frfs}
        references = {(int(s["ref_node"]), int(s["ref_dir"])) for s in frfs}
    except (KeyError, TypeError, ValueError):  # a bad field: _check_channels names it
        return False
    return len(frfs) > 1 and len(responses) == 1 and len(references) == len(frfs)


def _check_channels(p: Path, frfs: list[dict[str, Any]], labels: tuple[str, ...]) -> None:
    """One reference (node, direction), and no response channel or label twice.

    A roving-hammer file (one response, a different reference per FRF) passes: it is read by reciprocity
    (:func:`read_uff`).
    """
    refs: dict[tuple[int, int], int] = {}
    for i, s in enumerate(frfs, start=1):
        refs.setdefault((_int_field(p, i, s, "ref_node"), _int_field(p, i, s, "ref_dir")), i)
    if len(refs) > 1 and _roving_hammer(frfs):
        refs = {}
        frfs = [{**s, "rsp_node": s["ref_node"], "rsp_dir": s["ref_dir"]} for s in frfs]
    if len(refs) > 1:
        found = ", ".join(f"node {n} dir {d} (from dataset {i})" for (n, d), i in refs.items())
        raise DataError(f"UFF file {str(p)!r} mixes FRFs of different references: {found}; expected one reference")
    seen: dict[tuple[int, int], int] = {}
    by_label: dict[str, int] = {}
    for i, s in enumerate(frfs, start=1):
        channel = (_int_field(p, i, s, "rsp_node"), _int_field(p, i, s, "rsp_dir"))
        if channel in seen:
            raise DataError(
                f"UFF file {str(p)!r}: dataset 58 number {i} repeats the response node {channel[0]} dir {channel[1]} "
                f"of dataset {seen[channel]} (a duplicated channel)"
            )
        seen[channel] = i
        label = labels[i - 1]
        if label in by_label:
            raise DataError(
                f"UFF file {str(p)!r}: dataset 58 number {i} repeats the label {label!r} of dataset {by_label[label]}"
            )
        by_label[label] = i


def _geometry(p: Path, sets: list[dict[str, Any]]) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Node coordinates (2411) and the frame of each node's displacement coordinate system (2420)."""
    coords: dict[int, np.ndarray] = {}
    disp_cs: dict[int, int] = {}
    frames: dict[int, np.ndarray] = {}
    try:
        for s in sets:
            if s.get("type") == 2411:
                for n, cs, xx, yy, zz in zip(s["node_nums"], s["disp_cs"], s["x"], s["y"], s["z"], strict=True):
                    coords[int(n)] = np.array([xx, yy, zz], dtype=float)
                    disp_cs[int(n)] = int(cs)
            if s.get("type") == 2420:
                for label, mat in zip(s["CS_sys_labels"], s["CS_matrices"], strict=True):
                    frame = np.asarray(mat, dtype=float)[:3]
                    if frame.shape != (3, 3):
                        raise ValueError(f"coordinate system {label} has a {frame.shape} matrix")
                    frames[int(label)] = frame
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise DataError(f"UFF file {str(p)!r}: damaged node or coordinate-system dataset: {first_line(exc)}") from None
    bad = [n for n, xyz in coords.items() if not np.all(np.isfinite(xyz))]
    if bad or any(not np.all(np.isfinite(f)) for f in frames.values()):
        raise DataError(f"UFF file {str(p)!r}: node or frame coordinates are not finite (nodes {bad})")
    return coords, {n: frames.get(cs, np.eye(3)) for n, cs in disp_cs.items()}


def _noise_g(p: Path, frfs: list[dict[str, Any]], h: np.ndarray, scales: list[Scale]) -> float | None:
    """The Eq. 8 noise amplitude ``g=`` of the ID lines (in the FRFs' unit), in SI: one positive finite value below
    the largest ``|H|`` (SI)."""
    values = {str(_parse_meta([s.get(f"id{j}", "") for j in (2, 3, 4)], p).get("g")) for s in frfs}
    if len(values) > 1:
        raise DataError(f"UFF file {str(p)!r}: the datasets disagree on the noise amplitude: g={sorted(values)}")
    text = values.pop()
    if text == "None":
        return None
    if len({s.frf for s in scales}) > 1:
        raise DataError(
            f"UFF file {str(p)!r}: noise amplitude g={text} cannot be converted to SI: the datasets 58 are in "
            f"different units ({', '.join(sorted({s.frf_unit for s in scales}))})"
        )
    try:
        g = float(text) * scales[0].frf
    except ValueError:
        raise DataError(f"UFF file {str(p)!r}: noise amplitude g={text} on the ID line is not a number") from None
    if not np.isfinite(g) or g <= 0:
        raise DataError(f"UFF file {str(p)!r}: noise amplitude g={text} must be a positive finite number")
    peak = float(np.max(np.abs(h)))
    if not g < peak:
        raise DataError(
            f"UFF file {str(p)!r}: noise amplitude g={text} is not below the largest |H| ({peak:.3e}): "
            f"not a noise amplitude of these FRFs"
        )
    if g < _G_MIN_RELATIVE * peak:
        raise DataError(
            f"UFF file {str(p)!r}: noise amplitude g={text} is below {_G_MIN_RELATIVE:g} of the largest |H| "
            f"({peak:.3e}): the noise amplitude and the values cannot both be right"
        )
    return g


#: Bounds of a sane FRF file: |H| (SI units), frequency (Hz), and g relative to max |H| (double rounding).
_H_MAX = 1e100
_F_MAX_HZ = 1e9
_G_MIN_RELATIVE = 1e-15


def _check_values(
    p: Path, frequency_hz: np.ndarray, h: np.ndarray, labels: tuple[str, ...], what: str = "UFF file"
) -> None:
    """Refuse values no FRF file holds (messages start ``what 'path':``)."""
    try:
        check_frequency_axis(frequency_hz)
    except DataError as exc:
        raise DataError(f"{what} {str(p)!r}: {exc}") from None
    if np.max(frequency_hz) > _F_MAX_HZ:
        raise DataError(
            f"{what} {str(p)!r}: frequency up to {np.max(np.abs(frequency_hz)):.3g} Hz, above {_F_MAX_HZ:g} Hz"
        )
    if not np.all(np.isfinite(h)):
        i, k = np.argwhere(~np.isfinite(h))[0]
        raise DataError(f"{what} {str(p)!r}: FRF {labels[i]!r} has a NaN or infinite value at {frequency_hz[k]} Hz")
    peaks = np.max(np.abs(h), axis=1)
    if np.any(peaks > _H_MAX):
        i = int(np.argmax(peaks))
        raise DataError(f"{what} {str(p)!r}: FRF {labels[i]!r} reaches |H| = {peaks[i]:.3g}, above {_H_MAX:g}")
    if np.any(peaks == 0):
        raise DataError(f"{what} {str(p)!r}: FRF {labels[int(np.argmin(peaks))]!r} is zero at every line")
    if not np.any(h.imag):
        raise DataError(f"{what} {str(p)!r}: every imaginary part is zero (real-only data); an FRF is complex")


def _declared_count(p: Path, meta: dict[str, str], n: int) -> None:
    declared = meta.get("n_frf")
    if declared is not None and declared != str(n):
        raise DataError(
            f"UFF file {str(p)!r} holds {n} FRFs where its ID line declares n_frf={declared} (a truncated file?)"
        )


def read_uff(path: str | os.PathLike[str]) -> FRFData:
    """Read the FRFs (datasets 58) of a UFF file, with nodes and frames when present.

    Only complex FRFs over frequency are taken: function type 4, ordinate
    displacement (8: receptance), velocity (11: mobility) or acceleration (12:
    accelerance) over force (13), abscissa frequency (18). An unknown abscissa or
    denominator type (0) is taken as frequency / force with a warning. Values in other
    units (axis unit labels, or a dataset 164 units system) are converted to SI, see the
    module docstring.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    FRFData
        In SI: frequency in Hz, ``H`` in m/N, (m/s)/N or (m/s^2)/N. ``noise_g`` from the
        ``g=`` item of the ID lines (in the FRFs' unit, converted with them), when present.
        ``meta["units"]`` names the file's units when they were converted (``"FRF mm/N;
        frequency Hz"``).

    Raises
    ------
    DataError
        If the file is missing, unreadable or truncated (a dataset without its closing
        ``-1``, fewer values than a header declares, fewer FRFs than ``n_frf=``); holds
        no dataset 58, or one that is not a complex FRF as above; mixes FRF types or
        references; repeats a channel or label; the FRFs do not share one frequency axis;
        values are not finite, zero, real-only or absurd (``|H| > 1e100``, ``f > 1e9``
        Hz); or the noise amplitude ``g=`` is not a positive finite number below the
        largest ``|H|``. Also, naming the value, if a unit label is not one of the
        module docstring's (frequency, response, force), a response unit is not of the
        ordinate type's dimension, the ordinate and denominator labels both give a force
        and they differ, datasets 164 disagree or have factors that are not positive, a
        dataset without labels in a non-SI dataset 164 system has unit exponents that are
        not a length over a force (or beyond +-3), or a ``g=`` is given for datasets in
        different units.

    Warns
    -----
    UserWarning
        Naming what was assumed for an unknown (0) abscissa or denominator type; one
        naming the unit conversions applied (units, factors, how many datasets); one
        when unit labels disagree with the units system of a dataset 164 (the labels are used).
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"UFF file {str(p)!r} does not exist" + ("" if not p.exists() else " as a regular file"))
    sets = _read_sets(p)
    frfs = [s for s in sets if s.get("type") == 58]
    if not frfs:
        raise DataError(f"UFF file {str(p)!r} holds no dataset 58 (FRF)")
    assumed = [_check_dataset(p, i, s) for i, s in enumerate(frfs, start=1)]
    system = units_system(p, sets)
    scales = [dataset_scale(_where(p, i, s), s, system) for i, s in enumerate(frfs, start=1)]
    x = _frequency_axis(p, frfs, scales)
    kinds = {KIND_OF_TYPE[int(s["ordinate_spec_data_type"])] for s in frfs}
    if len(kinds) != 1:
        raise DataError(f"UFF file {str(p)!r} mixes FRF types {sorted(kinds)}")
    labels = tuple(str(s.get("id1", "")).strip() or f"frf{i + 1}" for i, s in enumerate(frfs))
    _check_channels(p, frfs, labels)
    h = np.array([np.asarray(s["data"], dtype=np.complex128) for s in frfs])
    factor = np.array([[c.frf] for c in scales])
    h.real, h.imag = h.real * factor, h.imag * factor  # real factors: an infinite part stays one (no inf * 0j)
    _check_values(p, x, h, labels)
    coords, directions = _geometry(p, sets)
    if system is not None:  # node coordinates in the file's length unit: metres
        coords = {n: xyz / system.length for n, xyz in coords.items()}
    raw_meta = _parse_meta([frfs[0].get(f"id{j}", "") for j in (2, 3, 4)], p)
    _declared_count(p, raw_meta, len(frfs))
    g = _noise_g(p, frfs, h, scales)
    meta = {k: _coerce(v) for k, v in raw_meta.items() if k not in ("g", "kind", "n_frf")}
    meta["source"] = str(p)
    rsp, ref = ("rsp", "ref") if not _roving_hammer(frfs) else ("ref", "rsp")
    if rsp == "ref":  # reciprocity (M, K, C symmetric): response at the hammer's point, force at the sensor
        meta["reciprocal"] = "roving hammer: read as responses at the reference nodes, force at the response node"
    for key, text in _ASSUMED.items():
        n = sum(key in a for a in assumed)
        if n:
            warnings.warn(f"UFF file {str(p)!r}: {text} ({n} of {len(frfs)} datasets 58)", UserWarning, stacklevel=2)
    kind = kinds.pop()
    units = units_note(p, scales, kind, system)
    if units is not None:
        meta["units"] = units
    try:
        return FRFData(
            frequency_hz=x,
            H=h,
            kind=kind,
            labels=labels,
            response_nodes=np.array([int(s[f"{rsp}_node"]) for s in frfs]),
            response_dirs=np.array([int(s[f"{rsp}_dir"]) for s in frfs]),
            reference_node=int(frfs[0][f"{ref}_node"]),
            reference_dir=int(frfs[0][f"{ref}_dir"]),
            node_coordinates=coords,
            node_directions=directions,
            noise_g=g,
            meta=meta,
        )
    except DataError as exc:
        raise DataError(f"UFF file {str(p)!r}: {exc}") from None
