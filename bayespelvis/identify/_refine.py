"""Local output-error refinement of selected poles, and modes added where the fit error exceeds the noise.

PolyMAX and RFP minimise an equation error, which weights the fit by ``|A(omega)|^2``: near a
cluster of lightly damped poles the weight is tiny, and two modes 2.6 Hz apart at 0.5-0.8 %
damping (modes 15/16 of the pelvis: about two half bandwidths apart, the weaker peak ~10 times
the noise) come out as one stable pole between them. The output error sees what the equation
error hides, so the rational estimators finish with two steps on the poles they selected:

1. **Refinement** (:func:`refine_poles`). The poles are grouped (two poles are in one group when
   one lies within ``REFINE_HALF_BANDWIDTHS`` half bandwidths of the other); each group is fitted
   by output error (variable projection, :func:`~bayespelvis.identify._varpro.fit_poles`) on the
   lines of its neighbourhood, with everything else -- the other poles and all partner poles with
   their LSFD residues (independent partner residues), the residual terms -- subtracted as a fixed
   background; ``REFINE_SWEEPS`` sweeps, the background recomputed after each. On noise-free data of
   a rational system the refined poles are the true ones; with noise each group's poles are the
   maximum-likelihood estimate for Eq. 8 noise (equal white noise on every FRF) given the rest.
2. **Modes from the fit error** (:func:`add_modes`). The fit error of all poles (an LSFD with
   independent partner residues) is scanned for regions above the noise
   (:func:`~bayespelvis.identify.diagnostics.unexplained_regions`); at the strongest region a pole
   is started and fitted with the poles of its neighbourhood, and kept when the likelihood-ratio
   gain ``Delta RSS / sigma^2`` exceeds the chi-square quantile ``1 - ADD_P_VALUE`` with the added
   mode's degrees of freedom (2 for the pole, 2 per FRF for its complex residue). A mode kept within
   ``MERGE_HALF_BANDWIDTHS`` of a selected one was merged with it in the stabilization diagram: a
   ``"merged"`` warning names both.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from bayespelvis.identify._basis import PoleResidueBasis
from bayespelvis.identify._input import BandData
from bayespelvis.identify._varpro import VarPro, fit_poles
from bayespelvis.identify.diagnostics import unexplained_regions
from bayespelvis.identify.results import ModeWarning, damping_of, frequency_of

__all__ = [
    "ADD_P_VALUE",
    "MERGE_HALF_BANDWIDTHS",
    "REFINE_HALF_BANDWIDTHS",
    "REFINE_SWEEPS",
    "add_modes",
    "global_fit_error",
    "noise_sigma",
    "refine_poles",
]

#: Half-width of a pole's neighbourhood, in half bandwidths ``|lambda| max(zeta, ZETA_FLOOR)``: wide
#: enough to hold the resonance (the response is down to ~16 % of its peak six half bandwidths off).
REFINE_HALF_BANDWIDTHS = 6.0
#: Fewest lines on each side of a pole in its neighbourhood (very lightly damped modes).
MIN_SIDE_LINES = 24
#: Damping floor of the half bandwidth (the selection's ``zeta_floor``).
ZETA_FLOOR = 2e-3
#: False-alarm probability of the likelihood-ratio test that adds a mode.
ADD_P_VALUE = 1e-6
#: An added mode this close (half bandwidths) to a selected one had merged with it.
MERGE_HALF_BANDWIDTHS = 3.0
#: Function evaluations of one local fit.
LOCAL_NFEV = 30
#: Sweeps of the refinement (the background of each group recomputed from the poles of the last sweep).
REFINE_SWEEPS = 2


def half_bandwidth_hz(poles: NDArray[np.complex128]) -> NDArray[np.float64]:
    """``|lambda| max(zeta, ZETA_FLOOR) / 2 pi`` (Hz) of each pole."""
    return np.asarray(np.abs(poles) * np.maximum(damping_of(poles), ZETA_FLOOR) / (2 * np.pi), dtype=float)


def noise_sigma(band: BandData, resid_power: NDArray[np.float64], n_rhs: int, sigma: float | None) -> float:
    """Noise standard deviation per real part: given, the data's Eq. 8 ``g / sqrt 2``, or estimated.

    The estimate is the median line power of the fit error ``resid_power`` (n_freq,) over its
    chi-square median (2 ``n_rhs`` degrees of freedom), never below 1e-5 of the largest FRF value
    (the relative precision a modal model of a measured structure can be asked for).
    """
    if sigma is not None:
        return float(sigma)
    if band.noise_g:
        return float(band.noise_g) / np.sqrt(2.0)
    med = float(np.median(resid_power))
    return max(float(np.sqrt(med / chi2.median(2 * n_rhs))), 1e-5 * float(np.max(np.abs(band.H))))


@dataclass(frozen=True)
class GlobalFit:
    """LSFD of all poles with independent partner residues on the whole band.

    Attributes
    ----------
    poles : (n,) complex ndarray, rad/s
    coef : (2 (2 n) + n_residual_columns, n_rhs) ndarray
        Real coefficients of the pole list ``[poles, conj(poles)]`` and the residual terms.
    frequency_hz : (n_lines,) ndarray, Hz
        Lines of the fit (0 Hz dropped with a lower residual term).
    error : (n_rhs, n_lines) complex ndarray
        Fit error of every FRF.
    """

    poles: NDArray[np.complex128]
    coef: NDArray[np.float64]
    frequency_hz: NDArray[np.float64]
    error: NDArray[np.complex128]


def global_fit_error(band: BandData, poles: NDArray[np.complex128], residuals: tuple[str, ...]) -> GlobalFit:
    """LSFD of ``poles`` with independent partner residues and its fit error."""
    vp = VarPro(band, residuals, symmetric=False)
    _d, coef, res = vp.solve(np.r_[poles, poles.conj()])
    n = res.shape[0] // 2
    return GlobalFit(np.array(poles, dtype=complex), coef, band.frequency_hz[vp.keep], (res[:n] + 1j * res[n:]).T)


def _groups(poles: NDArray[np.complex128]) -> list[NDArray[np.intp]]:
    """Poles that lie within each other's neighbourhoods, by frequency (connected components)."""
    order = np.argsort(poles.imag)
    f, hb = frequency_of(poles[order]), half_bandwidth_hz(poles[order])
    groups: list[list[int]] = []
    for k in range(f.size):
        if groups and f[k] - f[k - 1] <= REFINE_HALF_BANDWIDTHS * max(hb[k], hb[k - 1]):
            groups[-1].append(int(order[k]))
        else:
            groups.append([int(order[k])])
    return [np.array(g, dtype=np.intp) for g in groups]


def _window(band: BandData, fit: GlobalFit, poles: NDArray[np.complex128]) -> NDArray[np.bool_]:
    """Lines of the global fit within the neighbourhoods of ``poles``."""
    f = fit.frequency_hz
    df = float(np.median(np.diff(f))) if f.size > 1 else 1.0
    sel = np.zeros(f.size, dtype=bool)
    for fk, hk in zip(frequency_of(poles), half_bandwidth_hz(poles), strict=True):
        w = max(REFINE_HALF_BANDWIDTHS * hk, MIN_SIDE_LINES * df)
        sel |= np.abs(f - fk) <= w
    return sel


def _local_problem(
    band: BandData, fit: GlobalFit, group: NDArray[np.intp], window: NDArray[np.bool_], residuals: tuple[str, ...]
) -> VarPro:
    """Output-error problem of the group's poles on ``window``, the rest of the global fit subtracted.

    The background is everything but the group's own upper poles: the other poles and all partners
    with their LSFD residues, and the residual terms. Fitting residual terms again on a narrow window
    would let them trade with the tails of a weak mode (its damping then depends on the window's width);
    held at their global values they do not, and :func:`refine_poles` sweeps twice so that the
    background follows the refined poles.
    """
    lower, upper = "lower" in residuals, "upper" in residuals
    omega = 2 * np.pi * fit.frequency_hz[window]
    basis = PoleResidueBasis(omega, band.power, False, lower, upper)
    cols = basis.columns(np.r_[fit.poles, fit.poles.conj()])
    keep_cols = np.ones(cols.shape[1], dtype=bool)
    keep_cols[np.r_[2 * group, 2 * group + 1]] = False  # the group's own (upper) poles are refitted
    background = (cols[:, keep_cols] @ fit.coef[keep_cols]).T.reshape(band.n_out, band.n_in, -1)
    lines = np.flatnonzero(np.isin(band.frequency_hz, fit.frequency_hz[window]))
    local = replace(
        band,
        frequency_hz=band.frequency_hz[lines],
        H=band.H[:, :, lines] - background,
        band_hz=np.array([band.frequency_hz[lines[0]], band.frequency_hz[lines[-1]]]),
    )
    return VarPro(local, (), symmetric=False)


def _distinct_and_stable(poles: NDArray[np.complex128], window_hz: tuple[float, float]) -> bool:
    """Every pole stable, inside the window, and no two within 0.2 half bandwidths of each other."""
    f = frequency_of(poles)
    if np.any(poles.real >= 0) or np.any(f < window_hz[0]) or np.any(f > window_hz[1]):
        return False
    p = np.sort_complex(poles)
    hb = 2 * np.pi * half_bandwidth_hz(p)
    return bool(np.all(np.abs(np.diff(p)) > 0.2 * np.maximum(hb[1:], hb[:-1])))


def refine_poles(
    band: BandData, poles: NDArray[np.complex128], residuals: tuple[str, ...], sweeps: int = REFINE_SWEEPS
) -> NDArray[np.complex128]:
    """Each group of neighbouring poles refitted by output error on its neighbourhood (module docstring).

    Parameters
    ----------
    band : BandData
    poles : (n,) complex ndarray, rad/s
        Upper-half-plane poles (e.g. PolyMAX's selection).
    residuals : tuple of {"lower", "upper"}
    sweeps : int
        Passes over the groups (the background recomputed before each).

    Returns
    -------
    (n,) complex ndarray, rad/s
        The refined poles in the same order; a group whose fit leaves its window, turns unstable or
        lets two poles coincide keeps its starting poles.
    """
    out = poles.copy()
    for _sweep in range(sweeps if poles.size else 0):
        fit = global_fit_error(band, out, residuals)
        for group in _groups(out):
            window = _window(band, fit, out[group])
            if window.sum() < 4 * group.size + 8:
                continue
            vp = _local_problem(band, fit, group, window, residuals)
            _opt, new = fit_poles(vp, out[group], True, LOCAL_NFEV)
            span = (float(fit.frequency_hz[window][0]), float(fit.frequency_hz[window][-1]))
            if _distinct_and_stable(new, span):
                out[group] = new
    return out


def _start_pole(poles: NDArray[np.complex128], f_hz: float) -> complex:
    """A pole at ``f_hz`` with the median damping of its two nearest neighbours (1 % without any)."""
    near = np.argsort(np.abs(frequency_of(poles) - f_hz))[:2]
    zeta = float(np.median(damping_of(poles[near]))) if poles.size else 0.01
    w0 = 2 * np.pi * f_hz
    return complex(-zeta * w0, w0 * np.sqrt(1 - zeta**2))


def _fit_with_candidate(vp: VarPro, group_poles: NDArray[np.complex128], new: complex) -> NDArray[np.complex128]:
    """Fit a new pole with the group from three damping starts (it alone first, then jointly); the best fit.

    A weak mode beside a strong one has more than one local optimum in its damping: each start
    is carried to its joint optimum (the local problem is small) and the lowest cost wins.
    """
    n = group_poles.size
    best: tuple[float, NDArray[np.complex128]] | None = None
    w0, z0 = abs(new.imag), -new.real / abs(new)
    for factor in (0.5, 1.0, 2.0):
        z = min(z0 * factor, 0.5)
        _o, alone = fit_poles(vp, np.r_[group_poles, complex(-z * w0, w0)], True, 15, free=np.array([n]))
        opt, full = fit_poles(vp, alone, True, LOCAL_NFEV)
        if best is None or opt.cost < best[0]:
            best = (float(opt.cost), full)
    assert best is not None  # three starts were tried
    return best[1]


def _try_region(
    band: BandData,
    fit: GlobalFit,
    f_peak: float,
    residuals: tuple[str, ...],
    sigma: float,
) -> tuple[NDArray[np.complex128], float, float, int, NDArray[np.intp]] | None:
    """Poles with a mode added at ``f_peak`` and its test (gain, threshold, dof, group), or None if no fit."""
    poles = fit.poles
    new = _start_pole(poles, f_peak)
    reach = REFINE_HALF_BANDWIDTHS * np.maximum(half_bandwidth_hz(poles), half_bandwidth_hz(np.array([new])))
    group = np.flatnonzero(np.abs(frequency_of(poles) - f_peak) <= reach).astype(np.intp)
    window = _window(band, fit, np.r_[poles[group], new])
    if window.sum() < 4 * (group.size + 1) + 8:
        return None
    vp = _local_problem(band, fit, group, window, residuals)
    base = fit_poles(vp, poles[group], True, LOCAL_NFEV)[1] if group.size else poles[group]
    rss0 = float(np.sum(vp.solve(base)[2] ** 2))
    cand = _fit_with_candidate(vp, base, new)
    rss1 = float(np.sum(vp.solve(cand)[2] ** 2))
    span = (float(fit.frequency_hz[window][0]), float(fit.frequency_hz[window][-1]))
    if not _distinct_and_stable(cand, span):
        return None
    dof = 2 + 2 * vp.n_rhs
    out = poles.copy()
    out[group] = cand[: group.size]
    return np.r_[out, cand[-1]], (rss0 - rss1) / sigma**2, float(chi2.isf(ADD_P_VALUE, dof)), dof, group


def add_modes(
    band: BandData,
    poles: NDArray[np.complex128],
    residuals: tuple[str, ...],
    sigma: float | None,
    n_add: int,
    method: str,
    span: str,
) -> tuple[NDArray[np.complex128], list[ModeWarning]]:
    """Add up to ``n_add`` modes where the fit error exceeds the noise (module docstring).

    Parameters
    ----------
    band : BandData
    poles : (n,) complex ndarray, rad/s
    residuals : tuple of {"lower", "upper"}
    sigma : float, optional
        Noise standard deviation per real part (default: the data's or estimated).
    n_add : int
        Most modes added; at most ``2 n_add`` regions are tried.
    method, span : str
        For the warnings (estimator name, orders).

    Returns
    -------
    poles : complex ndarray, rad/s
        Sorted by frequency.
    warnings : list of ModeWarning
        One ``"merged"`` or ``"added"`` warning per mode added.
    """
    warnings: list[ModeWarning] = []
    tried: list[float] = []
    band_txt = f"band {band.band_hz[0]:g}-{band.band_hz[1]:g} Hz, {span}"
    while len(warnings) < n_add and len(tried) < 2 * n_add and poles.size:
        fit = global_fit_error(band, poles, residuals)
        s = noise_sigma(band, np.sum(np.abs(fit.error) ** 2, axis=0), fit.error.shape[0], sigma)
        regions = [r for r in unexplained_regions(fit.frequency_hz, fit.error, sigma=s) if r[2] not in tried]
        if not regions:
            break
        lo, hi, f_peak, _excess = max(regions, key=lambda r: r[3])
        tried.append(f_peak)
        trial = _try_region(band, fit, f_peak, residuals, s)
        if trial is None or not trial[1] > trial[2]:
            continue
        new_poles, gain, thr, dof, group = trial
        f_new = float(frequency_of(new_poles[-1:])[0])
        f_old = frequency_of(poles[group])
        hb = half_bandwidth_hz(new_poles[-1:])[0]
        test = f"likelihood ratio {gain:.0f} > {thr:.0f}, chi2 {dof} dof"
        merged = group.size and np.min(np.abs(f_old - f_new)) <= MERGE_HALF_BANDWIDTHS * hb
        if merged:
            j = int(group[np.argmin(np.abs(f_old - f_new))])
            f_pair = tuple(sorted((f_new, float(frequency_of(new_poles[j : j + 1])[0]))))
            warnings.append(
                ModeWarning(
                    f"{method}: modes at {f_pair[0]:.5g} and {f_pair[1]:.5g} Hz had merged into one stable pole "
                    f"near {frequency_of(poles[j : j + 1])[0]:.5g} Hz (fit error above the noise in "
                    f"{lo:.4g}-{hi:.4g} Hz; {band_txt}): split by the fit-error test ({test})",
                    "merged",
                    frequencies_hz=f_pair,
                    band_hz=(lo, hi),
                )
            )
        else:
            warnings.append(
                ModeWarning(
                    f"{method}: mode added at {f_new:.5g} Hz where the fit error exceeded the noise "
                    f"({lo:.4g}-{hi:.4g} Hz; {band_txt}; {test}): not in the stabilization diagram",
                    "added",
                    frequencies_hz=(f_new,),
                    band_hz=(lo, hi),
                )
            )
        poles = new_poles
    return poles[np.argsort(poles.imag)], warnings
