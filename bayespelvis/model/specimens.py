"""Specimens: parameter vectors of a real subject, drawn away from the book values.

No two pelvises have Table 1's parameters. A synthetic study that takes the
nominal values as the truth tests a fit that starts where the answer is; a
*specimen* draws every physical parameter (a mass, a stiffness, a damping
coefficient, a frequency: the kinds scaled by their nominal) as

    theta_i = nominal_i x U(1 - spread, 1 + spread),

and leaves the dimensionless factors, the absolute parameters (delays) and the
parameters the model file marks ``fixed`` at their nominal values, for the case or
the study to set. The fit knows only the
model file (nominal and prior), never the specimen.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from bayespelvis.errors import ParameterError
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.spec import POSITIVE_KINDS

__all__ = ["DEFAULT_SPREAD", "SCALED_KINDS", "draw_specimen", "specimen_parameters"]

#: Default half-width of the specimen's uniform draw, relative to nominal.
DEFAULT_SPREAD = 0.15
#: Kinds a specimen scales (the others keep their nominal values).
SCALED_KINDS = (*POSITIVE_KINDS, "frequency")


def specimen_parameters(model: PelvisModel) -> tuple[str, ...]:
    """The parameters a specimen draws: those of :data:`SCALED_KINDS` with a nominal > 0 that the model file does
    not mark ``fixed`` (a value it declares known, e.g. a beam's soft support: no version could fit another)."""
    space = model.parameters
    fixed = {p.name for p in model.spec.parameters if p.fixed}
    return tuple(
        n
        for n, k, v in zip(space.names, space.kinds, space.nominal, strict=True)
        if k in SCALED_KINDS and v > 0 and n not in fixed
    )


def draw_specimen(
    model: PelvisModel,
    rng: np.random.Generator,
    spread: float = DEFAULT_SPREAD,
    names: Sequence[str] | None = None,
) -> NDArray[np.float64]:
    """One specimen: the physical parameters drawn about their nominal values.

    Parameters
    ----------
    model : PelvisModel
    rng : numpy.random.Generator
    spread : float
        Half-width of the uniform draw relative to nominal, in (0, 1) (default 0.15: +-15 %).
    names : sequence of str, optional
        Parameters to draw (default :func:`specimen_parameters`).

    Returns
    -------
    (n_param,) ndarray
        Full parameter vector, SI units; the parameters not drawn keep their nominal values.

    Raises
    ------
    ParameterError
        If ``spread`` is not in (0, 1), ``rng`` is not a Generator, or a name is unknown.
    """
    if not isinstance(rng, np.random.Generator):
        raise ParameterError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if not (isinstance(spread, (int, float)) and 0 < spread < 1):
        raise ParameterError(f"spread must lie in (0, 1), got {spread!r}")
    use = specimen_parameters(model) if names is None else tuple(names)
    idx = model.parameters.indices(use)
    theta = model.parameters.nominal.copy()
    theta[idx] *= rng.uniform(1.0 - spread, 1.0 + spread, idx.size)
    return theta
