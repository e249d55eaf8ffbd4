"""UFF 58 files of FRFs (via pyuff), with node coordinates (2411) and frames (2420).

Written files hold one dataset 2420 (coordinate systems: 1 the global frame,
then one per node that measures along an oblique direction, whose x axis is
that direction), one dataset 2411 (the nodes: coordinates in metres, each with
its displacement coordinate system) and one dataset 58 per FRF (function type
4, FRF; abscissa Hz; ordinate displacement/velocity/acceleration over force;
complex double precision, binary 58b by default so that values read back
bit-identical). ID lines carry the label and ``key=value`` provenance.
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
from bayespelvis.frf.data import FRFData

__all__ = ["read_uff", "write_uff"]

# UFF specific data types (record 8-10 field 1)
_ORDINATE_TYPE = {"receptance": 8, "mobility": 11, "accelerance": 12}
_KIND_OF_TYPE = {8: "receptance", 11: "mobility", 12: "accelerance"}
_UNITS = {"receptance": "m", "mobility": "m/s", "accelerance": "m/s^2"}
_FREQUENCY = 18
_FORCE = 13


def _meta_line(items: dict[str, Any]) -> str:
    text = " ".join(f"{k}={v}" for k, v in items.items() if v is not None)
    if len(text) > 80:
        raise DataError(f"UFF ID line longer than 80 characters: {text!r}")
    return text or "NONE"


def write_uff(path: str | os.PathLike[str], data: FRFData, binary: bool = True) -> Path:
    """Write FRFs to a UFF file (overwrites it).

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
        in place, so an interrupted write never leaves a truncated file.
    """
    p = Path(path)
    if data.kind not in _ORDINATE_TYPE:
        raise DataError(f"cannot write FRFs of kind {data.kind!r} to UFF 58")
    tmp = p.with_name(p.name + ".part")
    if tmp.exists():
        tmp.unlink()
    uff = pyuff.UFF(str(tmp))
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
    line2 = _meta_line({k: meta.get(k) for k in ("model", "case", "f_k", "f_c")})
    line3 = _meta_line({"g": repr(data.noise_g) if data.noise_g is not None else None, "seed": meta.get("seed")})
    line4 = _meta_line({"grid": meta.get("grid"), "kind": data.kind})
    unit = _UNITS[data.kind]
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
    with warnings.catch_warnings():
        # pyuff 2.5 reopens the file for each binary 58b block and drops the handle, which CPython
        # closes (and flushes) at once when the call returns, with a ResourceWarning; nothing is lost.
        warnings.simplefilter("ignore", ResourceWarning)
        uff.write_sets(sets, mode="overwrite")
        gc.collect()
    os.replace(tmp, p)
    return p


def _parse_meta(lines: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for line in lines:
        for token in str(line).split():
            if "=" in token:
                k, v = token.split("=", 1)
                out[k] = v
    return out


def _coerce(value: str) -> Any:
    for cast in (int, float):
        try:
            return cast(value)
        except ValueError:
            pass
    return value


def read_uff(path: str | os.PathLike[str]) -> FRFData:
    """Read the FRFs (datasets 58) of a UFF file, with nodes and frames when present.

    All datasets 58 must share one abscissa. The FRF type is taken from the
    ordinate's specific data type (8 displacement: receptance, 11 velocity:
    mobility, 12 acceleration: accelerance; anything else: ``"unknown"``).

    Raises
    ------
    DataError
        If the file is missing or unreadable, holds no dataset 58, or the FRFs
        do not share one frequency axis (or it is empty, non-monotonic or not finite).
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"UFF file {str(p)!r} does not exist")
    try:
        uff = pyuff.UFF(str(p))
        types = list(uff.get_set_types())
        sets = uff.read_sets() if types else []
    except Exception as exc:  # pyuff raises bare Exceptions on malformed files
        raise DataError(f"UFF file {str(p)!r} cannot be read: {first_line(exc)}") from None
    if isinstance(sets, dict):
        sets = [sets]
    frfs = [s for s in sets if s.get("type") == 58]
    if not frfs:
        raise DataError(f"UFF file {str(p)!r} holds no dataset 58 (FRF)")
    x = np.asarray(frfs[0]["x"], dtype=float)
    for i, s in enumerate(frfs[1:], start=2):
        xi = np.asarray(s["x"], dtype=float)
        if xi.shape != x.shape or not np.array_equal(xi, x):
            raise DataError(f"UFF file {str(p)!r}: dataset 58 number {i} has another frequency axis than the first")
    kinds = {_KIND_OF_TYPE.get(int(s.get("ordinate_spec_data_type", 0)), "unknown") for s in frfs}
    if len(kinds) != 1:
        raise DataError(f"UFF file {str(p)!r} mixes FRF types {sorted(kinds)}")
    kind = kinds.pop()
    coords: dict[int, np.ndarray] = {}
    disp_cs: dict[int, int] = {}
    frames: dict[int, np.ndarray] = {}
    for s in sets:
        if s.get("type") == 2411:
            for n, cs, xx, yy, zz in zip(s["node_nums"], s["disp_cs"], s["x"], s["y"], s["z"], strict=True):
                coords[int(n)] = np.array([xx, yy, zz], dtype=float)
                disp_cs[int(n)] = int(cs)
        if s.get("type") == 2420:
            for label, mat in zip(s["CS_sys_labels"], s["CS_matrices"], strict=True):
                frames[int(label)] = np.asarray(mat, dtype=float)[:3]
    directions = {n: frames.get(cs, np.eye(3)) for n, cs in disp_cs.items()}
    meta = {k: _coerce(v) for k, v in _parse_meta([frfs[0].get(f"id{j}", "") for j in (2, 3, 4)]).items()}
    g = meta.pop("g", None)
    meta.pop("kind", None)
    meta["source"] = str(p)
    return FRFData(
        frequency_hz=x,
        H=np.array([np.asarray(s["data"], dtype=complex) for s in frfs]),
        kind=kind,
        labels=tuple(str(s.get("id1", "")).strip() or f"frf{i + 1}" for i, s in enumerate(frfs)),
        response_nodes=np.array([int(s["rsp_node"]) for s in frfs]),
        response_dirs=np.array([int(s["rsp_dir"]) for s in frfs]),
        reference_node=int(frfs[0]["ref_node"]),
        reference_dir=int(frfs[0]["ref_dir"]),
        node_coordinates=coords,
        node_directions=directions,
        noise_g=float(g) if g is not None else None,
        meta=meta,
    )
