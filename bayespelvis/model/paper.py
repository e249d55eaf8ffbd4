"""The seed paper's published numbers (Tables 1-4, grids, noise, cost weights) as arrays.

Read from ``bayespelvis/data/paper-tables.json`` (a copy of
``shared/reference/paper-tables.json``).
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["paper_tables", "table3_frequencies_hz", "table4_percent"]


@lru_cache(maxsize=1)
def paper_tables() -> dict[str, Any]:
    """The whole JSON document."""
    text = resources.files("bayespelvis").joinpath("data", "paper-tables.json").read_text()
    return dict(json.loads(text))


def table3_frequencies_hz() -> NDArray[np.float64]:
    """Table 3: (18 modes, 7 cases) damped frequencies, Hz, as printed (0.01 Hz)."""
    return np.array(paper_tables()["table3_frequencies_hz"]["values"], dtype=float)


def table4_percent() -> NDArray[np.float64]:
    """Table 4: (18 modes, 7 cases) damping ratios, %, as printed (0.01 %)."""
    return np.array(paper_tables()["table4_damping_percent"]["values"], dtype=float)
