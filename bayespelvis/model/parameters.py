"""The vector <-> name map of a model's parameters, with their kinds, units and nominal values.

The names, kinds and units come from the model file (``[parameters.NAME]``);
:class:`ParameterSpace` is the single object that maps a parameter vector to
names everywhere in the package.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ParameterError
from bayespelvis.model.spec import UNIT_KINDS

__all__ = ["KIND_UNITS", "ParameterSpace"]

#: SI unit of each parameter kind (the inverse of :data:`bayespelvis.model.spec.UNIT_KINDS`).
KIND_UNITS: dict[str, str] = {kind: unit for unit, kind in UNIT_KINDS.items()}


@dataclass(frozen=True)
class ParameterSpace:
    """Ordered set of named physical parameters with their kinds and nominal values.

    Parameters
    ----------
    names : tuple of str
        Parameter names, in vector order.
    kinds : tuple of str
        One of the kinds of :data:`KIND_UNITS` per name (``"mass"``, ``"stiffness"``, ...).
    nominal : (n,) ndarray
        Nominal values in SI units.
    unit_labels : tuple of str, optional
        SI unit per name (default: the unit of each kind).

    Notes
    -----
    A *full* vector has one entry per name. :meth:`subset` gives the space of a
    reduced parameterisation (e.g. version A) whose :meth:`expand` fills the
    remaining entries from fixed values.
    """

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    nominal: NDArray[np.float64]
    unit_labels: tuple[str, ...] = field(default=(), repr=False)
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(set(self.names)) != len(self.names):
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise ParameterError(f"parameter names must be unique, repeated: {dup}")
        if len(self.kinds) != len(self.names):
            raise ParameterError(f"kinds has {len(self.kinds)} entries for {len(self.names)} names")
        for name, kind in zip(self.names, self.kinds, strict=True):
            if kind not in KIND_UNITS:
                raise ParameterError(f"parameter {name!r} has kind {kind!r}, must be one of {sorted(KIND_UNITS)}")
        nominal = np.array(self.nominal, dtype=float)
        nominal.setflags(write=False)
        if nominal.shape != (len(self.names),):
            raise ParameterError(f"nominal has shape {nominal.shape}, expected ({len(self.names)},)")
        object.__setattr__(self, "nominal", nominal)
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(self.names)})
        if not self.unit_labels:
            object.__setattr__(self, "unit_labels", tuple(KIND_UNITS[k] for k in self.kinds))
        elif len(self.unit_labels) != len(self.names):
            raise ParameterError(f"units has {len(self.unit_labels)} entries for {len(self.names)} names")

    @property
    def size(self) -> int:
        """Number of parameters."""
        return len(self.names)

    def units(self) -> tuple[str, ...]:
        """SI unit of each parameter, in vector order."""
        return self.unit_labels

    def index(self, name: str) -> int:
        """Position of parameter ``name`` in the vector."""
        try:
            return self._index[name]
        except KeyError:
            raise ParameterError(f"unknown parameter {name!r}; known: {', '.join(self.names)}") from None

    def indices(self, names: Iterable[str]) -> NDArray[np.intp]:
        """Positions of several parameters."""
        return np.array([self.index(n) for n in names], dtype=np.intp)

    def of_kind(self, kind: str) -> tuple[str, ...]:
        """Names of all parameters of one kind."""
        if kind not in KIND_UNITS:
            raise ParameterError(f"kind {kind!r} must be one of {sorted(KIND_UNITS)}")
        return tuple(n for n, k in zip(self.names, self.kinds, strict=True) if k == kind)

    def vector(self, values: Mapping[str, float] | None = None, **overrides: float) -> NDArray[np.float64]:
        """Full parameter vector: the nominal values, updated by name.

        Parameters
        ----------
        values : mapping of str to float, optional
            Values by name, SI units. Unknown names raise :class:`ParameterError`.
        **overrides : float
            More values by name (e.g. ``f_k=1.0``).
        """
        theta = self.nominal.copy()
        for source in (values or {}, overrides):
            for name, value in source.items():
                theta[self.index(name)] = float(value)
        return theta

    def as_dict(self, theta: ArrayLike) -> dict[str, float]:
        """Name -> value of one parameter vector."""
        t = self.check(theta)
        if t.ndim != 1:
            raise ParameterError(f"as_dict takes one vector, got shape {t.shape}")
        return {n: float(v) for n, v in zip(self.names, t, strict=True)}

    def check(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Validate a vector (n,) or batch (n_batch, n) of parameters and return it as float.

        Raises
        ------
        ParameterError
            If the last axis does not have one entry per parameter or a value is not finite.
        """
        t = np.asarray(theta, dtype=float)
        if t.ndim not in (1, 2) or t.shape[-1] != self.size:
            raise ParameterError(
                f"parameter vector has shape {t.shape}, expected ({self.size},) or (n_batch, {self.size})"
            )
        if not np.all(np.isfinite(t)):
            bad = np.argwhere(~np.isfinite(np.atleast_2d(t)))[0]
            raise ParameterError(f"parameter {self.names[bad[-1]]!r} is not finite: {np.atleast_2d(t)[tuple(bad)]}")
        return t

    def subset(self, names: Sequence[str]) -> ParameterSpace:
        """The space of a subset of the parameters, in the given order."""
        idx = self.indices(names)
        return ParameterSpace(
            names=tuple(names),
            kinds=tuple(self.kinds[i] for i in idx),
            nominal=self.nominal[idx],
            unit_labels=tuple(self.unit_labels[i] for i in idx),
        )

    def expand(self, sub: ParameterSpace, theta_sub: ArrayLike, fixed: ArrayLike | None = None) -> NDArray[np.float64]:
        """Full vector(s) from the values of a subset, the rest from ``fixed``.

        Parameters
        ----------
        sub : ParameterSpace
            A space returned by :meth:`subset`.
        theta_sub : (n_sub,) or (n_batch, n_sub) array_like
            Values of the subset parameters.
        fixed : (n,) array_like, optional
            Full vector giving the parameters that are not in ``sub``
            (default: the nominal values).
        """
        t_sub = sub.check(theta_sub)
        base = self.nominal if fixed is None else self.check(fixed)
        out = np.broadcast_to(base, (*t_sub.shape[:-1], self.size)).copy()
        out[..., self.indices(sub.names)] = t_sub
        return out
