"""FRF data sets: a frequency axis, a set of FRFs, and what each channel is.

:class:`FRFData` is what simulation produces, what UFF files are read into,
and what identification, updating and sampling take. :func:`simulate` makes
one from the model (Eq. 1, optionally with Eq. 8 noise).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import DataError, ParameterError, SpectrumError
from bayespelvis.frf.grids import MODAL_GRID, FrequencyGrid, get_grid
from bayespelvis.frf.noise import PAPER_NOISE_FACTOR, add_eq8_noise, eq8_noise, noise_scale
from bayespelvis.frf.synthesis import frf
from bayespelvis.model.assembly import PelvisModel

__all__ = [
    "FRF_KINDS",
    "KIND_POWER",
    "KIND_UNITS",
    "NOISE_REFERENCES",
    "FRFData",
    "check_frequency_axis",
    "noise_line_scale",
    "recording_grid",
    "simulate",
]

#: Where :func:`simulate` takes ``max|alpha|`` of the Eq. 8 noise amplitude.
NOISE_REFERENCES = ("recording", "grid")

#: FRF types (as UFF 58 declares them by the ordinate's data type).
FRF_KINDS = ("receptance", "mobility", "accelerance", "unknown")
#: Power of ``s`` relating each FRF type to receptance (``H = (j omega)^p alpha``).
KIND_POWER = {"receptance": 0, "mobility": 1, "accelerance": 2}
#: SI unit of each FRF type (and of a noise amplitude ``g`` in it).
KIND_UNITS = {"receptance": "m/N", "mobility": "m/s/N", "accelerance": "m/s^2/N"}


def noise_line_scale(kind: str, omega: ArrayLike) -> NDArray[np.float64] | None:
    """Amplitude in receptance, per line, of Eq. 8 noise whose amplitude is 1 in FRFs of ``kind``.

    Noise ``g e`` added to FRFs of ``kind`` (``H = (j omega)^p alpha``) is ``g e / (j omega)^p`` in the
    receptance ``alpha``: its amplitude at line ``omega`` is ``g s(omega)`` with ``s = omega^-p``, its phase
    stays uniform, so Eq. 8's statistics hold line by line with ``g s``.

    Parameters
    ----------
    kind : str
        A key of :data:`KIND_POWER` (the model file's ``noise_kind``).
    omega : (n_freq,) array_like, rad/s
        Lines of the receptances; > 0 unless ``kind`` is receptance.

    Returns
    -------
    (n_freq,) ndarray, s^p, or None
        None for ``"receptance"`` (one amplitude at every line: callers keep their scalar path).

    Raises
    ------
    DataError
        If ``kind`` is unknown or a line is at 0 Hz for another kind (its receptance noise is infinite).
    """
    if kind not in KIND_POWER:
        raise DataError(f"noise kind {kind!r} must be one of {tuple(KIND_POWER)}")
    if KIND_POWER[kind] == 0:
        return None
    w = np.asarray(omega, dtype=float)
    if w.size and not np.min(w) > 0:
        raise DataError(f"noise constant in {kind} has no receptance amplitude at 0 Hz: drop the 0 Hz line")
    return np.asarray(w ** -float(KIND_POWER[kind]), dtype=float)


def check_frequency_axis(frequency_hz: ArrayLike) -> NDArray[np.float64]:
    """The frequency axis as a float array, Hz, after checking it is 1-d, non-empty, finite, increasing, >= 0.

    Raises
    ------
    DataError
        Naming the first violated condition.
    """
    f = np.asarray(frequency_hz, dtype=float)
    if f.ndim != 1 or f.size == 0:
        raise DataError(f"frequency axis must be a non-empty 1-d array, got shape {f.shape}")
    if not np.all(np.isfinite(f)):
        raise DataError(f"frequency axis has {int(np.sum(~np.isfinite(f)))} non-finite values")
    if np.any(np.diff(f) <= 0):
        i = int(np.argmax(np.diff(f) <= 0))
        raise DataError(f"frequency axis is not strictly increasing: {f[i]} Hz then {f[i + 1]} Hz")
    if f[0] < 0:
        raise DataError(f"frequency axis starts below 0 Hz: {f[0]}")
    return f


@dataclass(frozen=True)
class FRFData:
    """A set of FRFs on one frequency axis.

    Attributes
    ----------
    frequency_hz : (n_freq,) ndarray, Hz
        Strictly increasing, >= 0.
    H : (n_out, n_freq) complex ndarray
        FRFs; m/N for receptance, m/s/N for mobility, m/s^2/N for accelerance.
    kind : str
        One of :data:`FRF_KINDS`.
    labels : tuple of str
        One label per FRF (e.g. ``"ilium_L.p1.x"``).
    response_nodes, response_dirs : (n_out,) ndarray of int
        Node and direction of each response (UFF convention: 1-3 = x, y, z of the
        node's displacement coordinate system, negative for the opposite sense).
    reference_node, reference_dir : int
        Excitation node and direction.
    node_coordinates : dict of int to (3,) ndarray, m
        Where each node is (global frame), when known.
    node_directions : dict of int to (3, 3) ndarray
        Rows: the x, y, z unit vectors of each node's displacement coordinate
        system (identity unless the node measures along an oblique direction).
    noise_g : float or None
        Eq. 8 noise amplitude (m/N), when the data are synthetic and noisy.
    meta : dict
        Free-form provenance (case, f_k, f_c, model, seed, grid).
    """

    frequency_hz: NDArray[np.float64]
    H: NDArray[np.complex128]
    kind: str = "receptance"
    labels: tuple[str, ...] = ()
    response_nodes: NDArray[np.int_] = field(default_factory=lambda: np.zeros(0, dtype=int))
    response_dirs: NDArray[np.int_] = field(default_factory=lambda: np.zeros(0, dtype=int))
    reference_node: int = 0
    reference_dir: int = 0
    node_coordinates: dict[int, NDArray[np.float64]] = field(default_factory=dict)
    node_directions: dict[int, NDArray[np.float64]] = field(default_factory=dict)
    noise_g: float | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        f = check_frequency_axis(self.frequency_hz)
        h = np.asarray(self.H)
        if h.ndim == 1:
            h = h[None, :]
        if h.ndim != 2 or h.shape[1] != f.size:
            raise DataError(f"FRFs have shape {h.shape}, expected (n_out, {f.size})")
        if not np.all(np.isfinite(h)):
            bad = np.argwhere(~np.isfinite(h))[0]
            raise DataError(f"FRF {int(bad[0])} has a NaN or infinite value at {f[bad[1]]} Hz")
        if self.kind not in FRF_KINDS:
            raise DataError(f"FRF kind {self.kind!r} must be one of {FRF_KINDS}")
        n = h.shape[0]
        labels = tuple(self.labels) if self.labels else tuple(f"frf{i + 1}" for i in range(n))
        if len(labels) != n:
            raise DataError(f"{len(labels)} labels for {n} FRFs")
        nodes = np.asarray(self.response_nodes, dtype=int) if len(self.response_nodes) else np.arange(1, n + 1)
        dirs = np.asarray(self.response_dirs, dtype=int) if len(self.response_dirs) else np.ones(n, dtype=int)
        if nodes.shape != (n,) or dirs.shape != (n,):
            raise DataError(f"response nodes/dirs have shapes {nodes.shape}/{dirs.shape}, expected ({n},)")
        object.__setattr__(self, "frequency_hz", f)
        object.__setattr__(self, "H", h.astype(complex))
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "response_nodes", nodes)
        object.__setattr__(self, "response_dirs", dirs)

    @property
    def n_out(self) -> int:
        """Number of FRFs."""
        return int(self.H.shape[0])

    @property
    def omega(self) -> NDArray[np.float64]:
        """Angular frequencies (n_freq,), rad/s."""
        return 2.0 * np.pi * self.frequency_hz

    def band(self, f_min: float, f_max: float) -> FRFData:
        """The lines with ``f_min <= f <= f_max`` (Hz).

        Raises
        ------
        DataError
            If the band holds fewer than 2 lines of the data.
        """
        if not f_min < f_max:
            raise DataError(f"band [{f_min}, {f_max}] Hz: lower edge must be below upper edge")
        sel = (self.frequency_hz >= f_min) & (self.frequency_hz <= f_max)
        if np.sum(sel) < 2:
            raise DataError(
                f"band [{f_min}, {f_max}] Hz is outside the data ({self.frequency_hz[0]}-{self.frequency_hz[-1]} Hz)"
            )
        return self.at_lines(np.flatnonzero(sel))

    def thinned(self, max_lines: int) -> FRFData:
        """Every k-th line, so that at most ``max_lines`` remain (the data itself when it is short)."""
        n = self.frequency_hz.size
        if n <= max_lines:
            return self
        return self.at_lines(np.arange(0, n, int(np.ceil(n / max_lines))))

    def at_lines(self, index: ArrayLike) -> FRFData:
        """The lines ``index`` of the frequency axis (increasing indices)."""
        idx = np.atleast_1d(np.asarray(index, dtype=int))
        n = self.frequency_hz.size
        if idx.size == 0 or idx.min() < 0 or idx.max() >= n or np.any(np.diff(idx) <= 0):
            raise DataError(f"line indices must increase within [0, {n}), got {idx[:5].tolist()} ...")
        return _replace(self, frequency_hz=self.frequency_hz[idx], H=self.H[:, idx])

    def select(self, index: ArrayLike) -> FRFData:
        """A subset of the FRFs (by index)."""
        idx = np.atleast_1d(np.asarray(index, dtype=int))
        if idx.size == 0 or idx.min() < -self.n_out or idx.max() >= self.n_out:
            raise DataError(f"FRF index {idx.tolist()} out of range for {self.n_out} FRFs")
        return _replace(
            self,
            H=self.H[idx],
            labels=tuple(self.labels[i] for i in idx),
            response_nodes=self.response_nodes[idx],
            response_dirs=self.response_dirs[idx],
        )

    def as_kind(self, kind: str) -> FRFData:
        """The same FRFs converted to another type (multiplication by ``(j omega)^p``).

        Converting towards receptance divides by ``j omega``; a 0 Hz line is then dropped.
        """
        if kind not in KIND_POWER or self.kind not in KIND_POWER:
            raise DataError(f"cannot convert {self.kind!r} FRFs to {kind!r}")
        p = KIND_POWER[kind] - KIND_POWER[self.kind]
        data = self if p >= 0 or self.frequency_hz[0] > 0 else self.band(self.frequency_hz[1], self.frequency_hz[-1])
        factor = (1j * data.omega) ** p
        return _replace(data, H=data.H * factor[None, :], kind=kind)


def _replace(data: FRFData, **changes: Any) -> FRFData:
    from dataclasses import replace

    return replace(data, **changes)


def simulate(
    model: PelvisModel,
    theta: ArrayLike,
    grid: str | FrequencyGrid = "modal",
    noise: bool = False,
    rng: np.random.Generator | None = None,
    noise_factor: float = PAPER_NOISE_FACTOR,
    noise_g: float | None = None,
    meta: dict[str, Any] | None = None,
    noise_reference: str = "recording",
) -> FRFData:
    """Synthesize the model's receptances on a grid, optionally with Eq. 8 noise.

    The paper's noise amplitude ``g = 5e-6 max|alpha|`` refers to the recorded
    FRFs, 0-550 Hz every 0.05 Hz (the modal grid): data on a coarser grid are
    lines of that recording and carry its ``g`` (``noise_reference="recording"``,
    the default). ``noise_reference="grid"`` takes ``max|alpha|`` over the
    grid's own lines instead (the definition before 2026-12-16: 23-124 times
    less noise on the 56-line updating grid, which misses most resonance peaks).

    Parameters
    ----------
    model : PelvisModel
    theta : (n_param,) array_like
        Full parameter vector, SI units.
    grid : str or FrequencyGrid
        ``"modal"`` (the recording: 0.05 Hz lines from 0 to the model's ``f_max_hz``; the pelvis: 0-550 Hz),
        ``"screening"`` (12 points), ``"updating"`` (56 points) or a grid.
    noise : bool
        Add Eq. 8 noise.
    rng : numpy.random.Generator, optional
        Required when ``noise`` is True.
    noise_factor : float
        ``g = noise_factor * max|alpha|`` over all FRFs of the reference (paper: 5e-6).
    noise_g : float, optional, m/N (the units of the model file's ``noise_kind``)
        Use this ``g`` instead. With a ``noise_kind`` other than receptance the noise has this amplitude in FRFs
        of that kind (in the receptances ``g omega^-p``; :func:`noise_line_scale`).
    meta : dict, optional
        Provenance stored with the data.
    noise_reference : {"recording", "grid"}
        Where ``max|alpha|`` is taken: the 0.05 Hz recording (default) or the grid's lines.
    """
    if noise_reference not in NOISE_REFERENCES:
        raise ParameterError(f"noise_reference {noise_reference!r} must be one of {NOISE_REFERENCES}")
    g = recording_grid(model) if isinstance(grid, str) and grid == MODAL_GRID.name else get_grid(grid)
    if noise and model.spec.noise_kind != "receptance" and g.frequency_hz[0] == 0:
        # noise of one amplitude in another kind has no receptance amplitude at 0 Hz: that line is left out
        g = FrequencyGrid(g.name, g.frequency_hz[1:])
        meta = {**(meta or {}), "dropped_0_hz": True}
    h = frf(model, theta, g.omega)
    if not np.all(np.isfinite(h)):  # values beyond floating point (an FRFData of them would name no value)
        i, k = np.argwhere(~np.isfinite(h))[0]
        raise SpectrumError(
            f"the model's FRF {model.outputs[i].label!r} is not finite at {g.frequency_hz[k]:g} Hz (values beyond"
            " floating point)"
        )
    g_used = None
    if noise:
        if rng is None:
            raise DataError("noise=True needs an explicit rng (numpy.random.Generator)")
        h, g_used = _noisy(model, theta, g, h, rng, noise_factor, noise_g, noise_reference)
    drive = model.drive
    nodes = {c.node: c.point for c in model.outputs} | {drive.node: drive.point}
    directions = {c.node: np.eye(3) for c in model.outputs if c.label != "drive"}
    # a drive along a global axis has its code in the global frame; an oblique one its own frame (its direction
    # the frame's first axis, code 1); the outputs the global frame
    ref_dir = drive.axis_code or 1
    directions[drive.node] = np.eye(3) if drive.axis_code else _frame(drive.direction)
    dirs = np.array([ref_dir if c.label == "drive" else c.axis_code for c in model.outputs])
    info = {"model": model.spec.name, "grid": g.name}
    if noise:
        info["noise_reference"] = "grid" if noise_reference == "grid" and g.name != MODAL_GRID.name else "recording"
    info.update(meta or {})
    return FRFData(
        frequency_hz=g.frequency_hz.copy(),
        H=h,
        kind="receptance",
        labels=tuple(c.label for c in model.outputs),
        response_nodes=np.array([c.node for c in model.outputs]),
        response_dirs=dirs,
        reference_node=drive.node,
        reference_dir=ref_dir,
        node_coordinates=nodes,
        node_directions=directions,
        noise_g=g_used,
        meta=info,
    )


def _noisy(
    model: PelvisModel,
    theta: ArrayLike,
    grid: FrequencyGrid,
    h: NDArray[np.complex128],
    rng: np.random.Generator,
    factor: float,
    g: float | None,
    reference: str,
) -> tuple[NDArray[np.complex128], float]:
    """Receptances ``h`` with Eq. 8 noise of one amplitude in FRFs of the model's ``noise_kind``, and that ``g``.

    ``g = factor * max|H|`` of the FRFs of that kind on the reference lines (:func:`simulate`): the recording,
    0.05 Hz lines from 0 to the model's ``f_max_hz`` (the pelvis: the modal grid), 0 Hz left out for another kind.
    """
    kind = model.spec.noise_kind
    scale = noise_line_scale(kind, grid.omega)
    if g is None:
        own = not (reference == "recording" and grid.name != MODAL_GRID.name)  # g from the grid's own lines
        ref = grid.omega if own else recording_grid(model).omega
        ref = ref if scale is None else ref[ref > 0]
        h_ref = h if own else frf(model, theta, ref)
        g = noise_scale(h_ref if scale is None else h_ref / noise_line_scale(kind, ref), factor)  # type: ignore[operator]
    if scale is None:
        noisy = add_eq8_noise(h, rng, g=g)
        return noisy.H, noisy.g
    return h + eq8_noise(h.shape, g, rng) * scale, float(g)


def recording_grid(model: PelvisModel) -> FrequencyGrid:
    """The recording Eq. 8's ``max|alpha|`` refers to: lines 0.05 Hz apart from 0 to ``f_max_hz`` ("modal").

    The pelvis (``f_max_hz`` = 550): :data:`~bayespelvis.frf.grids.MODAL_GRID` itself.
    """
    f_max = model.spec.f_max_hz
    if f_max == MODAL_GRID.frequency_hz[-1]:
        return MODAL_GRID
    return FrequencyGrid(MODAL_GRID.name, np.round(np.arange(round(f_max / 0.05) + 1) * 0.05, 10))


def _frame(x_axis: NDArray[np.float64]) -> NDArray[np.float64]:
    """Orthonormal frame (rows x, y, z) whose x axis is ``x_axis``."""
    x = x_axis / np.linalg.norm(x_axis)
    helper = np.eye(3)[int(np.argmin(np.abs(x)))]
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    return np.vstack([x, y, np.cross(x, y)])
