"""The common path of the rational-fraction estimators (PolyMAX, RFP).

sub-bands (:func:`analysis_bands`) -> poles per order (reduced normal equations) ->
stabilization diagram -> selection of physical poles (clustering) per sub-band
(:func:`_subband_poles`) -> output-error refinement of the selected poles and modes
added where the fit error exceeds the noise (:mod:`bayespelvis.identify._refine`) ->
check against the CMIF peaks (:func:`missing_peaks`) -> LSFD (mode shapes, residual
terms), linearized standard deviations and fit-error warnings (:func:`modes_from_poles`).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ParameterError
from bayespelvis.identify._input import BandData, check_orders, numerical_guard
from bayespelvis.identify._rational import RationalLS
from bayespelvis.identify._refine import add_modes, global_fit_error, half_bandwidth_hz, noise_sigma, refine_poles
from bayespelvis.identify.diagnostics import unexplained_regions
from bayespelvis.identify.indicators import cmif_peaks
from bayespelvis.identify.lsfd import lsfd
from bayespelvis.identify.options import RationalOptions
from bayespelvis.identify.results import (
    IdentifiedModes,
    ModeWarning,
    StabilizationDiagram,
    damping_of,
    frequency_of,
)
from bayespelvis.identify.stabilization import StabilityCriteria, build_diagram, select_poles
from bayespelvis.identify.uncertainty import pole_covariance

__all__ = [
    "WEIGHTINGS",
    "analysis_bands",
    "fit_error_warnings",
    "identify_rational",
    "missing_peaks",
    "modes_from_poles",
    "output_weights",
    "split_band",
]

#: Named weightings of the outputs: ``uniform`` (w = 1, right for equal noise on every FRF, as Eq. 8)
#: and ``rms`` (w_o = 1 / rms|H_o|, every FRF counts alike whatever its level).
WEIGHTINGS = ("uniform", "rms")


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


def missing_peaks(band: BandData, poles: NDArray[np.complex128], method: str, span: str) -> list[ModeWarning]:
    """Warnings for CMIF peaks with no selected pole near them."""
    floor = 20.0 * band.noise_g * np.sqrt(band.n_out) if band.noise_g else None
    peaks = cmif_peaks(band, noise_floor=floor)
    if peaks.size == 0:
        return []
    f = frequency_of(poles)
    df = float(np.median(np.diff(band.frequency_hz)))
    out: list[ModeWarning] = []
    for fp in peaks:
        if f.size:
            j = int(np.argmin(np.abs(f - fp)))
            tol = max(3 * df, 2.0 * f[j] * max(float(damping_of(poles[j : j + 1])[0]), 1e-3), 0.005 * fp)
            if abs(f[j] - fp) <= tol:
                continue
        msg = (
            f"{method}: the CMIF peaks at {fp:.4g} Hz but no pole was selected there "
            f"(band {band.band_hz[0]:g}-{band.band_hz[1]:g} Hz, {span}): missing mode?"
        )
        out.append(ModeWarning(msg, "missing", frequencies_hz=(float(fp),), band_hz=(float(fp), float(fp))))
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
    sel = (band.frequency_hz >= lo) & (band.frequency_hz <= hi)
    return replace(band, frequency_hz=band.frequency_hz[sel], H=band.H[:, :, sel], band_hz=np.array([lo, hi]))


@dataclass(frozen=True)
class _SubbandPoles:
    """Poles selected in one sub-band: its diagram, the chosen indices (its own part) and warnings."""

    diagram: StabilizationDiagram | None
    index: NDArray[np.intp]
    warnings: list[ModeWarning]


def identify_rational(method: str, basis: str, band: BandData, opts: RationalOptions) -> IdentifiedModes:
    """Run the common path (module docstring); see :func:`~bayespelvis.identify.polymax.polymax`.

    Parameters
    ----------
    method : str
        Name of the estimator for the result and its warnings.
    basis : {"z", "chebyshev"}
        Polynomial basis of :class:`~bayespelvis.identify._rational.RationalLS`.
    band : BandData
    opts : RationalOptions

    Raises
    ------
    DataError
        When the equations break down on the data (:func:`~bayespelvis.identify._input.numerical_guard`).
    """
    with numerical_guard(band, method):
        return _identify_rational(method, basis, band, opts)


def _identify_rational(method: str, basis: str, band: BandData, opts: RationalOptions) -> IdentifiedModes:
    t0 = time.perf_counter()
    orders = check_orders(opts.order_max if opts.order_min is None else opts.order_min, opts.order_max, opts.order_step)
    bands, cores = analysis_bands(band, opts, basis)
    noise_power = _noise_power(band, opts.noise_compensation)
    span = f"orders {orders.min()}-{orders.max()}"
    warnings: list[ModeWarning] = []
    parts: list[StabilizationDiagram] = []
    chosen: list[NDArray[np.intp]] = []
    offset = 0
    for (lo, hi), core in zip(bands, cores, strict=True):
        sub = _subband_poles(method, basis, _sub(band, lo, hi), orders, opts, noise_power, core)
        warnings += sub.warnings
        if sub.diagram is None:
            continue
        chosen.append(sub.index + offset)
        parts.append(sub.diagram)
        offset += sub.diagram.poles.size
    diagram = _merge(parts, bands, band.band_hz, opts.stability)
    idx = np.concatenate(chosen) if chosen else np.zeros(0, dtype=np.intp)
    idx = idx[np.argsort(diagram.poles[idx].imag)]
    info: dict[str, Any] = {
        "time_poles_s": time.perf_counter() - t0,
        "orders": orders.tolist(),
        "basis": basis,
        "subbands_hz": [list(b) for b in bands],
        "weighting": opts.weighting if isinstance(opts.weighting, str) else "array",
        "noise_power": noise_power,
        "selected_poles": diagram.poles[idx],
    }
    poles, more = _output_error_steps(band, diagram.poles[idx], opts, method, span)
    warnings += more
    info["time_refine_s"] = time.perf_counter() - t0 - info["time_poles_s"]
    warnings += missing_peaks(band, poles, method, span)
    order_of = int(diagram.order[idx].max()) if idx.size else int(orders.max())
    result = modes_from_poles(method, band, poles, opts, span, info)
    info["time_total_s"] = time.perf_counter() - t0
    every = tuple(ModeWarning.of(w).with_modes(result.poles) for w in [*warnings, *result.warnings])
    return replace(result, order=order_of, warnings=every, diagram=diagram)


def analysis_bands(
    band: BandData, opts: RationalOptions, basis: str
) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """Sub-bands to analyse and the part of the axis each answers for (``opts.subbands``)."""
    if opts.subbands is None:
        bands = [(float(band.band_hz[0]), float(band.band_hz[1]))]
    elif isinstance(opts.subbands, str):
        return split_band(band, ratio=opts.subband_ratio, whole_top=basis == "z")
    else:
        bands = [(float(a), float(b)) for a, b in opts.subbands]
        for a, b in bands:
            if not (band.band_hz[0] <= a < b <= band.band_hz[1]):
                raise ParameterError(f"sub-band [{a}, {b}] Hz must lie inside the band {band.band_hz.tolist()} Hz")
    return bands, _boundaries(bands)


def _noise_power(band: BandData, noise_compensation: bool | float) -> float:
    """``E|e|^2`` subtracted by the bias compensation (FRF units squared)."""
    if isinstance(noise_compensation, bool):
        return float(band.noise_g) ** 2 if (noise_compensation and band.noise_g) else 0.0
    return float(noise_compensation) ** 2


def _subband_poles(
    method: str,
    basis: str,
    sb: BandData,
    orders: NDArray[np.int_],
    opts: RationalOptions,
    noise_power: float,
    core: tuple[float, float],
) -> _SubbandPoles:
    """Stabilization diagram of one sub-band and the poles selected in the part ``core`` it answers for."""
    lo, hi = float(sb.band_hz[0]), float(sb.band_hz[1])
    where = (lo, hi)
    n_ok = orders[orders <= sb.frequency_hz.size - 2]
    if n_ok.size < min(3, orders.size):
        msg = (
            f"{method}: sub-band {lo:g}-{hi:g} Hz holds {sb.frequency_hz.size} lines, too few for orders "
            f"{orders.min()}-{orders.max()}: skipped"
        )
        return _SubbandPoles(None, np.zeros(0, dtype=np.intp), [ModeWarning(msg, "numerics", band_hz=where)])
    warnings = []
    if n_ok.size < orders.size:
        msg = f"{method}: sub-band {lo:g}-{hi:g} Hz holds {sb.frequency_hz.size} lines: orders above {n_ok.max()} "
        msg += "skipped"
        warnings.append(ModeWarning(msg, "numerics", band_hz=where))
    rls = RationalLS(sb.omega, sb.H, output_weights(sb, opts.weighting), int(n_ok.max()), basis)
    fits = [(int(n), *_poles_shapes(rls, int(n), noise_power)) for n in n_ok]
    diagram = build_diagram(fits, sb.band_hz, opts.stability)
    if n_ok.size == 1:
        idx = np.flatnonzero(diagram.poles.real < 0)
        diagram = replace(diagram, selected=diagram.poles.real < 0)
        msg = (
            f"{method}: single order {orders[0]} in band {lo:g}-{hi:g} Hz: {idx.size} poles returned "
            "without a stabilization check (some may be computational)"
        )
        warnings.append(ModeWarning(msg, "unchecked", band_hz=where))
    else:
        diagram, idx, warn = select_poles(diagram, opts.selection, method)
        # edge poles of a sub-band belong to its neighbour: keep the warnings about its own part
        warnings += [w for w in warn if not w.frequencies_hz or core[0] <= w.frequencies_hz[0] < core[1]]
    f_sel = frequency_of(diagram.poles[idx])
    inside = (f_sel >= core[0]) & (f_sel < core[1])
    sel_mask = diagram.selected.copy()
    sel_mask[idx[~inside]] = False
    return _SubbandPoles(replace(diagram, selected=sel_mask), idx[inside], warnings)


def _output_error_steps(
    band: BandData, poles: NDArray[np.complex128], opts: RationalOptions, method: str, span: str
) -> tuple[NDArray[np.complex128], list[ModeWarning]]:
    """Refine the selected poles and add modes where the fit error exceeds the noise (``opts``)."""
    if poles.size == 0:
        return poles, []
    if opts.refine:
        poles = refine_poles(band, poles, opts.residuals)
    if opts.add_modes == 0:
        return poles, []
    poles, warnings = add_modes(band, poles, opts.residuals, opts.sigma, opts.add_modes, method, span)
    if warnings and opts.refine:
        poles = refine_poles(band, poles, opts.residuals)
    return poles, warnings


def modes_from_poles(
    method: str, band: BandData, poles: NDArray[np.complex128], opts: RationalOptions, span: str, info: dict[str, Any]
) -> IdentifiedModes:
    """Mode shapes and residual terms (LSFD), standard deviations and fit-error warnings of given poles.

    ``info`` is completed (noise level, LSFD error) and attached.
    """
    n_out, n_in = band.n_out, band.n_in
    empty = np.zeros((n_out, n_in), dtype=complex)
    if poles.size == 0:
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
            order=0,
            std_frequency_hz=np.zeros(0),
            std_damping_ratio=np.zeros(0),
            labels=band.labels,
            info=info,
        )
    sym = opts.lsfd_partner == "conjugate"
    n_m = poles.size
    pole_list = poles if sym else np.r_[poles, poles.conj()]
    fit = lsfd(band, pole_list, residuals=opts.residuals, symmetric=sym)
    warnings: list[ModeWarning] = []
    if not fit.rank_ok:
        msg = f"{method}: LSFD basis is rank deficient (coincident poles) in band, {span}"
        warnings.append(ModeWarning(msg, "numerics", band_hz=(float(band.band_hz[0]), float(band.band_hz[1]))))
    std_f = np.full(n_m, np.nan)
    std_z = np.full(n_m, np.nan)
    if opts.uncertainty:
        cov = pole_covariance(band, pole_list, residuals=opts.residuals, symmetric=sym, sigma=opts.sigma)
        std_f, std_z = cov.std_frequency_hz[:n_m], cov.std_damping_ratio[:n_m]
        info["sigma"] = cov.sigma
        info["sigma_source"] = cov.sigma_source
    info["lsfd_rms_error"] = fit.rms_error
    warnings += fit_error_warnings(band, poles, opts.residuals, method, span, opts.sigma)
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
        order=0,
        std_frequency_hz=std_f,
        std_damping_ratio=std_z,
        warnings=tuple(warnings),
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
) -> list[ModeWarning]:
    """Warnings for regions where an LSFD fit of the poles leaves more than noise.

    The test fit gives every pole and its conjugate partner independent complex
    residues (so that a system without conjugate symmetry, such as hysteretic
    damping, is not flagged everywhere); what it leaves is a mode missing from the
    pole set or a biased pole (:func:`~bayespelvis.identify.diagnostics.unexplained_regions`).
    Each warning (kind ``"fit_error"``) names the region and, when the region lies
    within three half bandwidths of a pole, that pole's frequency (its mode).
    """
    if poles.size == 0:
        return []
    fit = global_fit_error(band, poles, residuals)
    s = noise_sigma(band, np.sum(np.abs(fit.error) ** 2, axis=0), fit.error.shape[0], sigma)
    regions = unexplained_regions(fit.frequency_hz, fit.error, sigma=s)
    f, hb = frequency_of(poles), half_bandwidth_hz(poles)
    out = []
    where = f"band {band.band_hz[0]:g}-{band.band_hz[1]:g} Hz, {span}"
    strongest = sorted(regions, key=lambda r: -r[3])
    if len(strongest) > 8:
        msg = f"{method}: the fit error exceeds the noise in {len(strongest)} regions of {where}; "
        msg += "the 8 strongest follow"
        out.append(ModeWarning(msg, "fit_error", band_hz=(float(band.band_hz[0]), float(band.band_hz[1]))))
    for lo, hi, fp, excess in sorted(strongest[:8]):
        j = int(np.argmin(np.abs(f - fp)))
        near = lo - 3 * hb[j] <= f[j] <= hi + 3 * hb[j]
        msg = (
            f"{method}: the fit error exceeds the noise {excess:.2g} times the threshold at {fp:.4g} Hz "
            f"(region {lo:.4g}-{hi:.4g} Hz, nearest pole {f[j]:.4g} Hz; {where}): a missing mode or a biased pole"
        )
        out.append(ModeWarning(msg, "fit_error", frequencies_hz=(float(f[j]),) if near else (), band_hz=(lo, hi)))
    return out
