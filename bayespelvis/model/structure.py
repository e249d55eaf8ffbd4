"""What a structure family hands to the rest of the model: linear matrices, channels, points.

Every assembled matrix is linear in its physical parameters,
``A(theta) = A_0 + sum_p theta_p B_p`` (:class:`LinearMatrix`), so its
derivative ``dA/dtheta_p = B_p`` is exact and exposed. A family
(:mod:`bayespelvis.model.families`) builds ``M``, ``K``, ``C``, the output map
and the input vector from the file's ``[geometry]`` and returns them as a
:class:`Structure`, together with a way to find the displacement of a named
point (for the terms that attach something at a point: sensor masses,
supports, resonators).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bayespelvis.errors import ModelError

__all__ = ["Channel", "LinearMatrix", "Structure"]


@dataclass(frozen=True)
class LinearMatrix:
    """A symmetric system matrix affine in named parameters, ``A = A_0 + sum_p theta_p B_p``.

    Parameters
    ----------
    name : str
        ``"M"``, ``"K"``, ``"C"`` or the name of an added matrix.
    parameters : tuple of str
        Names of the parameters ``p`` (entries of the model's parameter space).
    basis : (n_p, n_dof, n_dof) ndarray
        ``dA/dtheta_p``, symmetric.
    factors : (n_rank, n_dof) ndarray, optional
        Vectors ``g_i`` with ``A = sum_i w_i g_i g_i^T``, when the matrix is a sum
        of rank-one terms (dashpots); lets FRF solvers use its low rank.
    weights : (n_p, n_rank) ndarray, optional
        ``w_i = sum_p theta_p weights[p, i]``.
    constant : (n_dof, n_dof) ndarray, optional
        ``A_0``, the part that no parameter scales (default zero); a matrix with
        a constant part is never factored.
    """

    name: str
    parameters: tuple[str, ...]
    basis: NDArray[np.float64]
    factors: NDArray[np.float64] | None = None
    weights: NDArray[np.float64] | None = None
    constant: NDArray[np.float64] | None = None
    diagonal: bool = field(init=False)
    _flat: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        b = np.array(self.basis, dtype=float)
        if b.ndim != 3 or b.shape[0] != len(self.parameters) or b.shape[1] != b.shape[2]:
            raise ModelError(
                f"matrix {self.name!r}: basis has shape {b.shape}, expected ({len(self.parameters)}, n, n)"
            )
        scale = max(1.0, float(np.abs(b).max())) if b.size else 1.0
        if not np.allclose(b, b.transpose(0, 2, 1), rtol=0, atol=1e-12 * scale):
            raise ModelError(f"matrix {self.name!r}: basis matrices must be symmetric")
        b.setflags(write=False)
        object.__setattr__(self, "basis", b)
        n = b.shape[1]
        if self.constant is not None:
            a0 = np.array(self.constant, dtype=float)
            if a0.shape != (n, n) or not np.allclose(a0, a0.T, rtol=0, atol=1e-12 * max(1.0, np.abs(a0).max())):
                raise ModelError(f"matrix {self.name!r}: constant part must be a symmetric ({n}, {n}) array")
            if self.factors is not None:
                raise ModelError(f"matrix {self.name!r}: a matrix with a constant part cannot be factored")
            a0.setflags(write=False)
            object.__setattr__(self, "constant", a0)
        off = np.concatenate([b, (np.zeros((0, n, n)) if self.constant is None else self.constant[None])])
        off = off.copy()
        off[:, np.arange(n), np.arange(n)] = 0.0
        object.__setattr__(self, "diagonal", not np.any(off))
        object.__setattr__(self, "_flat", b.reshape(b.shape[0], n * n))

    @property
    def n_dof(self) -> int:
        """Size of the matrix."""
        return int(self.basis.shape[1])

    def evaluate(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """The matrix for parameter values (n_p,) or a batch (n_batch, n_p)."""
        n = self.n_dof
        out = (values @ self._flat).reshape(*values.shape[:-1], n, n)
        return out if self.constant is None else out + self.constant

    def with_part(self, parameter: str, part: NDArray[np.float64]) -> LinearMatrix:
        """The matrix plus ``theta_parameter part`` (a new parameter, or added to one it has).

        The result keeps the rank-one factors only when ``part`` is itself zero.
        """
        p = np.asarray(part, dtype=float)
        if parameter in self.parameters:
            basis = self.basis.copy()
            basis[self.parameters.index(parameter)] += p
            names = self.parameters
            weights = None
        else:
            basis = np.concatenate([self.basis, p[None]])
            names = (*self.parameters, parameter)
            weights = None if self.weights is None else np.vstack([self.weights, np.zeros(self.weights.shape[1])])
        factored = self.factors is not None and not np.any(p)
        return LinearMatrix(
            self.name,
            names,
            basis,
            factors=self.factors if factored else None,
            weights=weights if factored else None,
            constant=self.constant,
        )


@dataclass(frozen=True)
class Channel:
    """A measurement or excitation channel: a point and a direction.

    Attributes
    ----------
    label : str
        E.g. ``"ilium_L.p1.x"`` or ``"drive"``.
    body : str
        The body (or structural member) the point belongs to.
    point : (3,) ndarray, m
    direction : (3,) ndarray
        Unit vector.
    node : int
        Node number used in UFF files (one per point, 1-based).
    """

    label: str
    body: str
    point: NDArray[np.float64]
    direction: NDArray[np.float64]
    node: int

    @property
    def axis_code(self) -> int:
        """The UFF direction code of the channel in the global frame: ``+-1, +-2, +-3`` along ``+-x, +-y, +-z``;
        0 when it lies along no global axis."""
        axis = np.flatnonzero(np.isclose(np.abs(self.direction), 1.0))
        if axis.size != 1:
            return 0
        return (int(axis[0]) + 1) * int(np.sign(self.direction[axis[0]]))


@dataclass(frozen=True)
class Structure:
    """What a family assembles: the matrices, the outputs, the input and the point map.

    Attributes
    ----------
    matrices : tuple of LinearMatrix
        At least ``M``, ``K``, ``C``.
    outputs : tuple of Channel
    output_map : (n_out, n_dof) ndarray
        Receptance outputs ``y = T q``.
    input_vector : (n_dof,) ndarray
        Generalised force of a unit drive force.
    drive : Channel
    dof_labels : tuple of str
    point_rows : callable
        ``point_rows(ref, path) -> (3, n_dof)`` ndarray: the rows giving the x, y, z
        displacement of the point ``ref`` (a point name such as ``"sacrum.p1"``, or a
        family-specific table); raises :class:`ModelError` naming ``path``.
    point_names : tuple of str
        The named points (for messages and for ``points = "measurement"``).
    measurement_points : tuple of str
        The points that carry the measurement channels.
    """

    matrices: tuple[LinearMatrix, ...]
    outputs: tuple[Channel, ...]
    output_map: NDArray[np.float64]
    input_vector: NDArray[np.float64]
    drive: Channel
    dof_labels: tuple[str, ...]
    point_rows: Callable[[Any, str], NDArray[np.float64]]
    point_names: tuple[str, ...]
    measurement_points: tuple[str, ...]
