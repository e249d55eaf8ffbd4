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
from numpy.typing import NDArray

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

    def theta(self, model: PelvisModel) -> NDArray[np.float64]:
        """Full parameter vector of the case: the model's nominal values with this ``f_k, f_c``."""
        return model.parameters.vector(f_k=self.f_k, f_c=self.f_c)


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
