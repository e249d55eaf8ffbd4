"""The beam family on the measured "clamped ruler" (pydvma): layout, clamp or not, fits, evidence, diagnose.

Run: ``OMP_NUM_THREADS=1 .venv/bin/python analysis/beam_ruler.py [--out DIR] [--n-boot N] [--no-diagnose]``.
Steps, each printed and written to ``beam_ruler.json``:

1. import the MAT file to UFF 58 (``analysis/beam_import.ruler_to_uff``) and read it back (by reciprocity:
   responses at the hammer's points g1 ... g10);
2. noise: the roughness (``noise_from_roughness``) per band in accelerance, mobility and receptance;
3. identify the modes (PolyMAX, order 80, 3-1000 Hz) and take the 7 bending modes nearest the peer's peaks; the
   residues of a pole PolyMAX splits into two (108.6 / 109.3 Hz, 211.7 / 214.4 Hz) are summed;
4. layout: least squares of ``c omega_n phi_n(x_j) phi_n(x_s)`` to the 70 residues (:func:`layout_fit`) with
   free-free shapes and with cantilever shapes (39.4 Hz as mode 2 and as mode 1), the sign pattern of each FRF's
   residues (a drive point has one sign in every mode), the drive-point hypothesis ``x_s = x_j``;
5. fit ``models/beam-ruler.toml`` (free-free Euler-Bernoulli) and the file with added physics (:data:`ADDED`:
   the README's clamp at the left end, an elastic clamp with free springs, the accelerometer's mass, rotary
   inertia, combinations), the evidence with ``g`` known and unknown (``beam_realdata.evidence_table``);
6. ``diagnose`` of the plain file (skipped with ``--no-diagnose``).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from beam_import import noise_from_roughness, ruler_to_uff
from beam_realdata import ADDED as FREE_FREE_ADDED
from beam_realdata import FREE_FREE_BL, diagnose_step, evidence_table, free_free_shape

from bayespelvis.frf.data import FRFData
from bayespelvis.identify import polymax
from bayespelvis.io.uff import read_uff
from bayespelvis.model.assembly import PelvisModel, build_model
from bayespelvis.model.spec import ModelSpec, extended, load_model

MODEL = Path(__file__).parents[1] / "models" / "beam-ruler.toml"
#: The peer's peaks that are bending modes in z (tests/data/realdata/README.md; 551 Hz, torsion, and 825 Hz left out).
PEER_BENDING_HZ = [39.67, 108.64, 211.79, 352.78, 517.58, 729.37, 968.6]
BAND_HZ = (20.0, 1000.0)
CANTILEVER_BL = np.array([1.875104069, 4.694091133, 7.854757438, 10.99554073, 14.13716839, 17.27875953, 20.42035225,
                          23.56194490])  # fmt: skip
#: PolyMAX poles within this fraction of a chosen bending pole are one mode split in two: their residues add.
SPLIT_RTOL = 0.02


def cantilever_shape(n: int, x: np.ndarray) -> np.ndarray:
    """Euler-Bernoulli clamped(x=0)-free mode ``n`` (0-based) at ``x / L``, ``int phi^2 = L`` (phi(L) = +-2)."""
    b = CANTILEVER_BL[n]
    s = (np.cosh(b) + np.cos(b)) / (np.sinh(b) + np.sin(b))
    return np.cosh(b * x) - np.cos(b * x) - s * (np.sinh(b * x) - np.sin(b * x))


SHAPES: dict[str, Callable[[int, np.ndarray], np.ndarray]] = {
    "free-free": free_free_shape,
    "cantilever (39.4 Hz = mode 2)": lambda n, x: cantilever_shape(n + 1, x),
    "cantilever (39.4 Hz = mode 1)": cantilever_shape,
}


def roughness_by_kind(data: FRFData, bands: list[tuple[float, float]]) -> dict[str, list[float]]:
    """``noise_from_roughness`` per band of the FRFs in accelerance, mobility and receptance (their own units)."""
    f, h = data.frequency_hz, data.as_kind("accelerance").H
    jw = 2j * np.pi * f
    return {
        kind: [noise_from_roughness(f, h / jw**p, b) for b in bands]
        for kind, p in (("accelerance", 0), ("mobility", 1), ("receptance", 2))
    }


def identified_bending_modes(data: FRFData) -> dict[str, Any]:
    """The 7 bending modes (PolyMAX order 80, 3-1000 Hz) nearest the peer's; split poles' residues summed.

    Returns
    -------
    dict
        ``frequency_hz`` (7,), ``damping_ratio`` (7,), ``residues`` (10, 7) complex, ``all_hz`` (every pole),
        ``split`` (the poles merged into each mode).
    """
    r = polymax(data, band=(3.0, 1000.0), order_max=80, uncertainty=False)
    idx = [int(np.argmin(np.abs(r.frequency_hz - p))) for p in PEER_BENDING_HZ]
    res = r.shapes[:, idx].copy()
    split: list[list[float]] = []
    for k, i in enumerate(idx):
        near = [j for j in range(r.n_modes) if j != i and abs(r.frequency_hz[j] / r.frequency_hz[i] - 1) < SPLIT_RTOL]
        for j in near:
            res[:, k] += r.shapes[:, j]
        split.append([float(r.frequency_hz[j]) for j in near])
    return {
        "frequency_hz": r.frequency_hz[idx],
        "damping_ratio": r.damping_ratio[idx],
        "residues": res,
        "all_hz": r.frequency_hz.tolist(),
        "all_damping_ratio": r.damping_ratio.tolist(),
        "split": split,
    }


def layout_fit(
    residues: np.ndarray,
    frequency_hz: np.ndarray,
    shape: Callable[[int, np.ndarray], np.ndarray],
    n_grid: int = 1001,
) -> dict[str, Any]:
    """Positions (fractions of L) of the hammer's points and the accelerometer from the accelerance residues.

    Least squares of ``r_jn = c omega_n phi_n(x_j) phi_n(x_s)`` (equal modal masses) over ``c``, ``x_s`` and each
    ``x_j`` on a grid of ``[0, L]``: for each ``x_s``, alternate the ``x_j`` (each its own 1-D search) and ``c``.

    Returns
    -------
    dict
        ``x_sensor``, ``x`` (n_frf,), ``c``, ``relative_misfit`` (``|r - pred|^2 / |r|^2``), and
        ``drive_point``: for each ``j`` the misfit with ``x_s = x_j`` held (the points refitted).
    """
    r = residues.imag
    n_mode = r.shape[1]
    omega = 2 * np.pi * np.asarray(frequency_hz)
    xs = np.linspace(0.0, 1.0, n_grid)
    s = np.array([shape(n, xs) for n in range(n_mode)])  # (n_mode, n_grid)

    def at_sensor(k: int) -> tuple[float, np.ndarray, float]:
        p = omega[:, None] * s[:, k][:, None] * s  # (n_mode, n_grid): per unit c, hammer at each x
        c = float(np.sign(r[-1].sum()) or 1.0) * np.sqrt(np.sum(r**2) * n_grid / (r.shape[0] * np.sum(p**2)))
        kj = np.zeros(r.shape[0], dtype=int)
        for _ in range(8):
            e = ((r[:, :, None] - c * p[None]) ** 2).sum(axis=1)  # (n_frf, n_grid)
            kj = e.argmin(axis=1)
            pred = p[:, kj].T
            c = float(np.sum(pred * r) / np.sum(pred * pred))
        pred = c * p[:, kj].T
        return float(np.sum((r - pred) ** 2) / np.sum(r**2)), kj, c

    best = (np.inf, np.zeros(0, dtype=int), 0.0, 0)
    for k in range(n_grid):
        if np.any(np.abs(s[:, k]) < 1e-3):
            continue
        e, kj, c = at_sensor(k)
        if e < best[0]:
            best = (e, kj, c, k)
    e, kj, c, k = best
    x = xs[kj]

    def drive_point_misfit(j: int) -> float:
        kk = int(np.argmin(np.abs(xs - x[j])))
        return at_sensor(kk)[0]

    return {
        "x_sensor": float(xs[k]),
        "x": x.tolist(),
        "c": c,
        "relative_misfit": e,
        "drive_point_misfit": [drive_point_misfit(j) for j in range(r.shape[0])],
    }


def oriented(fit: dict[str, Any]) -> dict[str, Any]:
    """A free-free layout mirrored (``x -> L - x``) if needed so that the accelerometer is in ``[L/2, L]``.

    Free-free shapes satisfy ``phi_n(L - x) = (-1)^n phi_n(x)``: a layout and its mirror fit the residues
    equally (the grid search may return either); the model file takes the accelerometer's end as ``x = L``.
    """
    if fit["x_sensor"] >= 0.5:
        return fit
    return {**fit, "x_sensor": 1.0 - fit["x_sensor"], "x": [1.0 - v for v in fit["x"]]}


def predicted_residues(fit: dict[str, Any], frequency_hz: np.ndarray, shape: Callable) -> np.ndarray:
    """``c omega_n phi_n(x_j) phi_n(x_s)`` (n_frf, n_mode) of a :func:`layout_fit` result."""
    omega = 2 * np.pi * np.asarray(frequency_hz)
    x = np.asarray(fit["x"])
    return np.array(
        [fit["c"] * omega[n] * shape(n, x) * shape(n, np.array(fit["x_sensor"])) for n in range(omega.size)]
    ).T


def sign_pattern(residues: np.ndarray) -> list[str]:
    """Per FRF the signs of the imaginary parts of its residues over the modes, e.g. ``"+-+-+-+"``."""
    return ["".join("+" if v > 0 else "-" for v in row) for row in residues.imag]


def _fragment_geometry(spec: ModelSpec, ends: dict[str, Any]) -> dict[str, Any]:
    g = copy.deepcopy(spec.raw["geometry"])
    g["ends"] = {**g["ends"], **ends}
    return g


def added_physics(spec: ModelSpec) -> dict[str, dict[str, Any]]:
    """Fragments of the candidates: the README's clamp, an elastic clamp, the accelerometer, rotary inertia.

    Priors: the elastic clamp's springs lognormal about the stiffness of a cantilever's root (``3 EI / L^3`` and
    ``EI / L``), sigma 3 (a factor 20), so that the fit can reach both a free end and a clamp; the accelerometer
    up to 2 % of the beam's ~9.6 kg per metre; the rotary inertia as for the free-free beam.
    """
    ei = float(spec.raw["parameters"]["EI"]["value"])
    return {
        "clamped_left": {"geometry": _fragment_geometry(spec, {"left": {"support": "clamped"}})},
        "elastic_clamp": {
            "geometry": _fragment_geometry(
                spec, {"left": {"support": "elastic", "translational": "k_clamp", "rotational": "kr_clamp"}}
            ),
            "parameters": {
                "k_clamp": {"value": 3 * ei, "unit": "N/m",
                            "prior": {"distribution": "lognormal", "median": 3 * ei, "sigma": 3.0}},
                "kr_clamp": {"value": ei, "unit": "N m/rad",
                             "prior": {"distribution": "lognormal", "median": ei, "sigma": 3.0}},
            },
        },
        "sensor_mass": FREE_FREE_ADDED["sensor_mass"],
        "rotary_inertia": {
            "geometry": {**spec.raw["geometry"], **FREE_FREE_ADDED["rotary_inertia"]["geometry"]},
            "parameters": FREE_FREE_ADDED["rotary_inertia"]["parameters"],
        },
    }  # fmt: skip


#: The candidate models: the plain file (None) and combinations of :func:`added_physics` (applied in order).
COMBINATIONS: dict[str, tuple[str, ...]] = {
    "Euler-Bernoulli": (),
    "+ clamped_left": ("clamped_left",),
    "+ elastic_clamp": ("elastic_clamp",),
    "+ sensor_mass": ("sensor_mass",),
    "+ rotary_inertia": ("rotary_inertia",),
    "+ sensor_mass + rotary_inertia": ("sensor_mass", "rotary_inertia"),
}


def candidate_models(spec: ModelSpec, names: list[str] | None = None) -> dict[str, PelvisModel]:
    """The models of :data:`COMBINATIONS` (or those of ``names``), built."""
    out = {}
    for label, parts in COMBINATIONS.items():
        if names is not None and label not in names:
            continue
        s = spec
        for p in parts:
            frag = added_physics(s)[p]
            s = extended(s, frag, name=f"{s.name}+{p}")
        out[label] = build_model(s)
    return out


def run(out: Path, n_boot: int, do_diagnose: bool) -> dict[str, Any]:
    """Steps 1-6 of the module docstring; returns the JSON report."""
    report: dict[str, Any] = {}
    data = read_uff(ruler_to_uff(out / "beam_ruler.uff", band=BAND_HZ))
    report["noise_g"] = data.noise_g
    bands = [(20.0, 100.0), (100.0, 250.0), (250.0, 500.0), (500.0, 750.0), (750.0, 1000.0)]
    rough = roughness_by_kind(data, [(3.0, 10.0), (10.0, 20.0), *bands])
    report["roughness"] = {"bands_hz": [[3.0, 10.0], [10.0, 20.0], *bands], **rough}
    print("roughness per band", report["roughness"]["bands_hz"])
    for k in ("accelerance", "mobility", "receptance"):
        v = rough[k][2:]
        print(
            f"  {k:>12}: "
            + " ".join(f"{x:.2e}" for x in rough[k])
            + f"   (max/min in 20-1000 Hz: {max(v) / min(v):.1f})"
        )

    ident = identified_bending_modes(data)
    f_id = ident["frequency_hz"]
    report["identified"] = {
        "frequency_hz": f_id.tolist(),
        "damping_ratio": ident["damping_ratio"].tolist(),
        "split_poles_hz": ident["split"],
        "all_poles_hz": ident["all_hz"],
        "all_damping_ratio": ident["all_damping_ratio"],
        "ratios_to_first": (f_id / f_id[0]).tolist(),
        "free_free_ratios": ((FREE_FREE_BL[:7] / FREE_FREE_BL[0]) ** 2).tolist(),
        "cantilever_ratios_from_mode2": ((CANTILEVER_BL[1:8] / CANTILEVER_BL[1]) ** 2).tolist(),
    }  # fmt: skip
    print("\nidentified bending (Hz):", np.round(f_id, 3).tolist(), "split:", ident["split"])
    print("ratios f_n / f_1:", np.round(f_id / f_id[0], 4).tolist())
    print("free-free EB    :", np.round(report["identified"]["free_free_ratios"], 4).tolist())
    print("cantilever n>=2 :", np.round(report["identified"]["cantilever_ratios_from_mode2"], 4).tolist())
    res = ident["residues"]
    report["sign_pattern"] = sign_pattern(res)
    print("residue signs per FRF (g1 ... g10):", report["sign_pattern"])
    report["layout"] = {}
    for name, shape in SHAPES.items():
        lf = layout_fit(res, f_id, shape)
        if name == "free-free":
            lf = oriented(lf)
        report["layout"][name] = lf
        print(f"\nlayout, {name}: misfit {lf['relative_misfit']:.4f}, x_s = {lf['x_sensor']:.3f}, c = {lf['c']:.4g}")
        print("  x_j:", np.round(lf["x"], 3).tolist())
        print("  drive-point misfit (x_s = x_j):", np.round(lf["drive_point_misfit"], 3).tolist())
    ff = report["layout"]["free-free"]
    ratio = res.imag / predicted_residues(ff, f_id, free_free_shape)
    report["layout_residue_ratio"] = ratio.tolist()
    print("measured / predicted residues (free-free layout):\n", np.round(ratio, 2))

    spec = load_model(MODEL)
    rec = data.as_kind("receptance").band(*spec.lines.band).thinned(spec.lines.max_lines)
    report["lines"] = {"n": int(rec.frequency_hz.size), "band_hz": list(spec.lines.band)}
    models = candidate_models(spec)
    report["models"] = evidence_table(models, rec, f_id[:6])
    for label, row in report["models"].items():
        print(f"{label}: {row['theta']}  ({row['seconds']:.0f} s)")

    if do_diagnose:
        diagnose_step(models["Euler-Bernoulli"], rec, n_boot, report)
    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/analysis/ruler")
    parser.add_argument("--n-boot", type=int, default=200)
    parser.add_argument("--no-diagnose", action="store_true", help="skip step 6 (several minutes)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = run(out, args.n_boot, not args.no_diagnose)
    (out / "beam_ruler.json").write_text(json.dumps(report, indent=1, default=float))


if __name__ == "__main__":
    main()
