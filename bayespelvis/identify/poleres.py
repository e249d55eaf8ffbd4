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

``partner="conjugate"`` fits a real system (each pole with its conjugate, real
``E``, ``F``). ``partner="free"`` also fits the 18 partner poles of the lower
half-plane with independent complex residues: the exact structure of a system
with complex coefficients such as Eq. 1 with hysteretic damping, whose FRF is a
rational function with 36 poles that are not conjugate pairs.
"""

from __future__ import annotations

import itertools
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares
from scipy.stats import chi2

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import FRFData
from bayespelvis.identify._input import prepare
from bayespelvis.identify._pipeline import missing_peaks
from bayespelvis.identify._varpro import VarPro
from bayespelvis.identify.diagnostics import residual_peaks
from bayespelvis.identify.lsfd import lsfd
from bayespelvis.identify.results import IdentifiedModes, damping_of, frequency_of
from bayespelvis.identify.uncertainty import delta_method

__all__ = ["PARTNERS", "poleres"]

PARTNERS = ("conjugate", "free")


def poleres(
    data: FRFData | tuple[ArrayLike, ArrayLike],
    start: IdentifiedModes | ArrayLike | None = None,
    band: tuple[float, float] | None = None,
    partner: str = "conjugate",
    residuals: tuple[str, ...] = ("lower", "upper"),
    sigma: float | None = None,
    max_nfev: int = 50,
    kind: str | None = None,
    start_options: dict[str, Any] | None = None,
    add_modes: int = 0,
) -> IdentifiedModes:
    """Output-error fit of poles, residues and residual terms to all FRFs of a band.

    Parameters
    ----------
    data : FRFData or (frequency_hz, H)
    start : IdentifiedModes or (n_modes,) complex array_like, optional
        Starting poles (rad/s, upper half-plane). Default: PolyMAX on the band
        (:func:`~bayespelvis.identify.polymax.polymax` with ``start_options``).
    band : (f_min, f_max), Hz, optional
    partner : {"conjugate", "free"}
        Conjugate partner poles (a real system) or free lower-half-plane partners.
    residuals : tuple of {"lower", "upper"}
    sigma : float, optional
        Noise standard deviation per real part for the standard deviations
        (default: the data's Eq. 8 ``g / sqrt 2``, else the fit error).
    max_nfev : int
        Most function evaluations of the optimizer.
    kind : str, optional
        FRF type of a ``(frequency_hz, H)`` pair.
    start_options : dict, optional
        Options of the default PolyMAX start.
    add_modes : int
        Up to this many modes may be added where the fit error holds more than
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
    if partner not in PARTNERS:
        raise ParameterError(f"partner {partner!r} must be one of {PARTNERS}")
    if max_nfev < 1:
        raise ParameterError(f"max_nfev {max_nfev}: must be >= 1")
    b = prepare(data, band, kind=kind)
    t0 = time.perf_counter()
    warnings: list[str] = []
    if start is None:
        from bayespelvis.identify.polymax import polymax

        st = polymax(data, band=band, kind=kind, uncertainty=False, **(start_options or {}))
        lam0 = st.poles
        warnings += list(st.warnings)
    elif isinstance(start, IdentifiedModes):
        lam0 = start.poles
        warnings += list(start.warnings)
    else:
        lam0 = np.atleast_1d(np.asarray(start, dtype=complex))
    lam0 = lam0[np.argsort(lam0.imag)]
    if lam0.size > 1:
        hb = np.abs(lam0) * np.maximum(damping_of(lam0), 2e-3)
        dup = np.r_[False, np.abs(np.diff(lam0)) < 0.2 * np.maximum(hb[1:], hb[:-1])]
        for k in np.flatnonzero(dup):
            warnings.append(
                f"poleres: starting poles at {frequency_of(lam0[k - 1 : k + 1])[0]:.5g} and "
                f"{frequency_of(lam0[k : k + 1])[0]:.5g} Hz coincide: duplicated pole, one kept"
            )
        lam0 = lam0[~dup]
    if lam0.size == 0:
        raise DataError(f"no starting poles in band {b.band_hz[0]:g}-{b.band_hz[1]:g} Hz")
    if np.any(lam0.imag <= 0) or np.any(lam0.real >= 0):
        raise DataError("starting poles must be stable (Re < 0) and in the upper half-plane (Im > 0)")
    symmetric = partner == "conjugate"
    vp = VarPro(b, residuals, symmetric)
    band_txt = f"band {b.band_hz[0]:g}-{b.band_hz[1]:g} Hz"
    opt, full = _optimize(vp, lam0, symmetric, max_nfev)
    design, coef, resid = vp.solve(full)
    s_known = sigma if sigma is not None else (float(b.noise_g) / np.sqrt(2.0) if b.noise_g else None)
    if s_known is None:
        # the noise level of the mode-addition test, estimated from the fit error; never below 1e-5 of
        # the largest FRF value (what a modal model of a measured structure can be asked for)
        _f, _x, s_est = residual_peaks(
            b.frequency_hz[vp.keep], (resid[: int(vp.keep.sum())] + 1j * resid[int(vp.keep.sum()) :]).T
        )
        s_known = max(s_est, 1e-5 * float(np.max(np.abs(b.H))))
    added: list[float] = []
    for _ in range(int(add_modes)):
        f_res = b.frequency_hz[vp.keep]
        r_c = (resid[: f_res.size] + 1j * resid[f_res.size :]).T
        peaks, excess, s_used = residual_peaks(f_res, r_c, sigma=s_known)
        if peaks.size == 0:
            break
        n_now = full.size if symmetric else full.size // 2
        lam_now = full[:n_now]
        fp = float(peaks[np.argmax(excess)])
        near = np.argsort(np.abs(frequency_of(lam_now) - fp))[:2]
        zeta0 = float(np.median(damping_of(lam_now[near]))) if lam_now.size else 0.01
        w0 = 2 * np.pi * fp
        new = -zeta0 * w0 + 1j * w0 * np.sqrt(1 - zeta0**2)
        partners = None if symmetric else full[n_now:]
        opt_c, full_c = _insert_mode(vp, lam_now, partners, new, symmetric, max_nfev)
        cand = full_c[: n_now + 1]
        _d, _coef_c, resid_c = vp.solve(full_c)
        gain = (np.sum(resid**2) - np.sum(resid_c**2)) / s_used**2
        dof = (2 + 2 * vp.n_rhs) * (1 if symmetric else 2)
        lam_c = full_c[: cand.size]
        ok = gain > chi2.isf(1e-6, dof) and np.all(lam_c.real < 0) and np.all(np.diff(np.sort(lam_c.imag)) > 0)
        if not ok:
            break
        opt, full, resid = opt_c, full_c, resid_c
        added.append(fp)
        warnings.append(
            f"poleres: mode added near {fp:.4g} Hz from the fit error (not in the start; likelihood-ratio "
            f"{gain:.0f} > chi2 {dof} dof) in {band_txt}"
        )
    n = full.size if symmetric else full.size // 2
    perm = np.argsort(full[:n].imag)
    full = full[perm] if symmetric else np.r_[full[:n][perm], full[n:][perm]]
    lam = full[:n]
    if opt.status <= 0:
        warnings.append(f"poleres: optimizer stopped before converging ({opt.message}) in {band_txt}, {n} modes")
    bad = (lam.real >= 0) | (lam.imag < 2 * np.pi * b.band_hz[0]) | (lam.imag > 2 * np.pi * b.band_hz[1])
    for k in np.flatnonzero(bad):
        warnings.append(
            f"poleres: mode {k + 1} moved to {frequency_of(lam[k : k + 1])[0]:.4g} Hz, "
            f"zeta {damping_of(lam[k : k + 1])[0]:.3g} (unstable or outside {band_txt}), {n} modes"
        )
    half = np.abs(lam) * np.maximum(damping_of(lam), 2e-3)
    order = np.argsort(lam.imag)
    for a, c in itertools.pairwise(order):
        if abs(lam[c] - lam[a]) < 0.2 * max(half[a], half[c]):
            warnings.append(
                f"poleres: modes at {frequency_of(lam[[a]])[0]:.5g} and {frequency_of(lam[[c]])[0]:.5g} Hz "
                f"converged onto each other in {band_txt}, {n} modes: duplicated pole"
            )
    design, coef, resid = vp.solve(full)
    g = vp.projected_derivatives(full, design)
    jtj = vp.normal_matrix(g, coef)
    if sigma is not None:
        s, source = float(sigma), "given"
    elif b.noise_g:
        s, source = float(b.noise_g) / np.sqrt(2.0), "data"
    else:
        dof = max(resid.size - coef.size - 2 * full.size, 1)
        s, source = float(np.sqrt(np.sum(resid**2) / dof)), "residual"
    cov = np.linalg.pinv(jtj, rcond=1e-15, hermitian=True) * s**2
    std_f, std_z = delta_method(full, cov)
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
    return IdentifiedModes(
        method="poleres",
        poles=lam,
        shapes=fit.shapes[:, :n],
        participation=fit.participation[:, :n],
        residues=fit.residues[:, :, :n],
        lower_residual=fit.lower_residual,
        upper_residual=fit.upper_residual,
        kind=b.kind,
        band_hz=b.band_hz,
        order=2 * n,
        std_frequency_hz=std_f[:n],
        std_damping_ratio=std_z[:n],
        warnings=tuple(warnings),
        diagram=st.diagram if start is None else (start.diagram if isinstance(start, IdentifiedModes) else None),
        labels=b.labels,
        info=info,
    )


def _optimize(
    vp: VarPro,
    lam0: NDArray[np.complex128],
    symmetric: bool,
    max_nfev: int,
    partners: NDArray[np.complex128] | None = None,
    free: NDArray[np.intp] | None = None,
) -> tuple[Any, NDArray[np.complex128]]:
    """Least-squares fit of the poles from ``lam0`` (upper half-plane).

    When not symmetric the partners (default ``conj(lam0)``) follow ``lam0`` in the pole list.
    ``free`` lists the poles (indices into that list) that move; default all.
    """
    if symmetric:
        full0 = np.asarray(lam0, dtype=complex)
    else:
        full0 = np.concatenate([lam0, np.conj(lam0) if partners is None else partners])
    idx = np.arange(full0.size) if free is None else np.asarray(free, dtype=np.intp)
    h = np.abs(full0[idx]) * np.maximum(np.abs(damping_of(full0[idx])), 1e-4)  # half bandwidths, rad/s
    scale = np.repeat(h, 2)

    def poles_of(x: NDArray[np.float64]) -> NDArray[np.complex128]:
        d = x.reshape(-1, 2) * h[:, None]
        out = full0.copy()
        out[idx] = full0[idx] + d[:, 0] + 1j * d[:, 1]
        return out

    cache: dict[str, Any] = {}

    def evaluate(x: NDArray[np.float64]) -> Any:
        key = x.tobytes()
        if cache.get("key") != key:
            cache["key"] = key
            cache["value"] = vp.solve(poles_of(x))
        return cache["value"]

    def fun(x: NDArray[np.float64]) -> NDArray[np.float64]:
        _d, _c, resid = evaluate(x)
        return np.asarray(resid.T.ravel())

    def jac(x: NDArray[np.float64]) -> Any:
        design, coef, _r = evaluate(x)
        p = poles_of(x)
        vp.basis_poles = p.size
        g = vp.projected_derivatives(p, design, idx)
        return vp.jacobian_operator(g, coef, scale, idx)

    opt = least_squares(
        fun,
        np.zeros(2 * idx.size),
        jac=jac,
        method="trf",
        tr_solver="lsmr",
        max_nfev=max_nfev,
        x_scale=1.0,
        ftol=1e-15,
        xtol=1e-15,
        gtol=1e-15,
    )
    return opt, poles_of(opt.x)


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
        opt, full = _optimize(vp, cand, symmetric, 15, part, free=free)
        if best is None or opt.cost < best[0]:
            best = (float(opt.cost), full)
    assert best is not None
    full = best[1]
    if symmetric:
        return _optimize(vp, full, True, max_nfev)
    return _optimize(vp, full[: n + 1], False, max_nfev, full[n + 1 :])
