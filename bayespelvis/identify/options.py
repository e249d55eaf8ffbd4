"""The options of the rational-fraction estimators (PolyMAX, RFP) in one frozen object.

One set of defaults serves every estimator and the command line (README, "Modal identification"):
orders 2-60 on automatic sub-bands, bias-compensated, LSFD with independent partner residues (a
system without conjugate symmetry, such as Eq. 1 with hysteretic damping, is fitted exactly; a real
system loses nothing but a few degrees of freedom), each pole refined by output error on its own
neighbourhood, and up to two modes added where the fit error still exceeds the noise. These are the
settings that give all 18 modes of the pelvis cases, the close pair 15/16 included
(``tests/identify/test_defaults.py``).

:func:`~bayespelvis.identify.polymax.polymax` and :func:`~bayespelvis.identify.rfp.rfp` take
``options=RationalOptions(...)`` and/or the same names as keywords (``polymax(data, order_max=40)``);
keywords override the fields of ``options``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from numpy.typing import ArrayLike

from bayespelvis.errors import ParameterError
from bayespelvis.identify.stabilization import SelectionCriteria, StabilityCriteria

__all__ = ["LSFD_PARTNERS", "RationalOptions", "resolve_options"]

#: Partner residues of the LSFD step: ``conjugate`` (a real system, ``R^*`` at ``lambda^*``) or
#: ``independent`` (a free complex residue at ``lambda^*``, for systems without conjugate symmetry
#: such as hysteretic damping).
LSFD_PARTNERS = ("conjugate", "independent")


@dataclass(frozen=True)
class RationalOptions:
    """Settings of PolyMAX and RFP (see :func:`~bayespelvis.identify.polymax.polymax` for their meaning).

    Attributes
    ----------
    order_max, order_min, order_step : int
        Orders of the stabilization diagram; ``order_min=None`` (RFP) fits ``order_max`` alone.
    weighting : {"uniform", "rms"} or array_like
        Weights of the equation error per output.
    stability : StabilityCriteria
        Stabilization tolerances (1 % frequency, 5 % damping, MAC 0.98).
    selection : SelectionCriteria
        Clustering of stable poles into modes.
    residuals : tuple of {"lower", "upper"}
        Residual terms of the LSFD step.
    uncertainty : bool
        Linearized standard deviations.
    sigma : float or None
        Noise standard deviation per real part (default: the data's ``g / sqrt 2`` or the fit error).
    subbands : "auto", None or list of (f_min, f_max)
        Sub-bands analysed one by one.
    subband_ratio : float
        Frequency ratio of the automatic sub-bands.
    noise_compensation : bool or float
        Bias compensation of the reduced normal equations (True: the data's declared ``g``).
    lsfd_partner : {"independent", "conjugate"}
        Residues at the partner poles ``lambda^*``.
    refine : bool
        Refine each selected pole by output error on its neighbourhood
        (:func:`~bayespelvis.identify._refine.refine_poles`).
    add_modes : int
        Most modes added where the fit error exceeds the noise (likelihood-ratio test,
        :func:`~bayespelvis.identify._refine.add_modes`); 0 reports such regions only.
    """

    order_max: int = 60
    order_min: int | None = 2
    order_step: int = 1
    weighting: str | ArrayLike = "uniform"
    stability: StabilityCriteria = field(default_factory=StabilityCriteria)
    selection: SelectionCriteria = field(default_factory=SelectionCriteria)
    residuals: tuple[str, ...] = ("lower", "upper")
    uncertainty: bool = True
    sigma: float | None = None
    subbands: str | list[tuple[float, float]] | None = "auto"
    subband_ratio: float = 4.0
    noise_compensation: bool | float = True
    lsfd_partner: str = "independent"
    refine: bool = True
    add_modes: int = 2

    def __post_init__(self) -> None:
        if self.stability is None:
            object.__setattr__(self, "stability", StabilityCriteria())
        if self.selection is None:
            object.__setattr__(self, "selection", SelectionCriteria())
        object.__setattr__(self, "residuals", tuple(self.residuals))
        bad = set(self.residuals) - {"lower", "upper"}
        if bad:
            raise ParameterError(f"residual terms {sorted(bad)} must be 'lower' or 'upper'")
        if self.lsfd_partner not in LSFD_PARTNERS:
            raise ParameterError(f"lsfd_partner {self.lsfd_partner!r} must be one of {LSFD_PARTNERS}")
        if isinstance(self.subbands, str) and self.subbands != "auto":
            raise ParameterError(f"subbands {self.subbands!r} must be 'auto', None or a list of (f_min, f_max)")
        nc = self.noise_compensation
        if not isinstance(nc, bool) and not (isinstance(nc, int | float) and nc >= 0):
            raise ParameterError(f"noise_compensation {nc}: must be a bool or a noise g >= 0")
        if self.sigma is not None and not self.sigma > 0:
            raise ParameterError(f"sigma {self.sigma}: must be positive")
        if int(self.add_modes) != self.add_modes or self.add_modes < 0:
            raise ParameterError(f"add_modes {self.add_modes}: must be an integer >= 0")


def resolve_options(options: RationalOptions | None, overrides: dict[str, Any]) -> RationalOptions:
    """``options`` (default :class:`RationalOptions`) with the keyword ``overrides`` applied.

    Raises
    ------
    ParameterError
        For a keyword that is not an option (named, with the valid ones).
    """
    base = options if options is not None else RationalOptions()
    if not isinstance(base, RationalOptions):
        raise ParameterError(f"options {base!r} must be a RationalOptions")
    names = {f.name for f in dataclasses.fields(RationalOptions)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ParameterError(f"unknown option {unknown[0]!r}; the options are {sorted(names)}")
    return dataclasses.replace(base, **overrides) if overrides else base
