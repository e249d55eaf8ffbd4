"""Peer comparison: our PolyMAX against sdypy-EMA (LSCF) and SDynPy (PolyPy) on the case-7 noisy data.

Not part of the package or its default tests: the peers are installed in their own environment from
``analysis/requirements-peers.txt`` (pinned), e.g.::

    python3.12 -m venv /tmp/peers-venv
    /tmp/peers-venv/bin/pip install -r analysis/requirements-peers.txt -e .
    QT_QPA_PLATFORM=offscreen /tmp/peers-venv/bin/python analysis/identify_peers.py

The peers are used as a new user would: the whole band 0-550 Hz in one piece, polynomial degree up to
60 (sdypy-EMA ``pol_order_high=30``, which it doubles; PolyPy orders 2..60), and, for each peak of the
CMIF (the peaks a user sees), the stable pole nearest to it (sdypy-EMA's ``select_closest_poles``; for
PolyPy the fully stable pole of the highest order nearest the peak). Their frequencies are undamped
natural frequencies ``|lambda| / 2 pi``; they are turned into damped ones ``Im lambda / 2 pi`` before the
comparison with the exact poles. Times are wall-clock times of the pole estimation, selection and
residues on one core, all in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("MPLBACKEND", "Agg")

from bayespelvis.frf.data import simulate
from bayespelvis.identify import polymax
from bayespelvis.identify._input import prepare
from bayespelvis.identify.evaluation import compare, pelvis_truths
from bayespelvis.identify.indicators import cmif_peaks
from bayespelvis.identify.results import IdentifiedModes
from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import CASES


def as_result(
    method: str, fn_hz: np.ndarray, zeta: np.ndarray, shapes: np.ndarray | None, n_out: int
) -> IdentifiedModes:
    """A peer's (undamped frequency, damping, shapes) as our result object (damped poles)."""
    wn = 2 * np.pi * np.asarray(fn_hz, dtype=float)
    z = np.asarray(zeta, dtype=float)
    poles = -z * wn + 1j * wn * np.sqrt(np.clip(1 - z**2, 0, None))
    n = poles.size
    sh = np.ones((n_out, n), complex) if shapes is None else np.asarray(shapes, dtype=complex)
    return IdentifiedModes(
        method=method,
        poles=poles,
        shapes=sh,
        participation=np.ones((1, n), complex),
        residues=sh[:, None, :],
        lower_residual=np.zeros((n_out, 1), complex),
        upper_residual=np.zeros((n_out, 1), complex),
        kind="receptance",
        band_hz=np.array([0.0, 550.0]),
        order=60,
        std_frequency_hz=np.full(n, np.nan),
        std_damping_ratio=np.full(n, np.nan),
    )


def run_sdypy(f: np.ndarray, h: np.ndarray, peaks: np.ndarray) -> tuple[IdentifiedModes, float, str]:
    import sdypy.EMA as ema

    t = time.perf_counter()
    m = ema.Model(frf=h, freq=f, lower=float(f[0]), upper=float(f[-1]), pol_order_high=30, frf_form="receptance")
    m.get_poles("lscf", show_progress=False)
    m.select_closest_poles(list(peaks))
    _H, A = m.get_constants(whose_poles="own", FRF_ind="all")
    secs = time.perf_counter() - t
    fn, xi = np.asarray(m.nat_freq), np.asarray(m.nat_xi)
    ok = fn > 0  # select_closest_poles returns 0 Hz where no stable pole lies near a requested frequency
    n = fn.size
    return (
        as_result("sdypy-EMA LSCF", fn[ok], xi[ok], A[:, :n][:, ok], h.shape[0]),
        secs,
        ema.__version__ if hasattr(ema, "__version__") else "0.31.0",
    )


def run_polypy(f: np.ndarray, h: np.ndarray, peaks: np.ndarray) -> tuple[IdentifiedModes, float, str]:
    import contextlib
    import io

    import sdynpy as sdpy
    from sdynpy.core.sdynpy_coordinate import outer_product

    coords = outer_product(sdpy.coordinate_array(np.arange(1, h.shape[0] + 1), 1), sdpy.coordinate_array([999], [1]))
    tf = sdpy.data_array(sdpy.data.FunctionTypes.FREQUENCY_RESPONSE_FUNCTION, f, h[:, None, :], coords)
    t = time.perf_counter()
    pp = sdpy.modal.PolyPy(tf, min_frequency=float(f[0]), max_frequency=550.0, displacement_derivative=0)
    with contextlib.redirect_stdout(io.StringIO()):  # PolyPy prints its progress
        pp.compute_poles(np.arange(2, 61, 2))
    top = pp.pole_list[0]  # highest order first
    stable = top[top["part_stable"]]
    chosen = []
    for fp in peaks:
        if stable.size == 0:
            break
        fr = stable["omega"] / (2 * np.pi)
        j = int(np.argmin(np.abs(fr - fp)))
        if abs(fr[j] - fp) < 0.02 * fp and j not in chosen:
            chosen.append(j)
    poles = stable[np.array(chosen, dtype=int)] if chosen else stable[:0]
    shapes = None
    if poles.size:
        with contextlib.redirect_stdout(io.StringIO()):
            pp.compute_shapes(poles)
        shapes = np.asarray(pp.shapes.shape_matrix).T if hasattr(pp.shapes, "shape_matrix") else None
    secs = time.perf_counter() - t
    version = getattr(sdpy, "__version__", "0.24.2")
    return as_result("SDynPy PolyPy", poles["omega"] / (2 * np.pi), poles["zeta"], shapes, h.shape[0]), secs, version


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/analysis/identify")
    parser.add_argument("--seed", type=int, default=2007 + 7, help="noise seed (the evaluation's case-7 seed)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = default_model()
    theta = CASES[7].theta(model)
    data = simulate(model, theta, "modal", noise=True, rng=np.random.default_rng(args.seed))
    truth = pelvis_truths(model, theta)["exact"]
    peaks = cmif_peaks(prepare(data), noise_floor=20 * data.noise_g * np.sqrt(data.n_out))
    print(f"CMIF peaks ({peaks.size}): {np.round(peaks, 2).tolist()}")
    rows: dict[str, Any] = {}
    t = time.perf_counter()
    ours = polymax(data, order_max=60, lsfd_partner="independent")
    rows["bayespelvis PolyMAX + LSFD"] = (ours, time.perf_counter() - t, "this branch")
    failures: dict[str, str] = {}
    for name, fn in (("sdypy-EMA LSCF", run_sdypy), ("SDynPy PolyPy", run_polypy)):
        # first as the data come (with the 0 Hz line), then without it (their lower residual F / omega^2
        # is infinite at 0 Hz: the residue step fails, "SVD did not converge")
        for first in (0, 1):
            try:
                rows[name] = fn(data.frequency_hz[first:], data.H[:, first:], peaks)
                break
            except Exception as exc:  # a peer's failure is a result to report, not a crash
                failures[f"{name} from {data.frequency_hz[first]:g} Hz"] = f"{type(exc).__name__}: {exc}"
                print(f"{name} from {data.frequency_hz[first]:g} Hz: failed: {type(exc).__name__}: {exc}")
    report: dict[str, Any] = {
        "seed": args.seed,
        "cmif_peaks_hz": peaks.tolist(),
        "failures": failures,
        "methods": {},
    }
    t_ours = rows["bayespelvis PolyMAX + LSFD"][1]
    for name, (res, secs, version) in rows.items():
        c = compare(res, truth)
        found = np.flatnonzero(c.found) + 1
        missing = np.flatnonzero(~c.found) + 1
        report["methods"][name] = {
            "version": version,
            "time_s": secs,
            "time_ratio_to_ours": secs / t_ours,
            "n_modes": res.n_modes,
            "found": found.tolist(),
            "missing": missing.tolist(),
            "frequency_error_pct": c.frequency_error_pct.tolist(),
            "damping_error_pct": c.damping_error_pct.tolist(),
            "mac": c.mac.tolist(),
        }
        fe = np.nanmax(np.abs(c.frequency_error_pct)) if c.n_found else np.nan
        ze = np.nanmax(np.abs(c.damping_error_pct)) if c.n_found else np.nan
        print(
            f"{name:28s} {version:12s} {secs:7.2f} s (x{secs / t_ours:5.2f}), {c.n_found:2d}/18 found, "
            f"max|df| {fe:.4f} %, max|dz| {ze:.2f} %, missing {missing.tolist()}"
        )
        for k in range(18):
            if c.found[k]:
                print(
                    f"    mode {k + 1:2d} {truth.frequency_hz[k]:9.4f} Hz: df {c.frequency_error_pct[k]:+.4f} %, "
                    f"dz {c.damping_error_pct[k]:+.2f} %, MAC {c.mac[k]:.4f}"
                )
    (out / "identify_peers.json").write_text(json.dumps(report, indent=1))
    print(f"wrote {out / 'identify_peers.json'}")


if __name__ == "__main__":
    main()
