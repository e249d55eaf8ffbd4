"""The cost landscape: one-parameter sweeps of Eq. 6 (Fig. 12) and where its local minima come from.

Fig. 12 fixes all parameters but one at their nominal (true) values and sweeps
the remaining one from -20 % to +20 %. :func:`parameter_sweeps` does this for
any set of parameters; :func:`sweep_minima` finds the interior local minima of
each curve; :func:`line_crossings` finds, along a sweep, where a damped
natural frequency of the model crosses a line of the grid of the data, and
:func:`mode_gaps` where two modes come closest.

The mechanism: near a line ``omega_k`` a lightly damped mode ``r`` contributes
``R_r / (j omega_k - lambda_r)``, whose size at the line is ``|R_r| / sigma_r``
when the mode sits on the line and ``|R_r| / |omega_k - omega_r|`` otherwise.
The residual at that line therefore peaks when the model's mode crosses it
(unless the true mode is within ~``sigma_r`` of the line too): every line
between a model mode and its true value is a wall of height ~``(R_r /
sigma_r)^2``, and the cost between two walls has its own minimum. Closely
spaced modes (9/10 at 43-47 Hz, 15/16 at 264-283 Hz) share their interval or
change order when a parameter moves them, which adds minima where the two
swap roles.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import find_peaks

from bayespelvis.errors import ParameterError
from bayespelvis.frf.data import FRFData
from bayespelvis.modal.exact import exact_poles
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.update.cost import UpdateCost

__all__ = ["LineCrossing", "Sweep", "line_crossings", "mode_gaps", "parameter_sweeps", "sweep_minima"]


@dataclass(frozen=True)
class Sweep:
    """Eq. 6 along one-parameter sweeps about a centre.

    Attributes
    ----------
    names : tuple of str
        Swept parameters, one curve each.
    offset : (n_points,) ndarray
        Relative change ``theta / theta_centre - 1`` (absolute change for a
        parameter whose centre value is 0).
    relative : (n_names,) ndarray of bool
        Whether each curve's offset is relative.
    cost : (n_names, n_points) ndarray, (m/N)^2
        Eq. 6 on the grid of the data.
    centre : (n_param,) ndarray
        Centre parameter vector, SI units.
    minima : tuple of tuple of int
        Interior local minima of each curve (indices into ``offset``), see :func:`sweep_minima`.
    parameter_names : tuple of str
        Names of the entries of ``centre``.
    """

    names: tuple[str, ...]
    offset: NDArray[np.float64]
    relative: NDArray[np.bool_]
    cost: NDArray[np.float64]
    centre: NDArray[np.float64]
    minima: tuple[tuple[int, ...], ...]
    parameter_names: tuple[str, ...]

    def values(self, name: str) -> NDArray[np.float64]:
        """The swept values of one parameter (SI units)."""
        i = self.names.index(name)
        c = self.centre_value(name)
        return np.asarray(c * (1 + self.offset) if self.relative[i] else c + self.offset, dtype=float)

    def centre_value(self, name: str) -> float:
        """Centre value of one parameter (SI units)."""
        return float(self.centre[self.parameter_names.index(name)])

    @property
    def spurious(self) -> tuple[str, ...]:
        """Parameters whose curve has a local minimum away from the centre (more than 1.5 steps off)."""
        step = float(np.median(np.diff(self.offset)))
        return tuple(
            name
            for name, mins in zip(self.names, self.minima, strict=True)
            if any(abs(self.offset[i]) > 1.5 * step for i in mins)
        )


def sweep_minima(curve: ArrayLike, depth: float = 1e-3) -> tuple[int, ...]:
    """Interior local minima of a sampled positive curve, ignoring dips shallower than ``depth`` (relative).

    A minimum must be lower than the curve on both sides by the factor
    ``1 + depth`` (its prominence in ``log(curve)``, ``scipy.signal.find_peaks``).

    Parameters
    ----------
    curve : (n,) array_like
        Positive values (a cost).
    depth : float
    """
    y = np.asarray(curve, dtype=float)
    if y.ndim != 1 or y.size < 3:
        raise ParameterError(f"a curve needs at least 3 points, got shape {y.shape}")
    if np.any(~np.isfinite(y)) or np.any(y <= 0):
        raise ParameterError("a curve must be finite and positive")
    peaks, _ = find_peaks(-np.log(y), prominence=np.log1p(depth))
    return tuple(int(i) for i in peaks)


def parameter_sweeps(
    model: PelvisModel,
    data: FRFData,
    centre: ArrayLike,
    names: Sequence[str] | None = None,
    span: float = 0.2,
    n_points: int = 201,
    depth: float = 1e-3,
) -> Sweep:
    """Eq. 6 along one-parameter sweeps ``-span..+span`` about ``centre`` (Fig. 12).

    Parameters
    ----------
    model : PelvisModel
    data : FRFData
        The "measured" FRFs (any grid).
    centre : (n_param,) array_like
        Centre vector (Fig. 12: the true parameters of case 7), SI units.
    names : sequence of str, optional
        Parameters to sweep (default: all of the model's).
    span : float
        Half-range, relative (0.2: +-20 %); absolute for a parameter whose centre is 0.
    n_points : int
        Points per sweep (odd, so that the centre is one of them).
    depth : float
        Relative depth below which a dip is not a minimum (:func:`sweep_minima`).

    Returns
    -------
    Sweep
    """
    if not 0 < span < 1:
        raise ParameterError(f"span must lie in (0, 1), got {span}")
    if not (isinstance(n_points, int) and n_points >= 3 and n_points % 2 == 1):
        raise ParameterError(f"n_points must be an odd integer >= 3, got {n_points!r}")
    space = model.parameters
    c = space.check(centre).astype(float)
    if c.ndim != 1:
        raise ParameterError(f"centre must be one parameter vector, got shape {c.shape}")
    swept = tuple(space.names if names is None else names)
    space.indices(swept)
    cost = UpdateCost(model, data, space.names, fixed=c)
    offset = np.linspace(-span, span, n_points)
    curves = np.empty((len(swept), n_points))
    relative = np.array([c[space.index(n)] != 0 for n in swept])
    x_c = cost.x_of(c)
    for i, name in enumerate(swept):
        j = space.index(name)
        for k, d in enumerate(offset):
            x = x_c.copy()
            x[j] = x_c[j] * (1 + d) if relative[i] else x_c[j] + d
            curves[i, k] = cost.cost(x)
    minima = tuple(sweep_minima(y, depth) for y in curves)
    return Sweep(swept, offset, relative, curves, c, minima, space.names)


@dataclass(frozen=True)
class LineCrossing:
    """A damped natural frequency of the model crossing a grid line along a sweep.

    Attributes
    ----------
    offset : float
        Sweep offset of the crossing (interpolated).
    mode : int
        1-based mode number (by increasing damped frequency).
    line_hz : float
        The line crossed, Hz.
    """

    offset: float
    mode: int
    line_hz: float


def _sweep_frequencies(
    model: PelvisModel, centre: NDArray[np.float64], name: str, values: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Damped natural frequencies (n_points, n_dof), Hz, sorted, along one sweep (exact poles)."""
    space = model.parameters
    j = space.index(name)
    out = []
    for v in values:
        t = centre.copy()
        t[j] = v
        out.append(exact_poles(model, t).frequency_hz[: model.n_dof])
    return np.array(out)  # (n_points, n_modes), sorted by frequency


def line_crossings(
    model: PelvisModel, sweep: Sweep, name: str, lines_hz: ArrayLike, stride: int = 1
) -> tuple[LineCrossing, ...]:
    """Where the model's damped frequencies cross grid lines along one sweep.

    Parameters
    ----------
    model : PelvisModel
    sweep : Sweep
    name : str
        One of ``sweep.names``.
    lines_hz : (n_lines,) array_like, Hz
        The lines of the data's grid.
    stride : int
        Use every ``stride``-th sweep point (the exact poles cost ~2 ms each).
    """
    if name not in sweep.names:
        raise ParameterError(f"{name!r} was not swept; swept: {list(sweep.names)}")
    lines = np.asarray(lines_hz, dtype=float)
    idx = np.arange(0, sweep.offset.size, max(1, int(stride)))
    freqs = _sweep_frequencies(model, sweep.centre, name, sweep.values(name)[idx])
    off = sweep.offset[idx]
    out = []
    for r in range(freqs.shape[1]):
        f = freqs[:, r]
        for line in lines:
            s = np.sign(f - line)
            for k in np.flatnonzero(s[:-1] * s[1:] < 0):
                t = (line - f[k]) / (f[k + 1] - f[k])
                out.append(LineCrossing(float(off[k] + t * (off[k + 1] - off[k])), r + 1, float(line)))
    return tuple(sorted(out, key=lambda c: c.offset))


def mode_gaps(
    model: PelvisModel, sweep: Sweep, name: str, pairs: Sequence[tuple[int, int]] = ((9, 10), (15, 16)), stride: int = 1
) -> dict[tuple[int, int], tuple[float, float]]:
    """Smallest frequency gap of mode pairs along a sweep: ``{(r, s): (offset, gap_hz)}``.

    Parameters
    ----------
    model : PelvisModel
    sweep : Sweep
    name : str
    pairs : sequence of (int, int)
        1-based mode numbers (default: the close pairs 9/10 and 15/16).
    stride : int
    """
    idx = np.arange(0, sweep.offset.size, max(1, int(stride)))
    freqs = _sweep_frequencies(model, sweep.centre, name, sweep.values(name)[idx])
    out = {}
    for r, s in pairs:
        gap = freqs[:, s - 1] - freqs[:, r - 1]
        k = int(np.argmin(gap))
        out[(r, s)] = (float(sweep.offset[idx][k]), float(gap[k]))
    return out
