"""Rational fraction polynomial (RFP) estimator, Eq. 4, in orthogonal (Chebyshev) polynomials.

Two steps as the paper's tool 1 [Richardson & Formenti 1982]: (1) the poles, from
a common denominator for all FRFs fitted by linearized least squares (numerators
eliminated by the reduced normal equations), (2) the residues, by LSFD with
those poles. The polynomials are ``phi_r(s) = j^r T_r(s / (j omega_top))``: real
coefficients in ``s`` (a real system, conjugate pole pairs) and Chebyshev-
orthogonal on the band, the role Forsythe's polynomials play in the original
method (the monomials ``s^r`` are hopelessly ill-conditioned at order 36 and
beyond). Unlike PolyMAX's z-domain model this is an exact rational function of
``s``: on noise-free FRFs of a real-coefficient system it recovers the poles to
rounding error at the true order.
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from bayespelvis.frf.data import FRFData
from bayespelvis.identify._input import check_orders, prepare
from bayespelvis.identify._pipeline import identify_rational
from bayespelvis.identify.results import IdentifiedModes
from bayespelvis.identify.stabilization import SelectionCriteria, StabilityCriteria

__all__ = ["rfp"]


def rfp(
    data: FRFData | tuple[ArrayLike, ArrayLike],
    band: tuple[float, float] | None = None,
    order_max: int = 60,
    order_min: int | None = 2,
    order_step: int = 1,
    weighting: str | ArrayLike = "uniform",
    stability: StabilityCriteria | None = None,
    selection: SelectionCriteria | None = None,
    residuals: tuple[str, ...] = ("lower", "upper"),
    uncertainty: bool = True,
    sigma: float | None = None,
    kind: str | None = None,
    subbands: str | list[tuple[float, float]] | None = "auto",
    subband_ratio: float = 4.0,
    noise_compensation: bool | float = True,
    lsfd_partner: str = "conjugate",
) -> IdentifiedModes:
    """Identify modes with the two-step global RFP.

    Parameters are those of :func:`~bayespelvis.identify.polymax.polymax`; ``order_max``
    is the denominator degree (number of poles). ``order_min=None`` (or equal to
    ``order_max``) fits that one order without a stabilization diagram: every stable
    pole in the band is returned, with a warning that none was checked.
    """
    b = prepare(data, band, kind=kind)
    orders = check_orders(order_max if order_min is None else order_min, order_max, order_step)
    return identify_rational(
        "rfp",
        "chebyshev",
        b,
        orders,
        weighting,
        stability or StabilityCriteria(),
        selection or SelectionCriteria(),
        residuals,
        uncertainty,
        sigma,
        subbands,
        subband_ratio,
        noise_compensation,
        lsfd_partner,
    )
