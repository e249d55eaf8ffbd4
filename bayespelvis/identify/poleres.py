"""Pole/residue output-error fit (Eq. 5), the paper's tool 2.

Minimises ``sum_o sum_k w_o^2 |H_o(omega_k) - H_model,o(omega_k)|^2`` over the
poles, the residues and the residual terms ``E`` (upper) and ``F`` (lower) of
Eq. 5, by variable projection: for given poles the residues and residual terms
are the linear least-squares solution (LSFD), and the poles are moved by
:func:`scipy.optimize.least_squares` (trust-region reflective, LSMR inner solver)
on the projected fit error with Kaufman's Jacobian (:mod:`bayespelvis.identify._varpro`),
which never forms the (n_out 2 n_freq x 2 n_modes) matrix. This is the iteration
the paper describes for SDT ("residues by linear least squares with the poles as
parameters, then new poles by nonlinear optimization"), done jointly. For equal
white noise on every FRF (Eq. 8) with ``w_o = 1`` it is the maximum-likelihood
estimator and its linearized covariance is the Cramer-Rao bound
(:mod:`bayespelvis.identify.uncertainty`).

``partner="free"`` (default) also fits the partner poles of the lower half-plane
with independent complex residues: the exact structure of a system with complex
coefficients such as Eq. 1 with hysteretic damping, whose FRF is a rational
function with 36 poles that are not conjugate pairs (a real system loses only the
degrees of freedom of its partners). ``partner="conjugate"`` fits a real system
(each pole with its conjugate, real ``E``, ``F``).

Steps: starting poles (default PolyMAX at its defaults, :func:`_start_poles`) ->
joint fit -> modes added where the fit error exceeds the noise (:func:`_add_modes`)
-> checks of the final poles (:func:`_pole_warnings`) -> linearized covariance
(:func:`_pole_std`) and LSFD shapes.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import FRFData
from bayespelvis.identify._input import BandData, numerical_guard, prepare
from bayespelvis.identify._pipeline import missing_peaks
from bayespelvis.identify._varpro import VarPro, fit_poles
from bayespelvis.identify.diagnostics import residual_peaks
from bayespelvis.identify.lsfd import LSFDResult, lsfd
from bayespelvis.identify.results import (
    IdentifiedModes,
    ModeWarning,
    RejectedPole,
    StabilizationDiagram,
    damping_of,
    frequency_of,
)
from bayespelvis.identify.uncertainty import delta_method

__all__ = ["PARTNERS", "poleres"]

PARTNERS = ("conjugate", "free")
#: False-alarm probability of the likelihood-ratio test of an added mode.
ADD_P_VALUE = 1e-6


def poleres(
    data: FRFData | tuple[ArrayLike, ArrayLike],
    start: IdentifiedModes | ArrayLike | None = None,
    band: tuple[float, float] | None = None,
    partner: str = "free",
    residuals: tuple[str, ...] = ("lower", "upper"),
    sigma: float | None = None,
    max_nfev: int = 50,
    kind: str | None = None,
    start_options: dict[str, Any] | None = None,
    add_modes: int = 2,
) -> IdentifiedModes:
    """Output-error fit of poles, residues and residual terms to all FRFs of a band.

    Parameters
    ----------
    data : FRFData or (frequency_hz, H)
    start : IdentifiedModes or (n_modes,) complex array_like, optional
        Starting poles (rad/s, upper half-plane). Default: PolyMAX on the band at its
        defaults (:func:`~bayespelvis.identify.polymax.polymax`, options ``start_options``).
    band : (f_min, f_max), Hz, optional
    partner : {"free", "conjugate"}
        Free lower-half-plane partner poles (default) or conjugate partners (a real system).
    residuals : tuple of {"lower", "upper"}
    sigma : float, optional
        Noise standard deviation per real part for the standard deviations
        (default: the data's Eq. 8 ``g / sqrt 2``, else the fit error).
    max_nfev : int
        Most function evaluations of the optimizer.
    kind : str, optional
        FRF type of a ``(frequency_hz, H)`` pair.
    start_options : dict, optional
        Options of the default PolyMAX start (fields of
        :class:`~bayespelvis.identify.options.RationalOptions`).
    add_modes : int
        Up to this many modes (default 2) may be added where the fit error holds more than
        noise (:func:`~bayespelvis.identify.diagnostics.residual_peaks`): a pole is
        started at the strongest such peak and kept when the likelihood-ratio
        gain ``Delta RSS / sigma^2`` passes the chi-square test (p = 1e-6) with the
        added mode's degrees of freedom. Each addition is reported in the warnings.

    Returns
    -------
    IdentifiedModes
        ``info`` holds the optimizer's status, message, cost, evaluations and,
        for ``partner="free"``, the partner poles.
    """
    _check_options(partner, max_nfev, add_modes)
    b = prepare(data, band, kind=kind)
    with numerical_guard(b, "poleres"):
        return _poleres(data, b, start, band, partner, residuals, sigma, max_nfev, kind, start_options, add_modes)


def _poleres(
    data: FRFData | tuple[ArrayLike, ArrayLike],
    b: BandData,
    start: IdentifiedModes | ArrayLike | None,
    band: tuple[float, float] | None,
    partner: str,
    residuals: tuple[str, ...],
    sigma: float | None,
    max_nfev: int,
    kind: str | None,
    start_options: dict[str, Any] | None,
    add_modes: int,
) -> IdentifiedModes:
    """:func:`poleres` on the prepared band ``b``."""
    t0 = time.perf_counter()
    lam0, warnings, diagram = _start_poles(data, start, band, kind, start_options)
    lam0, dup = _drop_duplicate_starts(lam0)
    warnings += dup
    _check_start(lam0, b)
    symmetric = partner == "conjugate"
    vp = VarPro(b, residuals, symmetric)
    opt, full = fit_poles(vp, lam0, symmetric, max_nfev)
    opt, full, added, add_warnings = _add_modes(b, vp, opt, full, symmetric, sigma, int(add_modes), max_nfev)
    warnings += add_warnings
    n = full.size if symmetric else full.size // 2
    perm = np.argsort(full[:n].imag)
    full = full[perm] if symmetric else np.r_[full[:n][perm], full[n:][perm]]
    lam = full[:n]
    warnings += _pole_warnings(b, lam, opt)
    std_f, std_z, s, source = _pole_std(b, vp, full, sigma)
    keep, rejected = _physical(b, lam)
    if rejected:
        full = full[keep] if symmetric else np.r_[full[:n][keep], full[n:][keep]]
        std_f, std_z = std_f[:n][keep], std_z[:n][keep]
        lam, n = full[: keep.size], keep.size
    fit = lsfd(b, full, residuals=residuals, symmetric=symmetric)
    warnings += missing_peaks(b, lam, "poleres", f"{n} modes")
    info: dict[str, Any] = {
        "added_modes_hz": added,
        "status": int(opt.status),
        "message": str(opt.message),
        "cost": float(opt.cost),
        "nfev": int(opt.nfev),
        "sigma": s,
        "sigma_source": source,
        "partner": partner,
        "start_poles": lam0,
        "time_total_s": time.perf_counter() - t0,
        "lsfd_rms_error": fit.rms_error,
    }
    if not symmetric:
        info["partner_poles"] = full[n:]
    std = (std_f[:n], std_z[:n])
    res = _result(b, lam, fit, std, tuple(ModeWarning.of(w).with_modes(lam) for w in warnings), diagram, info)
    return replace(res, rejected=tuple(rejected))


def _physical(band: BandData, lam: NDArray[np.complex128]) -> tuple[NDArray[np.intp], list[RejectedPole]]:
    """Indices of the fitted poles that are modes (stable, positive frequency, in the band, not duplicated).

    The others (reported by :func:`_pole_warnings`) leave the table: a pole that turned unstable or
    moved out of the band fits noise or a neighbour's tail; of two poles that converged onto each
    other the lower one is kept, the other rejected as ``"duplicated"``.
    """
    f, z = frequency_of(lam), damping_of(lam)
    reasons: dict[int, str] = {}
    for k in range(lam.size):
        if lam[k].imag <= 0:
            reasons[k] = "negative frequency"
        elif lam[k].real >= 0:
            reasons[k] = "unstable"
        elif f[k] < band.band_hz[0] or f[k] > band.band_hz[1]:
            reasons[k] = "outside the band"
    half = np.abs(lam) * np.maximum(z, 2e-3)
    for a, c in itertools.pairwise(np.argsort(lam.imag)):
        if a not in reasons and c not in reasons and abs(lam[c] - lam[a]) < 0.2 * max(half[a], half[c]):
            reasons[int(c)] = "duplicated"
    keep = np.array([k for k in range(lam.size) if k not in reasons], dtype=np.intp)
    return keep, [RejectedPole(complex(lam[k]), r) for k, r in sorted(reasons.items())]


def _result(
    band: BandData,
    lam: NDArray[np.complex128],
    fit: LSFDResult,
    std: tuple[NDArray[np.float64], NDArray[np.float64]],
    warnings: tuple[ModeWarning, ...],
    diagram: StabilizationDiagram | None,
    info: dict[str, Any],
) -> IdentifiedModes:
    """The result object of the fitted poles ``lam`` (shapes of their first ``lam.size`` LSFD residues)."""
    n = lam.size
    return IdentifiedModes(
        method="poleres",
        poles=lam,
        shapes=fit.shapes[:, :n],
        participation=fit.participation[:, :n],
        residues=fit.residues[:, :, :n],
        lower_residual=fit.lower_residual,
        upper_residual=fit.upper_residual,
        kind=band.kind,
        band_hz=band.band_hz,
        order=2 * n,
        std_frequency_hz=std[0],
        std_damping_ratio=std[1],
        warnings=warnings,
        diagram=diagram,
        labels=band.labels,
        info=info,
    )


def _check_options(partner: str, max_nfev: int, add_modes: int) -> None:
    """One error per bad option, naming it."""
    if partner not in PARTNERS:
        raise ParameterError(f"partner {partner!r} must be one of {PARTNERS}")
    if max_nfev < 1:
        raise ParameterError(f"max_nfev {max_nfev}: must be >= 1")
    if int(add_modes) != add_modes or add_modes < 0:
        raise ParameterError(f"add_modes {add_modes}: must be an integer >= 0")


def _check_start(lam0: NDArray[np.complex128], band: BandData) -> None:
    """Starting poles must exist, be stable and lie in the upper half-plane."""
    if lam0.size == 0:
        raise DataError(f"no starting poles in band {band.band_hz[0]:g}-{band.band_hz[1]:g} Hz")
    if np.any(lam0.imag <= 0) or np.any(lam0.real >= 0):
        raise DataError("starting poles must be stable (Re < 0) and in the upper half-plane (Im > 0)")


def _start_poles(
    data: FRFData | tuple[ArrayLike, ArrayLike],
    start: IdentifiedModes | ArrayLike | None,
    band: tuple[float, float] | None,
    kind: str | None,
    start_options: dict[str, Any] | None,
) -> tuple[NDArray[np.complex128], list[ModeWarning], StabilizationDiagram | None]:
    """Starting poles (sorted by frequency), the start's warnings and its stabilization diagram."""
    if start is None:
        from bayespelvis.identify.polymax import polymax

        options = {"uncertainty": False, **(start_options or {})}
        start = polymax(data, band=band, kind=kind, **options)
    if isinstance(start, IdentifiedModes):
        lam0 = np.asarray(start.poles, dtype=complex)
        warnings = [ModeWarning.of(w) for w in start.warnings]
        diagram = start.diagram
    else:
        lam0 = np.atleast_1d(np.asarray(start, dtype=complex))
        warnings, diagram = [], None
    return lam0[np.argsort(lam0.imag)], warnings, diagram


def _drop_duplicate_starts(lam0: NDArray[np.complex128]) -> tuple[NDArray[np.complex128], list[ModeWarning]]:
    """Starting poles closer than 0.2 half bandwidths to the previous one are dropped (and reported)."""
    if lam0.size < 2:
        return lam0, []
    hb = np.abs(lam0) * np.maximum(damping_of(lam0), 2e-3)
    dup = np.r_[False, np.abs(np.diff(lam0)) < 0.2 * np.maximum(hb[1:], hb[:-1])]
    warnings = []
    for k in np.flatnonzero(dup):
        fa, fb = frequency_of(lam0[k - 1 : k + 1])
        msg = f"poleres: starting poles at {fa:.5g} and {fb:.5g} Hz coincide: duplicated pole, one kept"
        warnings.append(ModeWarning(msg, "duplicated", frequencies_hz=(float(fa),), band_hz=(float(fa), float(fb))))
    return lam0[~dup], warnings


def _mode_noise(band: BandData, vp: VarPro, resid: NDArray[np.float64], sigma: float | None) -> float:
    """Noise level of the mode-addition test: given, declared (``g / sqrt 2``) or estimated from the fit error.

    The estimate is never below 1e-5 of the largest FRF value (what a modal model of a measured
    structure can be asked for).
    """
    if sigma is not None:
        return float(sigma)
    if band.noise_g:
        return float(band.noise_g) / np.sqrt(2.0)
    n_keep = int(vp.keep.sum())
    _f, _x, s_est = residual_peaks(band.frequency_hz[vp.keep], (resid[:n_keep] + 1j * resid[n_keep:]).T)
    return max(s_est, 1e-5 * float(np.max(np.abs(band.H))))


def _add_modes(
    band: BandData,
    vp: VarPro,
    opt: Any,
    full: NDArray[np.complex128],
    symmetric: bool,
    sigma: float | None,
    n_add: int,
    max_nfev: int,
) -> tuple[Any, NDArray[np.complex128], list[float], list[ModeWarning]]:
    """Add up to ``n_add`` modes at the strongest peaks of the fit error that pass the likelihood-ratio test."""
    _d, _c, resid = vp.solve(full)
    s_known = _mode_noise(band, vp, resid, sigma)
    band_hz = (float(band.band_hz[0]), float(band.band_hz[1]))
    added: list[float] = []
    warnings: list[ModeWarning] = []
    f_res = band.frequency_hz[vp.keep]
    for _ in range(n_add):
        peaks, excess, s_used = residual_peaks(f_res, (resid[: f_res.size] + 1j * resid[f_res.size :]).T, sigma=s_known)
        if peaks.size == 0:
            break
        n_now = full.size if symmetric else full.size // 2
        fp = float(peaks[np.argmax(excess)])
        new = _start_at(full[:n_now], fp)
        opt_c, full_c = _insert_mode(vp, full[:n_now], None if symmetric else full[n_now:], new, symmetric, max_nfev)
        resid_c = vp.solve(full_c)[2]
        gain = (np.sum(resid**2) - np.sum(resid_c**2)) / s_used**2
        dof = (2 + 2 * vp.n_rhs) * (1 if symmetric else 2)
        lam_c = full_c[: n_now + 1]
        ok = gain > chi2.isf(ADD_P_VALUE, dof) and np.all(lam_c.real < 0) and np.all(np.diff(np.sort(lam_c.imag)) > 0)
        if not ok:
            break
        opt, full, resid = opt_c, full_c, resid_c
        added.append(fp)
        msg = (
            f"poleres: mode added near {fp:.4g} Hz from the fit error (not in the start; likelihood-ratio "
            f"{gain:.0f} > chi2 {dof} dof) in band {band_hz[0]:g}-{band_hz[1]:g} Hz"
        )
        f_new = float(frequency_of(lam_c[-1:])[0])
        warnings.append(ModeWarning(msg, "added", frequencies_hz=(f_new,), band_hz=band_hz))
    return opt, full, added, warnings


def _start_at(lam: NDArray[np.complex128], f_hz: float) -> complex:
    """A pole at ``f_hz`` with the median damping of its two nearest neighbours (1 % without any)."""
    near = np.argsort(np.abs(frequency_of(lam) - f_hz))[:2]
    zeta0 = float(np.median(damping_of(lam[near]))) if lam.size else 0.01
    w0 = 2 * np.pi * f_hz
    return complex(-zeta0 * w0, w0 * np.sqrt(1 - zeta0**2))


def _pole_warnings(band: BandData, lam: NDArray[np.complex128], opt: Any) -> list[ModeWarning]:
    """A warning for an optimizer that did not converge (poles that are not modes go to ``rejected``)."""
    band_hz = (float(band.band_hz[0]), float(band.band_hz[1]))
    if opt.status > 0:
        return []
    msg = (
        f"poleres: optimizer stopped before converging ({opt.message}) in band {band_hz[0]:g}-{band_hz[1]:g} Hz, "
        f"{lam.size} modes"
    )
    return [ModeWarning(msg, "numerics", band_hz=band_hz)]


def _pole_std(
    band: BandData, vp: VarPro, full: NDArray[np.complex128], sigma: float | None
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, str]:
    """Linearized standard deviations of frequency (Hz) and damping of every pole, the noise level and its source."""
    design, coef, resid = vp.solve(full)
    jtj = vp.normal_matrix(vp.projected_derivatives(full, design), coef)
    if sigma is not None:
        s, source = float(sigma), "given"
    elif band.noise_g:
        s, source = float(band.noise_g) / np.sqrt(2.0), "data"
    else:
        dof = max(resid.size - coef.size - 2 * full.size, 1)
        s, source = float(np.sqrt(np.sum(resid**2) / dof)), "residual"
    cov = np.linalg.pinv(jtj, rcond=1e-15, hermitian=True) * s**2
    std_f, std_z = delta_method(full, cov)
    return std_f, std_z, s, source


def _insert_mode(
    vp: VarPro,
    lam: NDArray[np.complex128],
    partners: NDArray[np.complex128] | None,
    new: complex,
    symmetric: bool,
    max_nfev: int,
) -> tuple[Any, NDArray[np.complex128]]:
    """Add a pole near ``new``: fit it alone (the others fixed) from three damping starts, then all jointly."""
    n = lam.size
    best: tuple[float, NDArray[np.complex128]] | None = None
    w0, z0 = abs(new.imag), -new.real / abs(new)
    for factor in (0.5, 1.0, 2.0):
        z = min(z0 * factor, 0.5)
        trial = complex(-z * w0, w0)
        cand = np.r_[lam, trial]
        part = None if symmetric or partners is None else np.r_[partners, np.conj(trial)]
        free = np.array([n]) if symmetric else np.array([n, 2 * n + 1])
        opt, full = fit_poles(vp, cand, symmetric, 15, part, free=free)
        if best is None or opt.cost < best[0]:
            best = (float(opt.cost), full)
    assert best is not None  # three starts were tried
    full = best[1]
    if symmetric:
        return fit_poles(vp, full, True, max_nfev)
    return fit_poles(vp, full[: n + 1], False, max_nfev, full[n + 1 :])
