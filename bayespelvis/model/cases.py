"""The seven cases of Table 2: combinations of the frequency-dependence factors.

====  =====  =====
case  f_k    f_c
====  =====  =====
1     0      0
2     0      0.5
3     0      1
4     0.5    0
5     1      0
6     0.5    0.5
7     1      1
====  =====  =====
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ParameterError
from bayespelvis.model.assembly import PelvisModel

__all__ = ["CASES", "Case", "get_case"]


@dataclass(frozen=True)
class Case:
    """One case of Table 2.

    Attributes
    ----------
    number : int
        1-7.
    f_k, f_c : float
        Factors of Eqs. 3 and 2.
    """

    number: int
    f_k: float
    f_c: float

    @property
    def name(self) -> str:
        """E.g. ``"case7"``."""
        return f"case{self.number}"

    @property
    def label(self) -> str:
        """E.g. ``"f_k = 1, f_c = 1"``."""
        return f"f_k = {self.f_k:g}, f_c = {self.f_c:g}"

    @property
    def settings(self) -> dict[str, float]:
        """The parameters the case sets, by name: ``{"f_k": ..., "f_c": ...}``."""
        return {"f_k": self.f_k, "f_c": self.f_c}

    def theta(self, model: PelvisModel, base: ArrayLike | None = None) -> NDArray[np.float64]:
        """Full parameter vector of the case: ``base`` (default the nominal values) with this ``f_k, f_c``.

        Parameters
        ----------
        model : PelvisModel
            A model with the paper's factors ``f_k``, ``f_c``.
        base : (n_param,) array_like, optional
            A specimen (:func:`bayespelvis.model.specimens.draw_specimen`) instead of the nominal values.
        """
        theta = model.parameters.vector(self.settings)
        if base is not None:
            b = model.parameters.check(base)
            if b.ndim != 1:
                raise ParameterError(f"base must be one full parameter vector, got shape {b.shape}")
            theta = b.copy()
            theta[model.parameters.indices(self.settings)] = list(self.settings.values())
        return theta


#: The registry of Table 2, keyed by case number.
CASES: dict[int, Case] = {
    c.number: c
    for c in (
        Case(1, 0.0, 0.0),
        Case(2, 0.0, 0.5),
        Case(3, 0.0, 1.0),
        Case(4, 0.5, 0.0),
        Case(5, 1.0, 0.0),
        Case(6, 0.5, 0.5),
        Case(7, 1.0, 1.0),
    )
}


def get_case(case: int | str | Case) -> Case:
    """A case by number (``7``), name (``"case7"``, ``"7"``) or itself.

    Raises
    ------
    ParameterError
        If the case is not one of Table 2's seven.
    """
    if isinstance(case, Case):
        return case
    key: int | None = None
    if isinstance(case, bool):
        key = None
    elif isinstance(case, int):
        key = case
    elif isinstance(case, str):
        s = case.strip().lower().removeprefix("case").strip()
        key = int(s) if s.isdigit() else None
    if key not in CASES:
        raise ParameterError(f"case {case!r} is not one of Table 2's cases 1-7")
    return CASES[key]
