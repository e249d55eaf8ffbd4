"""Identified modes against the truth (the paper's Section 4.3), with errors in percent and in standard deviations.

**Two truths.** The paper's theoretical modes are the fixed point of Eqs. 9-15
(:func:`~bayespelvis.modal.fixed_point.fixed_point_modes`): for each mode the
state-space eigenproblem with ``K + K' omega_r`` and ``C + D / omega_r`` frozen at
the mode's own damped frequency. But Eq. 1 at ``s = j omega`` is exactly
``Q(s) = M s^2 + (C - j K') s + (K + j D)`` with constant complex coefficients, so
the FRF **is** a rational function of ``s`` with 36 poles -- the eigenvalues of
``Q`` (:func:`~bayespelvis.modal.exact.exact_poles`). Its 18 upper poles are not
the conjugates of its 18 lower ones (the coefficients are complex; some lower
poles even have a positive real part, the non-causality of hysteretic damping at
negative frequencies). Any estimator that fits a rational function or a
pole-residue model to the FRFs converges, on noise-free data, to the exact poles,
not to the fixed point. The fixed point freezes ``K' omega`` and ``D / omega`` at the
damped frequency ``omega_r = Im lambda``; the exact pole solves ``Q(lambda) = 0`` with the
complex ``lambda`` itself, i.e. ``omega -> lambda / j = omega_r + j sigma``. Written at
the pole, ``-j K' lambda = K' omega_r + j K' sigma``: the frequency-dependent stiffness
adds a damping-like term ``j K' sigma`` that the fixed point drops, first order in
``K' omega / K = f_k omega / (4 omega_max)``. So with ``f_c = 0`` the frequencies agree
(the difference is second order in ``sigma``) but the damping ratios do not: up to
4.5 % (``f_k = 0.5``) and 8.9 % (``f_k = 1``) relative, growing with the mode's
frequency (mode 18). The hysteretic term ``j D`` (``f_c > 0``) moves the frequencies
too: up to 0.14 % (``f_c = 0.5``) and 0.48 % (``f_c = 1``, mode 8 at 7.5 % damping,
27.999 vs 28.132 Hz). These are the patterns of the paper's SDT errors (Fig. 8:
damping errors driven by ``f_k``, growing from mode 8 to mode 18 and reaching 9 %
at ``f_k = 1``; frequency errors of modes 6-10 growing with ``f_c``, largest for
mode 8): an output-error fit converges to the exact poles, and measured against
the fixed point it shows the difference of the two truths.

:func:`compare` pairs identified modes with a truth (Hungarian algorithm on
``(1 - MAC) + |Delta lambda| / |lambda|``, a pair counts only within
``max_frequency_error``) and reports frequency and damping errors in percent,
in units of the estimator's own standard deviations, and the MAC.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from bayespelvis.identify.results import IdentifiedModes, damping_of, frequency_of
from bayespelvis.modal.tracking import mac_matrix

__all__ = ["ModeComparison", "Truth", "compare", "pelvis_truths"]


@dataclass(frozen=True)
class Truth:
    """Reference modes.

    Attributes
    ----------
    name : str
        ``"fixed_point"`` or ``"exact"``.
    poles : (n_modes,) complex ndarray, rad/s
    shapes : (n_out, n_modes) complex ndarray
        Shapes at the FRF outputs.
    """

    name: str
    poles: NDArray[np.complex128]
    shapes: NDArray[np.complex128]

    @property
    def frequency_hz(self) -> NDArray[np.float64]:
        return frequency_of(self.poles)

    @property
    def damping_ratio(self) -> NDArray[np.float64]:
        return damping_of(self.poles)


@dataclass(frozen=True)
class ModeComparison:
    """Identified modes against one truth.

    Attributes
    ----------
    truth : str
    found : (n_true,) ndarray of bool
    index : (n_true,) ndarray of int
        Identified mode paired with each true mode (-1: not found).
    frequency_error_pct, damping_error_pct : (n_true,) ndarray
        ``100 (x_id - x_true) / x_true`` (NaN when not found).
    frequency_error_sd, damping_error_sd : (n_true,) ndarray
        ``(x_id - x_true) / std(x_id)`` with the estimator's linearized standard deviations.
    mac : (n_true,) ndarray
        MAC of each pair (NaN when not found).
    mac_matrix : (n_true, n_id) ndarray
        MAC of every true against every identified shape.
    extra : (n_extra,) ndarray of int
        Identified modes paired with no true mode.

    nearest : (n_true,) ndarray of int
        Identified mode nearest to each true pole, within ``max_frequency_error`` (-1: none).

    ``switched`` lists the true modes whose identified shape belongs to another true mode.
    """

    truth: str
    found: NDArray[np.bool_]
    index: NDArray[np.intp]
    frequency_error_pct: NDArray[np.float64]
    damping_error_pct: NDArray[np.float64]
    frequency_error_sd: NDArray[np.float64]
    damping_error_sd: NDArray[np.float64]
    mac: NDArray[np.float64]
    mac_matrix: NDArray[np.float64]
    extra: NDArray[np.intp]
    nearest: NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, dtype=np.intp))

    @property
    def n_found(self) -> int:
        """Number of true modes paired with an identified one."""
        return int(np.sum(self.found))

    @property
    def switched(self) -> tuple[int, ...]:
        """1-based true modes whose identified mode has the shape of another true mode (a mode switch).

        A true mode ``k`` is switched when the identified mode nearest to its pole (``nearest``) has its
        largest MAC with a different true mode: two modes exchanged (e.g. 15/16), or one identified pole
        whose shape is that of its neighbour.
        """
        k = np.flatnonzero(self.nearest >= 0)
        if k.size == 0:
            return ()
        best = np.argmax(self.mac_matrix[:, self.nearest[k]], axis=0)
        return tuple(int(t) + 1 for t, b in zip(k, best, strict=True) if b != t)


def compare(identified: IdentifiedModes, truth: Truth, max_frequency_error: float = 0.02) -> ModeComparison:
    """Pair identified modes with the true ones and measure the errors.

    Parameters
    ----------
    identified : IdentifiedModes
    truth : Truth
    max_frequency_error : float
        Largest relative frequency difference of a valid pair (default 2 %).
    """
    lt, li = truth.poles, identified.poles
    n_t, n_i = lt.size, li.size
    m = mac_matrix(truth.shapes, identified.shapes) if n_i else np.zeros((n_t, 0))
    index = np.full(n_t, -1, dtype=np.intp)
    if n_i:
        cost = (1.0 - m) + np.abs(lt[:, None] - li[None, :]) / np.abs(lt)[:, None]
        rows, cols = linear_sum_assignment(cost)
        ft, fi = frequency_of(lt), frequency_of(li)
        for r, c in zip(rows, cols, strict=True):
            if abs(fi[c] - ft[r]) <= max_frequency_error * ft[r]:
                index[r] = c
    found = index >= 0
    nan = np.full(n_t, np.nan)
    fe, ze, fsd, zsd, macs = nan.copy(), nan.copy(), nan.copy(), nan.copy(), nan.copy()
    k = index[found]
    f_id, z_id = identified.frequency_hz[k], identified.damping_ratio[k]
    f_t, z_t = truth.frequency_hz[found], truth.damping_ratio[found]
    fe[found] = 100 * (f_id - f_t) / f_t
    ze[found] = 100 * (z_id - z_t) / z_t
    with np.errstate(divide="ignore", invalid="ignore"):
        fsd[found] = (f_id - f_t) / identified.std_frequency_hz[k]
        zsd[found] = (z_id - z_t) / identified.std_damping_ratio[k]
    macs[found] = m[np.flatnonzero(found), k]
    extra = np.setdiff1d(np.arange(n_i), k).astype(np.intp)
    nearest = np.full(n_t, -1, dtype=np.intp)
    if n_i:
        j = np.argmin(np.abs(lt[:, None] - li[None, :]), axis=1)
        ft, fi = frequency_of(lt), frequency_of(li)
        ok = np.abs(fi[j] - ft) <= max_frequency_error * ft
        nearest[ok] = j[ok]
    return ModeComparison(
        truth=truth.name,
        found=found,
        index=index,
        frequency_error_pct=fe,
        damping_error_pct=ze,
        frequency_error_sd=fsd,
        damping_error_sd=zsd,
        mac=macs,
        mac_matrix=m,
        extra=extra,
        nearest=nearest,
    )


def pelvis_truths(model: object, theta: ArrayLike) -> dict[str, Truth]:
    """The two truths of the pelvis model at ``theta``: fixed point (Eqs. 9-15) and exact poles.

    Shapes at the 28 outputs: ``T theta_r`` for the fixed point, the residues
    ``T phi_k (phi_k^T b)`` (proportional to ``T phi_k``) for the exact poles.
    """
    from bayespelvis.modal.exact import exact_poles
    from bayespelvis.modal.fixed_point import fixed_point_modes

    fp = fixed_point_modes(model, theta)  # type: ignore[arg-type]
    ex = exact_poles(model, theta)  # type: ignore[arg-type]
    return {
        "fixed_point": Truth("fixed_point", fp.poles, fp.shapes_out),
        "exact": Truth("exact", ex.upper, ex.residues[:, : ex.n_modes]),
    }
