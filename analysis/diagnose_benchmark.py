"""Concealed-effect benchmark of ``diagnose`` (issue 10, item 6): false alarms, detection, naming, confusion.

Every recording is simulated with a *truth* model -- ``models/pelvis.toml``, or that file extended by one
candidate's fragment of :func:`bayespelvis.diagnose.candidates.library` (the concealed effect), or by an
effect outside the library -- at a specimen away from Table 1 (``draw_specimen(model, rng, 0.15)`` with one of
the paper's 7 cases), on the 0.05 Hz grid with the paper's Eq. 8 noise (``5e-6``) or 40 times it, and diagnosed
with the plain model file.

Phases (one JSON per recording under ``OUT/runs``; a rerun skips what is there, so an interrupted run continues):

1. *thresholds*: one clean recording per (case, noise level); its first round gives, per family, ``z_crit``, the
   family's critical score (``NullDraws.critical_statistic``: its share of the level in the min-p over families),
   and, for reference, ``z_crit / Screen.norm`` on that recording. These recordings also count as clean recordings.
2. *concealed*: each family at 1x, 3x and 10x the threshold of one fixed sub-candidate (paper noise) and at 3x
   (on two cases) and 10x (40x noise). The threshold is the concealed recording's own (:func:`own_threshold`:
   ``z_crit`` of its case and noise level; the expected score of the effect's exact change of the FRFs at its
   specimen, along the candidate's projected signature ``Screen.unit``; the Eq. 8 noise of the recording with the
   effect); a level beyond the tested parameter's prior is recorded as such, not simulated.
   *clean*: the remaining clean recordings (>= 100 in all); *outside*: effects not in the
   library (a rotated sensor on one channel, a delay on one channel only, a mass on one point only).
3. *default*: a few recordings with the default settings (global search with its Latin-hypercube starts,
   ``DiagnoseSettings()``), to compare with the reduced settings of the bulk.

The bulk uses reduced settings (``--max-lines``, ``--n-boot``, ``identify=False``) with the tool's own baseline fit
(``update.search.fit``, the global search). ``--fit oracle`` replaces that fit by one local fit of Eq. 6 started at
the specimen's own parameters (``update.local.local_fit``): the tests at the optimum, without the search (used to
tell a failed search from a miscalibrated test). ``OUT/summary.json`` and ``OUT/summary.md`` hold the tables of
``docs/diagnose.md``.

Run: ``python analysis/diagnose_benchmark.py --out /tmp/diagbench --workers 2`` (``--summary-only`` rebuilds the
tables from the runs on disk).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

ALPHA = 0.01
NOISE = {"paper": 5e-6, "40x": 40 * 5e-6}
#: The sub-candidate concealed for each family (label in the library).
CONCEALED = {
    "sensor_mass": "every measurement point",
    "support_stiffness": "sacrum",
    "stiffness_frequency_law": "exponent 2",
    "structural_damping": "loss factor on K",
    "time_delay": "all channels",
    "attached_resonator": "ilium_L.p2.y, 121 Hz",
    "channel_gain": "sacrum.p2.z",
}
LEVELS = {"paper": (1.0, 3.0, 10.0), "40x": (3.0, 10.0)}
OUTSIDE = ("rotated_sensor", "channel_delay", "single_point_mass")
SEED = 20261216
#: Version of the concealed recordings' design (2: each recording's own threshold, :func:`own_threshold`; 3: that
#: threshold from the effect's exact change of the FRFs, not its first-order term); a rerun
#: into a directory holding records of another version makes them again.
DESIGN = 3


def _families() -> tuple[str, ...]:
    from bayespelvis.diagnose.candidates import FAMILIES

    return FAMILIES


# --------------------------------------------------------------------------------------------- jobs
def plan(n_clean: int, n_default: int) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """Phase 1, phase 2 and phase 3 jobs (dicts of plain values)."""
    clean = []
    for i in range(n_clean):
        noise = ("paper", "40x")[i % 2]
        case = 1 + (i // 2) % 7
        clean.append({"id": f"clean_{i:03d}", "kind": "clean", "case": case, "noise": noise, "index": i})
    phase1 = [dict(j, thresholds=True) for j in clean[:14]]
    concealed = []
    k = 0
    for noise, levels in LEVELS.items():
        for fam in CONCEALED:
            for lev in levels:
                case = 1 + k % 7
                concealed.append(
                    {
                        "id": f"conc_{fam}_{lev:g}x_{noise}",
                        "kind": "concealed",
                        "family": fam,
                        "level": lev,
                        "case": case,
                        "noise": noise,
                        "index": 1000 + k,
                    }
                )
                k += 1
    # a second case for each family at 3 x and 40 x noise: a family's threshold varies ~10 x between cases and
    # specimens, and on some it lies beyond the family's prior (then that recording cannot be made)
    main_case = {j["family"]: j["case"] for j in concealed if j["noise"] == "40x" and j["level"] == 3.0}
    for j, fam in enumerate(CONCEALED):
        case = 1 + (j + 3) % 7
        case = 1 + case % 7 if case == main_case[fam] else case  # another case than the first recording's
        concealed.append(
            {
                "id": f"conc_{fam}_3x_40x_b",
                "kind": "concealed",
                "family": fam,
                "level": 3.0,
                "case": case,
                "noise": "40x",
                "index": 1500 + j,
                "replicate": 1,
            }
        )
    outside = [
        {
            "id": f"out_{eff}_{noise}",
            "kind": "outside",
            "effect": eff,
            "case": 7 - j,
            "noise": noise,
            "index": 2000 + 10 * j + n,
        }
        for j, eff in enumerate(OUTSIDE)
        for n, noise in enumerate(NOISE)
    ]
    # interleave so that a partial run covers every kind
    rest: list[dict[str, Any]] = []
    queues = [concealed[:21], outside[::2], clean[14:], concealed[21:], outside[1::2]]
    while any(queues):
        for q in queues:
            if q:
                rest.append(q.pop(0))
    defaults = [
        {"id": "default_clean_0", "kind": "clean", "case": 7, "noise": "paper", "index": 3000, "default": True},
        {
            "id": "default_conc_support_stiffness_3x_paper",
            "kind": "concealed",
            "family": "support_stiffness",
            "level": 3.0,
            "case": 7,
            "noise": "paper",
            "index": 3001,
            "default": True,
        },
        {"id": "default_clean_1", "kind": "clean", "case": 3, "noise": "40x", "index": 3002, "default": True},
    ][:n_default]
    if defaults:  # the first default-settings recording early, so that even a cut run compares the two settings
        rest.insert(8, defaults.pop(0))
    return phase1, rest, defaults


# --------------------------------------------------------------------------------------------- recordings
@functools.lru_cache(maxsize=1)
def _model() -> Any:
    from bayespelvis.model.assembly import default_model

    return default_model()


def _specimen(job: dict[str, Any]) -> tuple[np.random.Generator, Any]:
    from bayespelvis.model.cases import get_case
    from bayespelvis.model.specimens import draw_specimen

    model = _model()
    rng = np.random.default_rng([SEED, int(job["index"])])
    return rng, get_case(job["case"]).theta(model, draw_specimen(model, rng, 0.15))


def _subcandidate(family: str) -> Any:
    from bayespelvis.diagnose.candidates import library

    (cand,) = [c for c in library(_model()) if c.family == family and c.label == CONCEALED[family]]
    return cand


def _truth_of(cand: Any, theta_base: Any, psi: float) -> tuple[Any, Any]:
    """The truth model (plain file + the candidate's fragment) and its full vector with the tested parameter psi."""
    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.spec import extended

    base = _model()
    truth = build_model(extended(base.spec, cand.fragment, name=f"truth+{cand.family}"))
    theta = truth.parameters.nominal.copy()
    theta[truth.parameters.indices(base.parameters.names)] = theta_base
    for name, value in cand.held.items():
        if name in truth.parameters.names:
            theta[truth.parameters.index(name)] = value
    theta[truth.parameters.index(cand.parameter)] = psi
    return truth, theta


def _prior_support(cand: Any) -> tuple[float, float]:
    """The support of the tested parameter's (uniform) prior in the candidate's fragment."""
    prior = cand.fragment["parameters"][cand.parameter]["prior"]
    return float(prior["lower"]), float(prior["upper"])


def own_threshold(cand: Any, theta: Any, z_crit: float, level: float, factor: float, max_lines: int) -> dict[str, Any]:
    """The concealed effect at ``level`` x the recording's own threshold, at its own specimen and noise.

    The threshold is the effect whose expected score reaches ``z_crit``: ``z(psi) = u^T w(H_psi - H_0) / g(psi)``,
    ``u`` the candidate's projected unit signature at the specimen (``Screen.unit``, on the diagnosis lines), ``w``
    the whitening at ``g = 1``, ``H_psi - H_0`` the effect's *exact* change of the noise-free FRFs and ``g(psi) =
    factor max|H_psi|`` Eq. 8's amplitude of the recording *with* the effect. That is the score of the noise-free
    recording at the specimen with the baseline re-fitted to first order (the mean of the screen's ``z`` over
    noise draws, to first order in the fit's error). ``psi`` solves ``z(psi) = level z_crit``.

    Both factors are the recording's own. ``max|H|`` is a sharp low mode's peak as sampled by the 0.05 Hz grid: it
    varies ~7 x between specimens, and an effect that moves that mode changes it (a 1.7 g sensor mass at 40 x:
    4.4 x). And the effect's change is not its first-order term ``(psi - psi_0) s``: adding damping to a mode of
    0.01 % damping (case 1) caps a peak that ``s`` extrapolates without bound (a loss factor at "3 x" of the first
    order had ``z = 2.4``, not ``9``, at the truth). ``threshold_linear`` is the first-order threshold
    ``z_crit g / ||(I - P) s||`` at the same ``g`` (that of the exact root). ``threshold`` is ``(psi - psi_0) /
    level``: for a nonlinear effect it depends on the level.

    ``psi``: the first sign change on a geometric scan (19 % steps, past the prior's upper bound), then Brent's
    method; NaN when the scan finds no root (beyond the prior). When a sharp mode moves between grid lines ``g(psi)``
    oscillates, and a step can hold more than one root.
    """
    from scipy.optimize import brentq

    from bayespelvis.diagnose.baseline import baseline_state, whiten
    from bayespelvis.diagnose.screen import screen
    from bayespelvis.frf.data import simulate
    from bayespelvis.workflows.diagnose import select_lines

    model = _model()
    plain = simulate(model, theta, "modal")
    lines = select_lines(plain, max_lines, model.spec.lines.band)
    base = baseline_state(model, lines, theta, model.free_parameters(), 1.0)
    scr = screen(base, [cand])
    n1, unit = float(scr.norm[0]), scr.unit[:, 0]
    used = np.isin(plain.frequency_hz, lines.frequency_hz)
    psi0 = float(cand.null_value)

    def expected(psi: float) -> tuple[float, float]:
        """``(z(psi), g(psi))``."""
        truth, th = _truth_of(cand, theta, psi)
        h = simulate(truth, th, "modal").H
        g = factor * float(np.abs(h).max())
        return float(unit @ whiten(h[base.rows][:, used] - base.h_model, base.sigma)) / g, g

    def excess(psi: float) -> float:
        return expected(psi)[0] - level * z_crit

    g0 = factor * float(np.abs(plain.H).max())
    step = level * z_crit * g0 / n1  # the first-order effect at level x the threshold without the effect
    reach = max(50.0, 1.01 * (_prior_support(cand)[1] - psi0) / step)  # beyond the prior's upper bound
    grid = psi0 + step * np.geomspace(0.05, reach, 41 + int(4 * np.log(reach / 50.0)))
    ex = np.array([excess(p) for p in grid])
    out = {"g_plain": g0, "n1": n1}
    if ex[0] >= 0 or not np.any(ex >= 0):  # no root on the scan (it reaches past the prior): beyond the prior
        return dict(out, psi=float("nan"), threshold=float("nan"), threshold_linear=float("nan"), g=float("nan"))
    k = int(np.argmax(ex >= 0))
    psi = float(brentq(excess, grid[k - 1], grid[k], xtol=1e-4 * abs(grid[k] - psi0)))
    g = expected(psi)[1]
    return dict(out, psi=psi, threshold=(psi - psi0) / level, threshold_linear=z_crit * g / n1, g=g)


def _noisy(data: Any, h: Any, factor: float, rng: np.random.Generator) -> Any:
    """The recording ``h`` (noise-free, modal grid) with Eq. 8 noise of ``g = factor max|h|``."""
    from bayespelvis.frf.noise import add_eq8_noise

    noisy = add_eq8_noise(h, rng, factor=factor)
    return replace(data, H=noisy.H, noise_g=noisy.g)


def _outside(effect: str, theta: Any, factor: float, rng: np.random.Generator) -> tuple[Any, dict[str, Any]]:
    """Effects outside the library, applied to the noise-free recording before its noise."""
    from bayespelvis.frf.data import simulate
    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.spec import extended

    model = _model()
    labels = [c.label for c in model.outputs]
    if effect == "single_point_mass":
        frag = {
            "parameters": {
                "m_one": {
                    "value": 0.01,
                    "unit": "kg",
                    "prior": {"distribution": "uniform", "lower": 0.0, "upper": 0.05},
                }
            },
            "terms": [{"law": "point_mass", "name": "one_sensor", "parameter": "m_one", "points": ["ilium_R.p3"]}],
        }
        truth = build_model(extended(model.spec, frag, name="truth+one_mass"))
        th = truth.parameters.nominal.copy()
        th[truth.parameters.indices(model.parameters.names)] = theta
        clean = simulate(truth, th, "modal")
        return _noisy(clean, clean.H, factor, rng), {"mass_kg": 0.01, "point": "ilium_R.p3"}
    clean = simulate(model, theta, "modal")
    h = clean.H.copy()
    if effect == "rotated_sensor":  # the sensor at ilium_L.p3 turned by 3 degrees about z: x' = cos x + sin y
        a = np.deg2rad(3.0)
        ix, iy = labels.index("ilium_L.p3.x"), labels.index("ilium_L.p3.y")
        hx, hy = h[ix].copy(), h[iy].copy()
        h[ix], h[iy] = np.cos(a) * hx + np.sin(a) * hy, -np.sin(a) * hx + np.cos(a) * hy
        info: dict[str, Any] = {"angle_deg": 3.0, "channels": ["ilium_L.p3.x", "ilium_L.p3.y"]}
    elif effect == "channel_delay":  # 50 us delay on one channel only (the library's delay is on all channels)
        ic = labels.index("ilium_R.p1.y")
        h[ic] *= np.exp(-1j * clean.omega * 5e-5)
        info = {"tau_s": 5e-5, "channels": ["ilium_R.p1.y"]}
    else:
        raise ValueError(f"unknown effect {effect!r}")
    return _noisy(clean, h, factor, rng), info


def _oracle_fit(truth: Any, model: Any, data: Any, names: Any, rng: Any = None, **options: Any) -> Any:
    """One local fit started at the specimen's own parameters (the truth); ``weights`` of the tool's call kept."""
    from bayespelvis.update.cost import UpdateCost
    from bayespelvis.update.local import local_fit

    if len(truth) != model.parameters.names.__len__():  # a refit's start search (an extended model): the real one
        from bayespelvis.update import search

        return search._bench_full_fit(model, data, names, rng=rng, **options)  # type: ignore[attr-defined]
    weights = options.get("weights")
    kw = {"within_prior": bool(options.get("within_prior", False))} | ({} if weights is None else {"weights": weights})
    cost = UpdateCost(model, data, names, fixed=truth, **kw)
    return local_fit(cost, cost.clip(cost.x_of(truth)))


def _thresholds_path(out: Path, case: int, noise: str) -> Path:
    return out / "thresholds" / f"case{case}_{noise}.json"


def _write(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=float))
    tmp.replace(path)


def _thresholds(diag: Any) -> dict[str, Any]:
    rd = diag.rounds[0]
    scr, null = rd.screen, rd.null
    z_overall = float(np.sqrt(np.quantile(null.overall_max, 1 - ALPHA / 2)))
    fams = scr.families()
    out: dict[str, Any] = {"z_crit_largest_score": z_overall, "families": {}}
    for fam in sorted(set(fams)):
        z_crit = float(np.sqrt(null.critical_statistic(fam, ALPHA / 2)))  # the family's share of the level (min-p)
        idx = [i for i, f in enumerate(fams) if f == fam]
        chosen = [i for i in idx if scr.candidates[i].label == CONCEALED.get(fam)]
        i = chosen[0] if chosen else idx[0]
        out["families"][fam] = {
            "label": scr.candidates[i].label,
            "parameter": scr.candidates[i].parameter,
            "null_value": scr.candidates[i].null_value,
            "z_crit": z_crit,
            "threshold": z_crit / float(scr.norm[i]),
            "min_threshold_over_subcandidates": float(np.min(z_crit / scr.norm[idx])),
            "z_crit_family_only": float(np.sqrt(np.quantile(null.family_max[fam], 1 - ALPHA / 2))),
        }
    return out


def run_job(job: dict[str, Any], out_dir: str, max_lines: int, n_boot: int, fit: str = "search") -> dict[str, Any]:
    """Simulate, diagnose and store one recording."""
    import bayespelvis.update.search as search
    from bayespelvis.cli.diagnose import TIME_BUDGET_S
    from bayespelvis.frf.data import simulate
    from bayespelvis.workflows.diagnose import DiagnoseSettings, diagnose

    out = Path(out_dir)
    default = bool(job.get("default"))
    if not hasattr(search, "_bench_full_fit"):
        search._bench_full_fit = search.fit  # type: ignore[attr-defined]
    oracle = fit == "oracle" and not default
    settings = (
        DiagnoseSettings(seed=int(job["index"]), time_budget_s=TIME_BUDGET_S)  # the CLI's defaults
        if default
        # the oracle replaces the whole baseline search: one local fit from the truth, no second search
        else DiagnoseSettings(
            max_lines=max_lines, n_boot=n_boot, identify=False, seed=int(job["index"]), peak_search=not oracle
        )
    )
    model = _model()
    rng, theta = _specimen(job)
    factor = NOISE[job["noise"]]
    rec: dict[str, Any] = dict(job, design=DESIGN) if job["kind"] == "concealed" else dict(job)
    if job["kind"] == "clean":
        data = simulate(model, theta, "modal", noise=True, rng=rng, noise_factor=factor)
    elif job["kind"] == "concealed":
        tpath = _thresholds_path(out, job["case"], job["noise"])
        thr = json.loads(tpath.read_text())["families"][job["family"]]
        if default:  # thresholds of the default settings are not measured: the reduced ones (a larger effect)
            rec["threshold_note"] = "reduced-settings threshold"
        cand = _subcandidate(job["family"])
        own = own_threshold(cand, theta, thr["z_crit"], job["level"], factor, max_lines)
        psi = own["psi"]
        lo, hi = _prior_support(cand)
        if not lo <= psi <= hi:  # NaN or outside: the family cannot be detected at this level within its prior
            rec.update(sub_candidate=cand.label, parameter=cand.parameter, psi=psi, threshold=own["threshold"])
            rec.update(beyond_prior=[lo, hi], threshold_of_the_reference_recording=thr["threshold"])
            _write(out / "runs" / f"{job['id']}.json", rec)
            return rec
        truth, th = _truth_of(cand, theta, psi)
        data = simulate(truth, th, "modal", noise=True, rng=rng, noise_factor=factor)
        rec.update(
            sub_candidate=cand.label,
            parameter=cand.parameter,
            threshold=own["threshold"],
            threshold_linear=own["threshold_linear"],
            threshold_of_the_reference_recording=thr["threshold"],
            noise_g_without_the_effect=own["g_plain"],
            psi=psi,
            truth_added={
                n: float(th[truth.parameters.index(n)])
                for n in truth.parameters.names
                if n not in model.parameters.names
            },
        )
    else:
        data, info = _outside(job["effect"], theta, factor, rng)
        rec["effect_detail"] = info
    search.fit = functools.partial(_oracle_fit, theta) if oracle else search._bench_full_fit  # type: ignore
    settings_dict = {
        k: getattr(settings, k)
        for k in ("max_lines", "n_boot", "alpha", "max_rounds", "n_refit", "identify", "peak_search")
    }
    rec["settings"] = dict(
        settings_dict, fit="local fit from the truth" if oracle else "the tool's own (workflows.diagnose)"
    )
    t0 = time.time()
    c0 = time.process_time()
    diag = diagnose(model, data, settings)
    rec["wall_s"] = time.time() - t0
    rec["cpu_s"] = time.process_time() - c0
    js = diag.to_json()
    js.pop("modes", None)
    rec["diagnosis"] = js
    cons = diag.consistency
    rec["consistency"] = {
        "p_value": float(cons.p_value),
        "worst_channel_always": None if cons.worst_channel < 0 else diag.final.data.labels[cons.worst_channel],
        "worst_share": float(np.max(cons.channel_share)) if cons.channel_share.size else None,
    }
    rd = diag.rounds[0]
    rec["family_p"] = rd.family_p
    rec["best_z"] = {f: float(rd.screen.z[rd.screen.best_of(f)]) for f in rd.family_p}
    rec["refits"] = [
        {"family": r.candidate.family, "label": r.candidate.label, "log_bf": r.log_bayes_factor, "added": r.added}
        for rdx in diag.rounds
        for r in rdx.refits
    ]
    if job.get("thresholds"):
        _write(_thresholds_path(out, job["case"], job["noise"]), _thresholds(diag))
    _write(out / "runs" / f"{job['id']}.json", rec)
    return rec


# --------------------------------------------------------------------------------------------- summary
def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval of ``k`` successes in ``n``."""
    a = (1 - level) / 2
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a, k + 1, n - k))
    return lo, hi


def _covered(rec: dict[str, Any]) -> bool | None:
    """Whether the named candidate's 99.7 % intervals hold the truth of every added parameter: ``mean -+ 3 sd``
    (the JSON's ``interval_99_7`` is that interval, cut to the prior; a profile interval where one was taken)."""
    fam = rec["family"]
    cands = {c["name"]: c for c in rec["diagnosis"]["candidates"]}
    if rec["diagnosis"]["missing_physics"] != fam or not cands.get(fam, {}).get("parameters"):
        return None
    ok = True
    for name, ps in cands[fam]["parameters"].items():
        truth = rec["truth_added"].get(name)
        if truth is None or ps["sd"] is None or not np.isfinite(ps["sd"]):
            continue
        ok &= abs(ps["mean"] - truth) <= 3 * ps["sd"]
    return bool(ok)


def summarize(out: Path) -> dict[str, Any]:
    """Tables of the benchmark from the runs on disk (``summary.json``, ``summary.md``)."""
    runs = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    fams = _families()
    s: dict[str, Any] = {"n_runs": len(runs)}
    md: list[str] = []
    # thresholds
    md.append("### Thresholds (z_crit / Screen.norm, reduced settings; z_crit per family, min-p)\n")
    md.append("| case | noise | largest-score z_crit | " + " | ".join(fams) + " |")
    md.append("|---|---|---|" + "---|" * len(fams))
    s["thresholds"] = {}
    for p in sorted((out / "thresholds").glob("*.json")):
        t = json.loads(p.read_text())
        s["thresholds"][p.stem] = t
        case, noise = p.stem.split("_")
        fam_t = t["families"]
        cells = [
            f"{fam_t[f]['threshold']:.3g}" + (f" (z {fam_t[f]['z_crit']:.2f})" if "z_crit" in fam_t[f] else "")
            if f in fam_t
            else "-"
            for f in fams
        ]
        z_all = t.get("z_crit_largest_score", t.get("z_crit", float("nan")))
        md.append(f"| {case[4:]} | {noise} | {z_all:.2f} | " + " | ".join(cells) + " |")
    # false alarms
    md.append("\n### Clean recordings\n")
    md.append("| settings | noise | n | detected | named | interval (95 %, Clopper-Pearson) |")
    md.append("|---|---|---|---|---|---|")
    s["clean"] = {}
    clean = [r for r in runs if r["kind"] == "clean"]
    for sett in ("reduced", "default"):
        for noise in (*NOISE, "all"):
            sel = [
                r
                for r in clean
                if bool(r.get("default")) == (sett == "default") and (noise == "all" or r["noise"] == noise)
            ]
            if not sel:
                continue
            k = sum(r["diagnosis"]["mismatch"]["detected"] for r in sel)
            named = Counter(
                r["diagnosis"]["missing_physics"] for r in sel if r["diagnosis"]["missing_physics"] != "none"
            )
            lo, hi = clopper_pearson(k, len(sel))
            s["clean"][f"{sett}_{noise}"] = {"n": len(sel), "detected": k, "interval": [lo, hi], "named": dict(named)}
            md.append(
                f"| {sett} | {noise} | {len(sel)} | {k} ({k / len(sel):.1%}) | {dict(named) or '-'} |"
                f" [{lo:.3%}, {hi:.3%}] |"
            )
    # detection and naming
    md.append("\n### Concealed effects (detected / named correctly / 99.7 % interval holds the truth)\n")
    levels = sorted(
        {
            (r["noise"], r["level"], r.get("replicate", 0))
            for r in runs
            if r["kind"] == "concealed" and not r.get("default")
        }
    )
    md.append("| family | " + " | ".join(f"{lv:g}x {n}" + (f" #{k + 1}" if k else "") for n, lv, k in levels) + " |")
    md.append("|---|" + "---|" * len(levels))
    s["concealed"] = {}
    conc = [r for r in runs if r["kind"] == "concealed" and not r.get("default")]
    diagnosed = [r for r in conc if not r.get("beyond_prior")]
    for fam in fams:
        cells = []
        for noise, lv, rep in levels:
            sel = [
                r
                for r in conc
                if r["family"] == fam and r["noise"] == noise and r["level"] == lv and r.get("replicate", 0) == rep
            ]
            if not sel:
                cells.append("-")
                continue
            r = sel[0]
            key = f"{fam}_{lv:g}x_{noise}" + ("_b" if rep else "")
            if r.get("beyond_prior"):
                s["concealed"][key] = {
                    "psi": r["psi"],
                    "beyond_prior": r["beyond_prior"],
                }
                above = f"{r['psi']:.3g} > " if np.isfinite(r["psi"]) else "no root up to "
                cells.append(f"beyond the prior ({above}{r['beyond_prior'][1]:.3g})")
                continue
            d = r["diagnosis"]
            cov = _covered(r)
            s["concealed"][key] = {
                "detected": d["mismatch"]["detected"],
                "verdict": d["missing_physics"],
                "found": d["found"],
                "covered": cov,
                "psi": r["psi"],
                "chi2_before": d["improvement"]["chi2_per_dof_before"],
                "chi2_after": d["improvement"]["chi2_per_dof_after"],
                "p_value": d["mismatch"]["p_value"],
            }
            mark = ("D" if d["mismatch"]["detected"] else "-") + ("N" if d["missing_physics"] == fam else "")
            if d["missing_physics"] not in (fam, "none"):
                mark += f" ({d['missing_physics']})"
            if cov is not None:
                mark += " C" if cov else " c!"
            cells.append(mark)
        md.append(f"| {fam} | " + " | ".join(cells) + " |")
    md.append("\nD: detected, N: named correctly, (x): the verdict when not the family, C: intervals hold the truth.")
    # confusion matrices
    cols = (*fams, "none", "unexplained")
    s["confusion"] = {}
    for lv in (3.0, 10.0):
        sel = [r for r in diagnosed if r["level"] == lv]
        mat = {f: Counter(r["diagnosis"]["missing_physics"] for r in sel if r["family"] == f) for f in fams}
        s["confusion"][f"{lv:g}x"] = {f: dict(c) for f, c in mat.items()}
        md.append(f"\n### Confusion at {lv:g}x (both noise levels; rows concealed, columns named)\n")
        md.append("| concealed \\ named | " + " | ".join(cols) + " |")
        md.append("|---|" + "---|" * len(cols))
        for f in fams:
            md.append(f"| {f} | " + " | ".join(str(mat[f].get(c, 0) or "") for c in cols) + " |")
    # outside the library
    md.append("\n### Effects outside the library\n")
    md.append("| effect | noise | detected | verdict | hot channels (map) | consistency p | worst channel |")
    md.append("|---|---|---|---|---|---|---|")
    s["outside"] = {}
    for r in [r for r in runs if r["kind"] == "outside"]:
        d = r["diagnosis"]
        hot = d["mismatch"]["channels"]
        s["outside"][r["id"]] = {
            "verdict": d["missing_physics"],
            "hot": hot,
            "consistency": r["consistency"],
            "detail": r["effect_detail"],
        }
        md.append(
            f"| {r['effect']} {r['effect_detail']} | {r['noise']} | {d['mismatch']['detected']}"
            f" | {d['missing_physics']}"
            f" | {', '.join(hot[:6])}{' ...' if len(hot) > 6 else ''} ({len(hot)}) | {r['consistency']['p_value']:.3g}"
            f" | {r['consistency']['worst_channel_always']} ({r['consistency']['worst_share']:.2f}) |"
        )
    # runtime
    md.append("\n### Runtime per diagnosis (wall, CPU)\n")
    md.append("| settings | kind | n | wall median (s) | CPU median (s) |")
    md.append("|---|---|---|---|---|")
    for sett in ("reduced", "default"):
        for kind in ("clean", "concealed", "outside"):
            sel = [
                r for r in runs if r["kind"] == kind and bool(r.get("default")) == (sett == "default") and "wall_s" in r
            ]
            if sel:
                w = float(np.median([r["wall_s"] for r in sel]))
                c = float(np.median([r["cpu_s"] for r in sel]))
                md.append(f"| {sett} | {kind} | {len(sel)} | {w:.0f} | {c:.0f} |")
    s["total_wall_s"] = float(sum(r.get("wall_s", 0.0) for r in runs))
    _write(out / "summary.json", s)
    (out / "summary.md").write_text("\n".join(md) + "\n")
    return s


# --------------------------------------------------------------------------------------------- driver
def _done(path: Path, job: dict[str, Any]) -> bool:
    """Whether the job's record is on disk (a concealed one of this :data:`DESIGN`)."""
    if not path.exists():
        return False
    return job["kind"] != "concealed" or json.loads(path.read_text()).get("design") == DESIGN


def _run_all(jobs: list[dict[str, Any]], out: Path, workers: int, max_lines: int, n_boot: int, fit: str) -> None:
    todo = [j for j in jobs if not _done(out / "runs" / f"{j['id']}.json", j)]
    if not todo:
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futs = {pool.submit(run_job, j, str(out), max_lines, n_boot, fit): j for j in todo}
        for f in as_completed(futs):
            j = futs[f]
            try:
                r = f.result()
                if r.get("beyond_prior"):
                    print(f"{time.strftime('%H:%M:%S')} {j['id']}: psi {r['psi']:.3g} beyond the prior", flush=True)
                    continue
                d = r["diagnosis"]
                print(
                    f"{time.strftime('%H:%M:%S')} {j['id']}: {d['missing_physics']}"
                    f" (p = {d['mismatch']['p_value']:.3g}, {r['wall_s']:.0f} s)",
                    flush=True,
                )
            except Exception as exc:  # a failed recording is reported and the rest go on
                print(f"{time.strftime('%H:%M:%S')} {j['id']}: FAILED {type(exc).__name__}: {exc}", flush=True)


def main(argv: list[str] | None = None) -> None:
    """Command line (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--n-clean", type=int, default=100)
    ap.add_argument("--n-default", type=int, default=2)
    ap.add_argument("--max-lines", type=int, default=200)
    ap.add_argument("--n-boot", type=int, default=400)
    ap.add_argument("--phases", default="1,2,3")
    ap.add_argument("--summary-only", action="store_true")
    ap.add_argument("--fit", choices=("search", "oracle"), default="search", help="baseline fit of the bulk")
    ap.add_argument("--only", nargs="*", help="run only these recording ids")
    a = ap.parse_args(argv)
    if a.n_clean < 14:
        raise SystemExit("--n-clean must be >= 14 (one threshold recording per case and noise level)")
    a.out.mkdir(parents=True, exist_ok=True)
    if not a.summary_only:
        phase1, rest, defaults = plan(a.n_clean, a.n_default)
        phases = {"1": phase1, "2": rest, "3": defaults}
        t0 = time.time()
        for p in a.phases.split(","):
            _run_all(
                [j for j in phases[p] if a.only is None or j["id"] in a.only],
                a.out,
                a.workers,
                a.max_lines,
                a.n_boot,
                a.fit,
            )
            print(f"phase {p} done at {time.time() - t0:.0f} s", flush=True)
    summarize(a.out)
    print((a.out / "summary.md").read_text())


if __name__ == "__main__":
    main()
