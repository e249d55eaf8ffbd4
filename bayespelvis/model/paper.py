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

__all__ = ["PAPER_PARAMETERS_18", "PAPER_PARAMETERS_20", "paper_tables", "table3_frequencies_hz", "table4_percent"]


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


#: The paper's 18 updating parameters (Section 3.3.1, version A), in the order of ``paper-tables.json``.
PAPER_PARAMETERS_18: tuple[str, ...] = (
    "m_ili_L",
    "m_ili_R",
    "m_sac",
    "k_il_L",
    "k_as_L",
    "k_ss_L",
    "k_st_L",
    "k_ps_L",
    "k_il_R",
    "k_as_R",
    "k_ss_R",
    "k_st_R",
    "k_ps_R",
    "k_ph",
    "k_pv",
    "c_s_L",
    "c_s_R",
    "c_p",
)
#: Version B: the 18 plus the frequency-dependence factors of Eqs. 2-3.
PAPER_PARAMETERS_20: tuple[str, ...] = (*PAPER_PARAMETERS_18, "f_k", "f_c")
