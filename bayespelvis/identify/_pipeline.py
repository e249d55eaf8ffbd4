"""The common path of the rational-fraction estimators (PolyMAX, RFP).

poles per order (reduced normal equations) -> stabilization diagram -> selection
of physical poles (clustering) -> check against the CMIF peaks -> LSFD (mode
shapes, residual terms) -> linearized standard deviations.
"""

from __future__ import annotations

import itertools
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ParameterError
from bayespelvis.identify._input import BandData
from bayespelvis.identify._rational import RationalLS
from bayespelvis.identify.indicators import cmif_peaks
from bayespelvis.identify.lsfd import lsfd
from bayespelvis.identify.results import IdentifiedModes, StabilizationDiagram, damping_of, frequency_of
from bayespelvis.identify.stabilization import SelectionCriteria, StabilityCriteria, build_diagram, select_poles
from bayespelvis.identify.uncertainty import pole_covariance

__all__ = ["LSFD_PARTNERS", "WEIGHTINGS", "identify_rational", "missing_peaks", "output_weights", "split_band"]

#: Named weightings of the outputs: ``uniform`` (w = 1, right for equal noise on every FRF, as Eq. 8)
#: and ``rms`` (w_o = 1 / rms|H_o|, every FRF counts alike whatever its level).
WEIGHTINGS = ("uniform", "rms")
#: Partner residues of the LSFD step: ``conjugate`` (a real system, ``R^*`` at ``lambda^*``) or
#: ``independent`` (a free complex residue at ``lambda^*``, for systems without conjugate symmetry
#: such as hysteretic damping).
LSFD_PARTNERS = ("conjugate", "independent")


def output_weights(band: BandData, weighting: str | ArrayLike) -> NDArray[np.float64]:
    """Weights ``w_o(omega)`` (n_out, n_freq)."""
    n_out, n_f = band.n_out, band.frequency_hz.size
    if isinstance(weighting, str):
        if weighting == "uniform":
            return np.ones((n_out, n_f))
        if weighting == "rms":
            rms = np.sqrt(np.mean(np.abs(band.H) ** 2, axis=(1, 2)))
            rms[rms == 0] = 1.0
            return np.repeat((1.0 / rms)[:, None], n_f, axis=1)
        raise ParameterError(f"weighting {weighting!r} must be one of {WEIGHTINGS} or an array")
    w = np.asarray(weighting, dtype=float)
    if w.shape == (n_out,):
        w = np.repeat(w[:, None], n_f, axis=1)
    if w.shape != (n_out, n_f):
        raise ParameterError(f"weights have shape {w.shape}, expected ({n_out},) or ({n_out}, {n_f})")
    if not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
        raise ParameterError("weights must be finite, non-negative and not all zero")
    return w


def missing_peaks(band: BandData, poles: NDArray[np.complex128], method: str, span: str) -> list[str]:
    """Warnings for CMIF peaks with no selected pole near them."""
    floor = 20.0 * band.noise_g * np.sqrt(band.n_out) if band.noise_g else None
    peaks = cmif_peaks(band, noise_floor=floor)
    if peaks.size == 0:
        return []
    f = frequency_of(poles)
    df = float(np.median(np.diff(band.frequency_hz)))
    out = []
    for fp in peaks:
        if f.size:
            j = int(np.argmin(np.abs(f - fp)))
            tol = max(3 * df, 2.0 * f[j] * max(float(damping_of(poles[j : j + 1])[0]), 1e-3), 0.005 * fp)
            if abs(f[j] - fp) <= tol:
                continue
        out.append(
            f"{method}: the CMIF peaks at {fp:.4g} Hz but no pole was selected there "
            f"(band {band.band_hz[0]:g}-{band.band_hz[1]:g} Hz, {span}): missing mode?"
        )
    return out


def split_band(
    band: BandData, ratio: float = 4.0, overlap: float = 1.5, min_lines: int = 64, whole_top: bool = True
) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """Overlapping sub-bands from the top of the band down, and the part of the axis each answers for.

    The z-domain (and any linearized rational) fit weights the fit error by
    ``|A(omega)|^2``, which is tiny over a cluster of lightly damped poles near
    ``z = 1``: on a 0-550 Hz band the modes below ~50 Hz are lost. So the band is
    analysed whole for its top part ``[f_max / ratio, f_max]`` (the whole band, so
    that the modes below are inside it rather than out-of-band residues), then in
    sub-bands ``[hi / ratio, hi]`` going down, each reaching ``overlap`` times above
    the previous one's lower edge; the last runs down to the band's lower edge
    (widened to hold ``min_lines`` lines). Each answers for the axis between the
    geometric middles of its overlaps with its neighbours. ``whole_top=False``
    analyses the top part in its own sub-band too (better for the s-domain
    Chebyshev basis of RFP, whose equation error over a whole band starting at 0 Hz
    is dominated by the low-frequency modes).

    Returns
    -------
    bands : list of (f_min, f_max), Hz
        Analysed, highest first.
    cores : list of (f_min, f_max), Hz
        Part of the axis each answers for.
    """
    if not ratio > 1:
        raise ParameterError(f"subband ratio {ratio}: must be > 1")
    if not 1 < overlap < ratio:
        raise ParameterError(f"subband overlap {overlap}: must lie in (1, ratio)")
    f = band.frequency_hz
    lo_band, hi = float(band.band_hz[0]), float(min(band.band_hz[1], f[-1]))
    nominal: list[tuple[float, float]] = []
    while True:
        lo = hi / ratio
        if lo <= max(lo_band, f[0]) or np.sum((f >= lo_band) & (f <= lo * overlap)) < min_lines:
            nominal.append((lo_band, hi))
            break
        nominal.append((lo, hi))
        hi = lo * overlap
    cores = _boundaries(nominal)
    bands = [(lo_band, nominal[0][1]), *nominal[1:]] if whole_top else nominal
    return bands, cores


def _boundaries(bands: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Part of the frequency axis each sub-band answers for (geometric middle of the overlaps)."""
    order = sorted(range(len(bands)), key=lambda i: -bands[i][1])
    cuts = {order[0]: [np.inf, -np.inf]}
    for a, b in itertools.pairwise(order):
        lo_a, hi_b = bands[a][0], bands[b][1]
        cut = float(np.sqrt(max(lo_a, 1e-12) * max(hi_b, 1e-12))) if hi_b > lo_a else 0.5 * (lo_a + hi_b)
        cuts[a][1] = cut
        cuts[b] = [cut, -np.inf]
    return [(cuts[i][1], cuts[i][0]) for i in range(len(bands))]


def _sub(band: BandData, lo: float, hi: float) -> BandData:
    from dataclasses import replace

    sel = (band.frequency_hz >= lo) & (band.frequency_hz <= hi)
    return replace(band, frequency_hz=band.frequency_hz[sel], H=band.H[:, :, sel], band_hz=np.array([lo, hi]))


def identify_rational(
    method: str,
    basis: str,
    band: BandData,
    orders: NDArray[np.int_],
    weighting: str | ArrayLike,
    stability: StabilityCriteria,
    selection: SelectionCriteria,
    residuals: tuple[str, ...],
    uncertainty: bool,
    sigma: float | None,
    subbands: str | list[tuple[float, float]] | None = "auto",
    subband_ratio: float = 4.0,
    noise_compensation: bool | float = True,
    lsfd_partner: str = "conjugate",
) -> IdentifiedModes:
    """Run the common path; see :func:`~bayespelvis.identify.polymax.polymax`."""
    if lsfd_partner not in LSFD_PARTNERS:
        raise ParameterError(f"lsfd_partner {lsfd_partner!r} must be one of {LSFD_PARTNERS}")
    from dataclasses import replace

    t0 = time.perf_counter()
    if subbands is None:
        bands = [(float(band.band_hz[0]), float(band.band_hz[1]))]
    elif isinstance(subbands, str):
        if subbands != "auto":
            raise ParameterError(f"subbands {subbands!r} must be 'auto', None or a list of (f_min, f_max)")
        bands, auto_cores = split_band(band, ratio=subband_ratio, whole_top=basis == "z")
    else:
        bands = [(float(a), float(b)) for a, b in subbands]
        for a, b in bands:
            if not (band.band_hz[0] <= a < b <= band.band_hz[1]):
                raise ParameterError(f"sub-band [{a}, {b}] Hz must lie inside the band {band.band_hz.tolist()} Hz")
    cores = auto_cores if isinstance(subbands, str) else _boundaries(bands)
    if isinstance(noise_compensation, bool):
        noise_power = float(band.noise_g) ** 2 if (noise_compensation and band.noise_g) else 0.0
    else:
        if not noise_compensation >= 0:
            raise ParameterError(f"noise_compensation {noise_compensation}: must be a bool or a noise g >= 0")
        noise_power = float(noise_compensation) ** 2
    span = f"orders {orders.min()}-{orders.max()}"
    warnings: list[str] = []
    parts = []
    chosen: list[NDArray[np.intp]] = []
    offset = 0
    for (lo, hi), (c_lo, c_hi) in zip(bands, cores, strict=True):
        sb = _sub(band, lo, hi)
        n_ok = orders[orders <= sb.frequency_hz.size - 2]
        if n_ok.size < min(3, orders.size):
            warnings.append(
                f"{method}: sub-band {lo:g}-{hi:g} Hz holds {sb.frequency_hz.size} lines, too few for orders "
                f"{orders.min()}-{orders.max()}: skipped"
            )
            continue
        if n_ok.size < orders.size:
            warnings.append(
                f"{method}: sub-band {lo:g}-{hi:g} Hz holds {sb.frequency_hz.size} lines: "
                f"orders above {n_ok.max()} skipped"
            )
        w = output_weights(sb, weighting)
        rls = RationalLS(sb.omega, sb.H, w, int(n_ok.max()), basis)
        fits = [(int(n), *_poles_shapes(rls, int(n), noise_power)) for n in n_ok]
        diagram = build_diagram(fits, sb.band_hz, stability)
        if n_ok.size == 1:
            idx = np.flatnonzero(diagram.poles.real < 0)
            sel = np.zeros(diagram.poles.size, dtype=bool)
            sel[idx] = True
            diagram = replace(diagram, selected=sel)
            warnings.append(
                f"{method}: single order {orders[0]} in band {lo:g}-{hi:g} Hz: {idx.size} poles returned "
                "without a stabilization check (some may be computational)"
            )
        else:
            diagram, idx, warn = select_poles(diagram, selection, method)
            # edge poles of a sub-band belong to its neighbour: keep the warnings about its own part
            warnings += [msg for f_w, msg in warn if not np.isfinite(f_w) or c_lo <= f_w < c_hi]
        f_sel = frequency_of(diagram.poles[idx])
        inside = (f_sel >= c_lo) & (f_sel < c_hi)
        dropped = idx[~inside]
        sel_mask = diagram.selected.copy()
        sel_mask[dropped] = False
        diagram = replace(diagram, selected=sel_mask)
        chosen.append(idx[inside] + offset)
        parts.append(diagram)
        offset += diagram.poles.size
    t_poles = time.perf_counter() - t0
    diagram = _merge(parts, bands, band.band_hz, stability)
    idx = np.concatenate(chosen) if chosen else np.zeros(0, dtype=np.intp)
    idx = idx[np.argsort(diagram.poles[idx].imag)]
    poles = diagram.poles[idx]
    order_of = int(diagram.order[idx].max()) if idx.size else int(orders.max())
    warnings += missing_peaks(band, poles, method, span)
    info: dict[str, Any] = {
        "time_poles_s": t_poles,
        "orders": orders.tolist(),
        "basis": basis,
        "subbands_hz": [list(b) for b in bands],
        "weighting": weighting if isinstance(weighting, str) else "array",
        "noise_power": noise_power,
    }
    n_out, n_in = band.n_out, band.n_in
    if poles.size == 0:
        empty = np.zeros((n_out, n_in), dtype=complex)
        return IdentifiedModes(
            method=method,
            poles=poles,
            shapes=np.zeros((n_out, 0), complex),
            participation=np.zeros((n_in, 0), complex),
            residues=np.zeros((n_out, n_in, 0), complex),
            lower_residual=empty,
            upper_residual=empty,
            kind=band.kind,
            band_hz=band.band_hz,
            order=order_of,
            std_frequency_hz=np.zeros(0),
            std_damping_ratio=np.zeros(0),
            warnings=tuple(warnings),
            diagram=diagram,
            labels=band.labels,
            info=info,
        )
    sym = lsfd_partner == "conjugate"
    n_m = poles.size
    fit = lsfd(band, poles if sym else np.r_[poles, poles.conj()], residuals=residuals, symmetric=sym)
    if not fit.rank_ok:
        warnings.append(f"{method}: LSFD basis is rank deficient (coincident poles) in band, {span}")
    std_f = np.full(poles.size, np.nan)
    std_z = np.full(poles.size, np.nan)
    if uncertainty:
        cov = pole_covariance(
            band, poles if sym else np.r_[poles, poles.conj()], residuals=residuals, symmetric=sym, sigma=sigma
        )
        std_f, std_z = cov.std_frequency_hz[:n_m], cov.std_damping_ratio[:n_m]
        info["sigma"] = cov.sigma
        info["sigma_source"] = cov.sigma_source
    info["lsfd_rms_error"] = fit.rms_error
    warnings += fit_error_warnings(band, poles, residuals, method, span, sigma)
    info["time_total_s"] = time.perf_counter() - t0
    return IdentifiedModes(
        method=method,
        poles=poles,
        shapes=fit.shapes[:, :n_m],
        participation=fit.participation[:, :n_m],
        residues=fit.residues[:, :, :n_m],
        lower_residual=fit.lower_residual,
        upper_residual=fit.upper_residual,
        kind=band.kind,
        band_hz=band.band_hz,
        order=order_of,
        std_frequency_hz=std_f,
        std_damping_ratio=std_z,
        warnings=tuple(warnings),
        diagram=diagram,
        labels=band.labels,
        info=info,
    )


def _poles_shapes(rls: RationalLS, n: int, noise_power: float) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    fit = rls.fit(n, noise_power)
    return fit.poles, fit.shapes


def _merge(
    parts: list[StabilizationDiagram],
    bands: list[tuple[float, float]],
    band_hz: NDArray[np.float64],
    stability: StabilityCriteria,
) -> StabilizationDiagram:
    """One diagram of all sub-bands (``subband`` tells which each pole came from)."""
    if not parts:
        return build_diagram([], band_hz, stability)
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts], axis=-1)  # noqa: E731
    clusters = []
    base = 0
    for p in parts:
        c = p.cluster.copy()
        c[c >= 0] += base
        base = max(base, int(c.max()) + 1) if c.size and c.max() >= 0 else base
        clusters.append(c)
    return StabilizationDiagram(
        order=cat("order"),
        poles=cat("poles"),
        shapes=np.concatenate([p.shapes for p in parts], axis=1),
        status=cat("status"),
        cluster=np.concatenate(clusters),
        selected=cat("selected"),
        orders=parts[0].orders,
        band_hz=np.asarray(band_hz, dtype=float),
        criteria=parts[0].criteria,
        subband=np.concatenate([np.full(p.poles.size, k) for k, p in enumerate(parts)]),
        subbands_hz=np.array(bands, dtype=float),
    )


def fit_error_warnings(
    band: BandData,
    poles: NDArray[np.complex128],
    residuals: tuple[str, ...],
    method: str,
    span: str,
    sigma: float | None = None,
) -> list[str]:
    """Warnings for regions where an LSFD fit of the poles leaves more than noise.

    The test fit gives every pole and its conjugate partner independent complex
    residues (so that a system without conjugate symmetry, such as hysteretic
    damping, is not flagged everywhere); what it leaves is a mode missing from the
    pole set or a biased pole (:func:`~bayespelvis.identify.diagnostics.unexplained_regions`).
    """
    from bayespelvis.identify._varpro import VarPro
    from bayespelvis.identify.diagnostics import unexplained_regions

    if poles.size == 0:
        return []
    s = sigma if sigma is not None else (band.noise_g / np.sqrt(2.0) if band.noise_g else None)
    vp = VarPro(band, residuals, symmetric=False)
    _d, _c, res = vp.solve(np.r_[poles, poles.conj()])
    n = res.shape[0] // 2
    r_c = (res[:n] + 1j * res[n:]).T
    if s is None:
        # estimated from the fit error itself; never below 1e-5 of the largest FRF value, the
        # relative precision a rational model of a measured structure can be asked for
        from scipy.stats import chi2

        med = float(np.median(np.sum(np.abs(r_c) ** 2, axis=0)))
        s = max(float(np.sqrt(med / chi2.median(2 * r_c.shape[0]))), 1e-5 * float(np.max(np.abs(band.H))))
    regions = unexplained_regions(band.frequency_hz[vp.keep], r_c, sigma=s)
    f = frequency_of(poles)
    out = []
    strongest = sorted(regions, key=lambda r: -r[3])
    if len(strongest) > 8:
        out.append(
            f"{method}: the fit error exceeds the noise in {len(strongest)} regions of band "
            f"{band.band_hz[0]:g}-{band.band_hz[1]:g} Hz ({span}); the 8 strongest follow"
        )
    for lo, hi, fp, excess in sorted(strongest[:8]):
        j = int(np.argmin(np.abs(f - fp)))
        out.append(
            f"{method}: the fit error exceeds the noise {excess:.2g} times the threshold at {fp:.4g} Hz "
            f"(region {lo:.4g}-{hi:.4g} Hz, nearest pole {f[j]:.4g} Hz; band "
            f"{band.band_hz[0]:g}-{band.band_hz[1]:g} Hz, {span}): a missing mode or a biased pole"
        )
    return out
