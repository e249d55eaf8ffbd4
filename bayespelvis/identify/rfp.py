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

from typing import Any

from numpy.typing import ArrayLike

from bayespelvis.frf.data import FRFData
from bayespelvis.identify._input import prepare
from bayespelvis.identify._pipeline import identify_rational
from bayespelvis.identify.options import RationalOptions, resolve_options
from bayespelvis.identify.results import IdentifiedModes

__all__ = ["rfp"]


def rfp(
    data: FRFData | tuple[ArrayLike, ArrayLike],
    band: tuple[float, float] | None = None,
    options: RationalOptions | None = None,
    *,
    kind: str | None = None,
    **overrides: Any,
) -> IdentifiedModes:
    """Identify modes with the two-step global RFP.

    Parameters
    ----------
    data : FRFData or (frequency_hz, H)
        FRFs (n_out, n_freq) or (n_out, n_in, n_freq) of any type (declared by the data).
    band : (f_min, f_max), Hz, optional
        Default: the whole axis.
    options : RationalOptions, optional
        All settings; the defaults and meaning are those of :func:`~bayespelvis.identify.polymax.polymax`.
        Here ``order_max`` is the denominator degree (number of poles); ``order_min=None`` (or equal to
        ``order_max``) fits that one order without a stabilization diagram: every stable pole in the
        band is returned, with a warning that none was checked.
    kind : str, optional
        FRF type of a ``(frequency_hz, H)`` pair.
    **overrides
        Fields of :class:`~bayespelvis.identify.options.RationalOptions`, overriding ``options``.

    Returns
    -------
    IdentifiedModes
    """
    opts = resolve_options(options, overrides)
    return identify_rational("rfp", "chebyshev", prepare(data, band, kind=kind), opts)
