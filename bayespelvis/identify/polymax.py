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

from typing import Any

from numpy.typing import ArrayLike

from bayespelvis.frf.data import FRFData
from bayespelvis.identify._input import prepare
from bayespelvis.identify._pipeline import identify_rational
from bayespelvis.identify.options import RationalOptions, resolve_options
from bayespelvis.identify.results import IdentifiedModes

__all__ = ["polymax"]


def polymax(
    data: FRFData | tuple[ArrayLike, ArrayLike],
    band: tuple[float, float] | None = None,
    options: RationalOptions | None = None,
    *,
    kind: str | None = None,
    **overrides: Any,
) -> IdentifiedModes:
    """Identify modes with PolyMAX + LSFD.

    Parameters
    ----------
    data : FRFData or (frequency_hz, H)
        FRFs (n_out, n_freq) or (n_out, n_in, n_freq) of any type (declared by the data).
    band : (f_min, f_max), Hz, optional
        Default: the whole axis.
    options : RationalOptions, optional
        All settings (default :class:`~bayespelvis.identify.options.RationalOptions`, the one set of
        defaults of the README); any of its fields may also be given as a keyword, which overrides it:
    kind : str, optional
        FRF type of a ``(frequency_hz, H)`` pair.
    **overrides
        Fields of :class:`~bayespelvis.identify.options.RationalOptions`:

        - ``order_max, order_min, order_step`` (60, 2, 1): orders of the stabilization diagram
          (polynomial degree; ``n n_in`` poles each).
        - ``weighting`` ("uniform"): ``"uniform"``, ``"rms"`` or array_like (n_out,) or (n_out, n_freq),
          weights of the equation error per output.
        - ``stability`` (StabilityCriteria()): 1 % frequency, 5 % damping, MAC 0.98.
        - ``selection`` (SelectionCriteria()): clustering of stable poles.
        - ``residuals`` (("lower", "upper")): residual terms of the LSFD step.
        - ``uncertainty`` (True): linearized standard deviations (:mod:`bayespelvis.identify.uncertainty`).
        - ``sigma`` (None): noise standard deviation per real part (default: from the data's ``noise_g``
          or the fit error).
        - ``subbands`` ("auto"): sub-bands analysed one by one (each answers for its part of the axis,
          the overlaps cut at their geometric middle) before one global LSFD on the band: ``"auto"``
          splits the band into overlapping bands of frequency ratio ``subband_ratio`` (4; see
          :func:`~bayespelvis.identify._pipeline.split_band`), None analyses the band in one piece.
        - ``noise_compensation`` (True): subtract the expected noise term from the reduced normal
          equations (bias-compensated least squares, see :meth:`~bayespelvis.identify._rational.RationalLS.fit`):
          True uses the data's declared Eq. 8 ``g`` (nothing when none is declared), a float is the
          noise ``g`` (``E|e|^2 = g^2``), False turns it off.
        - ``lsfd_partner`` ("independent"): residue at the partner pole ``lambda^*`` in the LSFD step, an
          independent complex residue (a system without conjugate symmetry, e.g. hysteretic damping,
          Eq. 1 with ``f_c > 0``) or ``"conjugate"`` (``R^*``, a real system).
        - ``refine`` (True): each selected pole refined by output error on its neighbourhood, the rest of
          the model held (:func:`~bayespelvis.identify._refine.refine_poles`).
        - ``add_modes`` (2): most modes added where the fit error exceeds the noise, each kept when the
          likelihood-ratio test passes (:func:`~bayespelvis.identify._refine.add_modes`); a mode added
          next to a selected one means two modes had merged into one stable pole (a ``"merged"``
          warning naming both).

    Returns
    -------
    IdentifiedModes
        With the stabilization diagram and warnings (:class:`~bayespelvis.identify.results.ModeWarning`)
        for merged, missing, duplicated or unstable poles.

    Raises
    ------
    ParameterError
        An unknown keyword or a bad option value, named.
    """
    opts = resolve_options(options, overrides)
    return identify_rational("polymax", "z", prepare(data, band, kind=kind), opts)
