"""PolyMAX (poly-reference least-squares complex frequency-domain estimator, pLSCF).

Right matrix-fraction model in the z-domain, ``H(omega) = B(z) A(z)^-1`` with
``z = exp(j omega dt)``, ``dt = pi / omega_top`` (``omega_top``: highest line of the
band), real matrix coefficients, one denominator for all outputs, solved for
each order by the reduced normal equations (:mod:`bayespelvis.identify._rational`)
[Peeters, Van der Auweraer, Guillaume, Leuridan 2004]. The poles of every order
form a stabilization diagram; physical poles are selected automatically by
clustering the poles stable in frequency, damping and shape
(:mod:`bayespelvis.identify.stabilization`); mode shapes and residual terms come
from LSFD (:mod:`bayespelvis.identify.lsfd`) with the selected poles.

The z-domain model is not a rational function of ``s``: even on noise-free FRFs
of a finite-order system its poles carry a small bias that shrinks with the
order, which is why the stabilization runs to high orders.
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from bayespelvis.frf.data import FRFData
from bayespelvis.identify._input import check_orders, prepare
from bayespelvis.identify._pipeline import identify_rational
from bayespelvis.identify.results import IdentifiedModes
from bayespelvis.identify.stabilization import SelectionCriteria, StabilityCriteria

__all__ = ["polymax"]


def polymax(
    data: FRFData | tuple[ArrayLike, ArrayLike],
    band: tuple[float, float] | None = None,
    order_max: int = 60,
    order_min: int = 2,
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
    """Identify modes with PolyMAX + LSFD.

    Parameters
    ----------
    data : FRFData or (frequency_hz, H)
        FRFs (n_out, n_freq) or (n_out, n_in, n_freq) of any type (declared by the data).
    band : (f_min, f_max), Hz, optional
        Default: the whole axis.
    order_max, order_min, order_step : int
        Orders of the stabilization diagram (polynomial degree; ``n n_in`` poles each).
    weighting : {"uniform", "rms"} or array_like (n_out,) or (n_out, n_freq)
        Weights of the equation error per output.
    stability : StabilityCriteria, optional
        Default 1 % frequency, 5 % damping, MAC 0.98.
    selection : SelectionCriteria, optional
        Clustering of stable poles.
    residuals : tuple of {"lower", "upper"}
        Residual terms of the LSFD step.
    uncertainty : bool
        Compute linearized standard deviations (:mod:`bayespelvis.identify.uncertainty`).
    sigma : float, optional
        Noise standard deviation per real part (default: from the data's ``noise_g`` or the fit error).
    kind : str, optional
        FRF type of a ``(frequency_hz, H)`` pair.
    subbands : "auto", None or list of (f_min, f_max)
        Sub-bands analysed one by one (each answers for its part of the axis,
        the overlaps cut at their geometric middle) before one global LSFD on the
        band: ``"auto"`` splits the band into overlapping bands of frequency ratio
        ``subband_ratio`` (see :func:`~bayespelvis.identify._pipeline.split_band`),
        None analyses the band in one piece.
    subband_ratio : float
        Frequency ratio of the automatic sub-bands (default 4).
    noise_compensation : bool or float
        Subtract the expected noise term from the reduced normal equations
        (bias-compensated least squares, see :meth:`~bayespelvis.identify._rational.RationalLS.fit`):
        True uses the data's declared Eq. 8 ``g`` (nothing when none is declared),
        a float is the noise ``g`` (``E|e|^2 = g^2``), False turns it off.
    lsfd_partner : {"conjugate", "independent"}
        Residue at the partner pole ``lambda^*`` in the LSFD step: the conjugate
        of ``R`` (a real system, default) or an independent complex residue (a
        system without conjugate symmetry, e.g. hysteretic damping, Eq. 1 with ``f_c > 0``).

    Returns
    -------
    IdentifiedModes
        With the stabilization diagram and warnings for missing, duplicated or unstable poles.
    """
    b = prepare(data, band, kind=kind)
    orders = check_orders(order_min, order_max, order_step)
    return identify_rational(
        "polymax",
        "z",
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
