"""The natural scale of each parameter, shared by the optimisers and the sampler.

Fits and samplers work in dimensionless coordinates ``x = theta / scale``:

* masses, stiffnesses, damping coefficients and frequencies (the kinds a
  specimen scales, :data:`~bayespelvis.model.specimens.SCALED_KINDS`): their
  nominal value (> 0 by the loader);
* dimensionless factors (``unit = "1"``): 1, except the damping ratios of modal
  damping (:class:`~bayespelvis.model.terms.ModalDamping`) with a nominal > 0,
  which are relative to it: a ratio spans decades (a resonance peak goes as
  ``1 / zeta``), and a unit scale would let an optimiser's first step of 0.01
  move a ratio of 3e-4 thirty-fold;
* other absolute parameters, which may be 0 (a delay): the width of their
  prior's support when it is finite, else ``|nominal|``, else 1.
"""

from __future__ import annotations

import numpy as np

from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.spec import POSITIVE_KINDS

__all__ = ["RELATIVE_KINDS", "parameter_scale"]

#: Kinds measured relative to their nominal value.
RELATIVE_KINDS = (*POSITIVE_KINDS, "frequency")


def parameter_scale(model: PelvisModel, name: str) -> tuple[float, bool]:
    """``(scale, relative)`` of one parameter: its scale in SI units and whether it is the nominal.

    Parameters
    ----------
    model : PelvisModel
    name : str
    """
    space = model.parameters
    i = space.index(name)
    kind, nominal = space.kinds[i], float(space.nominal[i])
    if kind in RELATIVE_KINDS and nominal > 0:
        return nominal, True
    if kind == "factor":
        md = model.modal_damping
        if md is not None and name in md.parameters and nominal > 0:
            return nominal, True
        return 1.0, False
    prior = model.spec.parameter(name).prior
    lo, hi = prior.support() if prior is not None else (0.0, np.inf)
    if np.isfinite(hi - lo) and hi > lo:
        return float(hi - max(lo, 0.0)), False
    return (abs(nominal) if nominal != 0 else 1.0), False
