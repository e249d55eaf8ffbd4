"""Modal identification from FRFs: PolyMAX, RFP, pole/residue output error, LSFD, indicators.

The numerical core of this subpackage depends on NumPy and SciPy only. Every
estimator takes FRFs of any type (receptance, mobility, accelerance, declared
by the data) over a band and returns a frozen
:class:`~bayespelvis.identify.results.IdentifiedModes` with warnings for what it
could not vouch for.
"""

from bayespelvis.identify.indicators import cmif, cmif_peaks, mmif
from bayespelvis.identify.lsfd import lsfd, modal_synthesis
from bayespelvis.identify.options import RationalOptions
from bayespelvis.identify.poleres import poleres
from bayespelvis.identify.polymax import polymax
from bayespelvis.identify.results import IdentifiedModes, ModeWarning, StabilizationDiagram
from bayespelvis.identify.rfp import rfp
from bayespelvis.identify.stabilization import SelectionCriteria, StabilityCriteria

__all__ = [
    "IdentifiedModes",
    "ModeWarning",
    "RationalOptions",
    "SelectionCriteria",
    "StabilityCriteria",
    "StabilizationDiagram",
    "cmif",
    "cmif_peaks",
    "lsfd",
    "mmif",
    "modal_synthesis",
    "poleres",
    "polymax",
    "rfp",
]
