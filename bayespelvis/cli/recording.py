"""A user's recording for a model: checked against the model's channels, then the lines a command uses.

:func:`check_recording` runs right after the file is read, before any heavy work:
a recording whose labels are not the model's outputs (another structure, or
another model file), that lacks some or has more, or whose channels sit at other
nodes is refused in one line that says what to do. Mobility and accelerance are
converted to receptance (the quantity of the likelihood and of the updating
cost), which loses a 0 Hz line; the FRFs are put in the model's output order.

:func:`choose_lines` picks the lines of a command from the recording: by default
those of the model file's ``[model] lines`` rule (the pelvis: the updating grid,
0-550 Hz every 10 Hz, the 56 lines the ``--case`` runs of ``sample`` and
``update`` simulate, taken from the recording; a beam: the recording's lines up to
``f_max_hz``, at most 1000); or the recording's own lines in a band, every k-th
(``--band``, ``--stride``). Its
:class:`LineChoice` says what was taken, for the command's output and the run's
provenance.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import KIND_POWER, FRFData
from bayespelvis.frf.grids import UPDATING_GRID
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.spec import LineRule

__all__ = [
    "MIN_LINES",
    "LineChoice",
    "RecordingCheck",
    "add_line_options",
    "check_recording",
    "choose_lines",
    "lines_from_args",
]

#: Fewest lines a fit or a posterior is computed from (the screening grid has 12).
MIN_LINES = 10
#: Lines of the recording matched to a grid frequency within this distance, Hz.
MATCH_HZ = 1e-6
#: The default choice takes the updating grid's lines when the recording holds at least this share of them
#: (a lost 0 Hz line or band edge is named; a recording on another grid needs --band/--stride).
GRID_SHARE = 0.9
#: How the default choice is described.
GRID_RULE = LineRule(updating=True).describe()


def _shown(labels: list[str] | tuple[str, ...], n: int = 4) -> str:
    return ", ".join(labels[:n]) + (" ..." if len(labels) > n else "")


@dataclass(frozen=True)
class RecordingCheck:
    """A recording as the model's receptances, and what was done to it.

    Attributes
    ----------
    data : FRFData
        Receptances in the model's output order.
    kind : str
        The kind the file declared (receptance, mobility, accelerance).
    n_lines_file : int
        Lines in the file.
    notes : list of str
        What was converted or reordered, for the command's output.
    """

    data: FRFData
    kind: str
    n_lines_file: int
    notes: list[str] = field(default_factory=list)

    @property
    def conversion_note(self) -> str:
        """Why a line of the file is not in :attr:`data` (the 0 Hz line a conversion drops), or ""."""
        if self.data.frequency_hz.size < self.n_lines_file:
            return f"its 0 Hz line was dropped by the conversion of {self.kind} to receptance"
        return ""


def check_recording(model: PelvisModel, data: FRFData, source: str) -> RecordingCheck:
    """The recording checked against the model's outputs (labels, count, nodes, kind), as receptances.

    Parameters
    ----------
    model : PelvisModel
    data : FRFData
        As read from the file.
    source : str
        The file, for the messages.

    Raises
    ------
    DataError
        One line: no FRF of the recording is an output of the model (another
        structure, or another model file: ``--model``), some are not, some outputs
        are missing, a channel sits at another node than the model's or along another
        axis, or the FRF kind cannot be converted to receptance.
    """
    labels = [c.label for c in model.outputs]
    name = model.spec.name
    n = len(data.labels)
    foreign = [lab for lab in data.labels if lab not in labels]
    if len(foreign) == n:
        raise DataError(
            f"{source}: none of its {n} FRFs ({_shown(data.labels)}) is an output of model {name!r} "
            f"({_shown(labels, 2)}): a recording of another structure, or give its model file with --model"
        )
    if foreign:
        raise DataError(
            f"{source}: {len(foreign)} of its {n} FRFs are not outputs of model {name!r}: {_shown(foreign)} "
            f"(the model file does not match the recording's channels: it has {len(labels)} outputs; give the"
            " recording's model file with --model)"
        )
    missing = [lab for lab in labels if lab not in data.labels]
    if missing:
        raise DataError(
            f"{source}: holds {n} FRFs, model {name!r} has {len(labels)} outputs; missing: {_shown(missing, 6)}"
        )
    node_of = {c.label: c.node for c in model.outputs}
    nodes = data.response_nodes if len(data.response_nodes) == n else ()  # a file without per-FRF nodes
    for lab, node in zip(data.labels, nodes, strict=True):
        if int(node) != node_of[lab]:
            raise DataError(
                f"{source}: FRF {lab!r} is at node {int(node)}, model {name!r} has it at node {node_of[lab]} "
                f"(a recording of another structure, or another node numbering)"
            )
    _check_drive(model, data, source)
    reversed_ = _check_directions(model, data, source)
    if data.kind not in KIND_POWER:
        raise DataError(f"{source}: FRF kind {data.kind!r} is not a receptance, mobility or accelerance")
    notes = []
    if reversed_:  # the file says these sensors measure along the model's axis reversed: its sign, the model's
        rows = [data.labels.index(lab) for lab in reversed_]
        h, dirs = data.H.copy(), data.response_dirs.copy()
        h[rows], dirs[rows] = -h[rows], -dirs[rows]
        data = replace(data, H=h, response_dirs=dirs)
        notes.append(f"response direction reversed in the file, sign changed to the model's: {_shown(reversed_, 4)}")
    order = [data.labels.index(lab) for lab in labels]
    if order != list(range(n)):
        data = data.select(order)
        notes.append("FRFs put in the model's output order")
    n_file = int(data.frequency_hz.size)
    kind = data.kind
    if kind != "receptance":
        p = KIND_POWER[kind]
        dropped = bool(data.frequency_hz[0] == 0)
        data = data.as_kind("receptance")
        notes.append(
            f"{kind} converted to receptance (divided by {_DIVISOR[p]}"
            + ("; its 0 Hz line cannot be divided and was dropped" if dropped else "")
            + ")"
            + (f"; its g= taken as the noise amplitude of the {model.spec.noise_kind}s" if data.noise_g else "")
        )
    elif data.noise_g and model.spec.noise_kind != "receptance":
        notes.append(f"its g= taken as the noise amplitude of the {model.spec.noise_kind}s (the model's noise_kind)")
    if model.spec.noise_kind != "receptance" and data.frequency_hz[0] == 0:
        data = data.band(float(data.frequency_hz[1]), float(data.frequency_hz[-1]))
        notes.append(f"its 0 Hz line dropped: noise of one amplitude in the {model.spec.noise_kind}s has none there")
    return RecordingCheck(data=data, kind=kind, n_lines_file=n_file, notes=notes)


_DIVISOR = {1: "j omega", 2: "(j omega)^2"}


# --------------------------------------------------------------------------- the lines a command uses


@dataclass(frozen=True)
class LineChoice:
    """The lines taken from a recording.

    Attributes
    ----------
    data : FRFData
        The chosen lines.
    rule : str
        How they were chosen (for the output).
    missing_hz : (k,) ndarray
        Grid frequencies the recording has no line at (the default rule).
    n_available : int
        Lines of the recording (after a conversion) the choice was made from.
    note : str
        Why lines may be missing (a conversion that dropped the 0 Hz line).
    """

    data: FRFData
    rule: str
    missing_hz: NDArray[np.float64]
    n_available: int
    note: str = ""

    @property
    def n_lines(self) -> int:
        """Lines chosen."""
        return int(self.data.frequency_hz.size)

    def describe(self) -> str:
        """One sentence: how many lines, of how many, by which rule, and what was missing."""
        f = self.data.frequency_hz
        span = "" if self.rule == GRID_RULE else f"; {f[0]:g}-{f[-1]:g} Hz"
        text = f"{self.n_lines} of the recording's {self.n_available} lines ({self.rule}{span})"
        if self.missing_hz.size:
            text += f"; not in the recording: {_hz_list(self.missing_hz)}"
            text += f" ({self.note})" if self.note else ""
        return text

    def record(self) -> dict[str, Any]:
        """JSON record (the run's provenance)."""
        return {
            "rule": self.rule,
            "n_lines": self.n_lines,
            "n_available": self.n_available,
            "band_hz": [float(self.data.frequency_hz[0]), float(self.data.frequency_hz[-1])],
            "missing_hz": [float(x) for x in self.missing_hz],
        }


def _hz_list(f: NDArray[np.float64], n: int = 5) -> str:
    shown = ", ".join(f"{x:g}" for x in f[:n]) + (" ..." if f.size > n else "")
    return f"{shown} Hz"


def _axis(f: NDArray[np.float64]) -> str:
    if f.size < 2:
        return f"1 line at {f[0]:g} Hz"
    step = np.diff(f)
    even = np.allclose(step, step[0], rtol=1e-6, atol=1e-9)
    return f"{f.size} lines, {f[0]:g}-{f[-1]:g} Hz" + (f" every {step[0]:.6g} Hz" if even else "")


def choose_lines(
    data: FRFData,
    band: tuple[float, float] | None = None,
    stride: int | None = None,
    source: str = "data",
    note: str = "",
    rule: LineRule | None = None,
) -> LineChoice:
    """The lines of a recording a command uses.

    Parameters
    ----------
    data : FRFData
        The recording (receptances, after :func:`check_recording`).
    band : (f_min, f_max), Hz, optional
        The recording's own lines in this band (every ``stride``-th).
    stride : int, optional
        Every k-th line of the recording (in ``band``, default the whole recording).
    source : str
        The file, for the messages.
    note : str
        Why lines may be missing (e.g. "its 0 Hz line was dropped by the conversion ..."), for the
        messages and :meth:`LineChoice.describe`.
    rule : LineRule, optional
        The model file's default (``[model] lines``, :attr:`ModelSpec.lines`), used without ``band`` and
        ``stride``; default the updating grid.

    Returns
    -------
    LineChoice
        Without ``band`` and ``stride``, by ``rule``: the lines of the updating grid (0-550 Hz every 10 Hz)
        that the recording holds, within 1e-6 Hz, when it holds at least :data:`GRID_SHARE` of them (those it
        lacks are named in :meth:`LineChoice.describe`); or the recording's lines in the rule's band, every
        k-th so that at most its ``max_lines`` remain.

    Raises
    ------
    DataError
        If fewer than :data:`MIN_LINES` lines are chosen (by default: the recording
        holds fewer than :data:`GRID_SHARE` of the grid's lines), naming the
        recording's axis and the options that choose others.
    ParameterError
        If ``band`` is not an increasing pair of frequencies >= 0 or ``stride`` < 1.
    """
    f = data.frequency_hz
    why = f"; {note}" if note else ""
    rule = LineRule(updating=True) if rule is None else rule
    if band is None and stride is None and rule.updating:
        return _grid_lines(data, source, note)
    if band is None and stride is None and rule.band is not None:
        lo, hi = rule.band
        n_in = int(np.count_nonzero((f >= lo) & (f <= hi)))
        k = max(1, -(-n_in // rule.max_lines))
        where = f"the model file's band {lo:g}-{hi:g} Hz ([model] lines)"
        if n_in == 0:
            raise DataError(f"{source}: holds no line in {where} (the recording: {_axis(f)}{why}); {_HINT}")
        return _band_lines(data, lo, hi, k, where, source, note)
    k = 1 if stride is None else int(stride)
    if k < 1:
        raise ParameterError(f"--stride {stride}: must be >= 1")
    if band is None:
        return _band_lines(data, float(f[0]), float(f[-1]), k, "all lines", source, note)
    lo, hi = (float(x) for x in band)
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo < 0 or not lo < hi:
        raise ParameterError(f"--band {lo:g} {hi:g}: must be two frequencies 0 <= F_MIN < F_MAX, Hz")
    if hi < f[0] or lo > f[-1]:
        raise DataError(f"{source}: --band {lo:g} {hi:g} Hz holds no line of the recording ({_axis(f)}{why})")
    return _band_lines(data, lo, hi, k, f"the lines in {lo:g}-{hi:g} Hz", source, note)


_HINT = "choose lines with --band F_MIN F_MAX and --stride K"


def _grid_lines(data: FRFData, source: str, note: str) -> LineChoice:
    """The updating grid's lines that the recording holds (at least :data:`GRID_SHARE` of them)."""
    f = data.frequency_hz
    grid = UPDATING_GRID.frequency_hz
    idx = np.clip(np.searchsorted(f, grid - MATCH_HZ), 0, f.size - 1)
    found = np.abs(f[idx] - grid) <= MATCH_HZ
    need = max(MIN_LINES, int(np.ceil(GRID_SHARE * grid.size)))
    if np.sum(found) < need:
        first = _hz_list(np.asarray(grid[~found], dtype=float), 3)
        why = f"; {note}" if note else ""
        raise DataError(
            f"{source}: holds {int(np.sum(found))} of the updating grid's {grid.size} lines (0-550 Hz every "
            f"10 Hz; none at {first}) where the default needs {need} (the recording: {_axis(f)}{why}); {_HINT}"
        )
    return LineChoice(data.at_lines(idx[found]), GRID_RULE, np.asarray(grid[~found], dtype=float), int(f.size), note)


def _ordinal(k: int) -> str:
    """``2nd``, ``3rd``, ``11th``, ``21st``."""
    suffix = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f"{k}{suffix}"


def _band_lines(data: FRFData, lo: float, hi: float, k: int, where: str, source: str, note: str) -> LineChoice:
    """Every ``k``-th line of the recording in ``[lo, hi]`` Hz (at least :data:`MIN_LINES`)."""
    f = data.frequency_hz
    sel = np.flatnonzero((f >= lo) & (f <= hi))[::k]
    rule = where if k == 1 else f"every {_ordinal(k)} of {where}"
    if sel.size < MIN_LINES:
        why = f"; {note}" if note else ""
        raise DataError(
            f"{source}: {rule} are {sel.size} lines where at least {MIN_LINES} are needed "
            f"(the recording: {_axis(f)}{why}); {_HINT}"
        )
    return LineChoice(data.at_lines(sel), rule, np.zeros(0), int(f.size), note)


def add_line_options(parser: argparse.ArgumentParser) -> None:
    """``--band F_MIN F_MAX`` and ``--stride K``: which lines of a recording a command uses."""
    parser.add_argument(
        "--band",
        type=float,
        nargs=2,
        metavar=("F_MIN", "F_MAX"),
        help="use the recording's own lines in this band, Hz (default: the model file's [model] lines: for the "
        "pelvis the updating grid's 56 lines, 0-550 Hz every 10 Hz, taken from the recording, as the --case runs "
        "use; for other families the recording's lines up to f_max_hz, at most 1000)",
    )
    parser.add_argument(
        "--stride",
        type=int,
        metavar="K",
        help="use every K-th line of the recording (in --band, default all of it)",
    )


def lines_from_args(
    args: argparse.Namespace, recording: RecordingCheck, source: str, rule: LineRule | None = None
) -> LineChoice:
    """:func:`choose_lines` with ``--band`` and ``--stride`` (else the model file's ``rule``); a line lost in
    the conversion named in the errors."""
    return choose_lines(recording.data, args.band, args.stride, source, recording.conversion_note, rule)


#: UFF direction codes of the translations: 1, 2, 3 = x, y, z (negative: the sensor's axis reversed).
_AXES = "xyz"


def _check_drive(model: PelvisModel, data: FRFData, source: str) -> None:
    """The file's reference (the force) against the model's drive: its node, and its axis where both are global.

    A file that gives no reference node (0) is not checked; the axis is checked as the responses' are
    (:func:`_check_directions`): where the model's drive lies along a global axis and the file lists the node
    (dataset 2411) without a frame of its own.
    """
    node, code = int(data.reference_node), int(data.reference_dir)
    drive = model.drive
    if node == 0:
        return
    if node != drive.node:
        raise DataError(
            f"{source}: its FRFs are driven at node {node}, model {model.spec.name!r} has its drive at node "
            f"{drive.node} (a recording with another drive point, or another node numbering)"
        )
    expected = drive.axis_code
    if not _global_codes(data, node, listed=True) or code == 0 or expected == 0:  # no node table: an older file
        return
    if abs(code) != abs(expected):
        raise DataError(
            f"{source}: its FRFs are driven along direction {code} in the file, model {model.spec.name!r} drives"
            f" along {_AXES[abs(expected) - 1]} (direction {expected}): another drive direction"
        )


def _reference_sign(model: PelvisModel, data: FRFData) -> int:
    """+1 when the file's force acts along the model's drive, -1 when against it.

    A drive along a global axis (code ``+-1, +-2, +-3``) is compared with the file's code where the file lists the
    reference node (dataset 2411) without a frame of its own; otherwise the code is taken in the drive's own frame
    (``+1``: along it), as this package writes an oblique drive and wrote every drive before 2026-12-25.
    """
    code, node = int(data.reference_dir), int(data.reference_node)
    sign = -1 if code < 0 else 1
    drive = model.drive.axis_code
    if drive and _global_codes(data, node, listed=True):
        return sign * (1 if drive > 0 else -1)
    return sign


def _global_codes(data: FRFData, node: int, listed: bool = False) -> bool:
    """Whether the file's direction codes at ``node`` are global axes: it gives the node no frame of its own
    (dataset 2420) and, with ``listed``, lists it (dataset 2411)."""
    frame = data.node_directions.get(node)
    own_frame = frame is not None and not np.allclose(frame, np.eye(3))
    return not own_frame and (not listed or node in data.node_coordinates)


def _check_directions(model: PelvisModel, data: FRFData, source: str) -> list[str]:
    """Each FRF's response direction against its output's axis (``DataError`` naming both); the labels of the FRFs
    whose file gives the model's axis reversed.

    Checked where the model's channel lies along a global axis, the file gives the FRF's node no frame of its own
    (dataset 2420; then its codes are local) and a direction at all (code 0: a scalar), and not in a file read as a
    roving hammer's (``meta["reciprocal"]``: its response codes are the hammer's). The axis decides; the sign of
    the FRF is that of the response code times the reference's sign (:func:`_reference_sign`): a reversed one
    (``-1`` for ``+x`` over a reference along the model's drive, a sensor mounted the other way round) is returned
    for its sign to be changed.
    """
    if data.meta.get("reciprocal"):
        return []
    channel = {c.label: c for c in model.outputs}
    ref_sign = _reference_sign(model, data)
    flipped: list[str] = []
    for lab, code, node in zip(data.labels, data.response_dirs, data.response_nodes, strict=True):
        c = channel.get(lab)
        if c is None:
            continue
        expected = c.axis_code
        if int(code) == 0 or expected == 0 or not _global_codes(data, int(node)):
            continue
        if abs(int(code)) != abs(expected):
            raise DataError(
                f"{source}: FRF {lab!r} has response direction {int(code)} in the file, model {model.spec.name!r}"
                f" measures it along {_AXES[abs(expected) - 1]} (direction {expected}): swapped or mislabelled"
                " channels"
            )
        if int(code) * ref_sign == -expected:
            flipped.append(lab)
    return flipped
