"""The beam family on the measured free-free beam (pyuff): layout, Euler-Bernoulli fit, diagnose.

Run: ``OMP_NUM_THREADS=1 .venv/bin/python analysis/beam_realdata.py [--out DIR] [--n-boot N]`` (about 3-6 min on one
core). Steps, each printed and written to ``beam_realdata.json``:

1. import the ASCII FRFs to UFF 58 as measured (``analysis/beam_import.py``) and read the file back (by
   reciprocity: responses at the hammer's points);
2. identify the modes (PolyMAX, accelerance, 5-1000 Hz, the defaults of ``analysis/identify_realdata.py``);
3. layout: the hammer's points from the identified residues (the ratios ``r_1j / r_11`` are the mode-shape
   ratios ``phi_n(x_j) / phi_n(x_1)`` of a free-free beam), and the accelerometer from their signs and sizes
   across the modes (:func:`sensor_from_residues`: at the far end, not at the first hammer point), which
   ``models/beam-freefree.toml`` takes;
4. fit ``models/beam-freefree.toml`` (version EB: ``EI``, ``rho_A``, ``eta``; noise of one amplitude in the
   accelerances, the file's ``noise_kind``) to the receptances on 20-1000 Hz (all 981 lines), then the file with
   the accelerometer's mass, with rotary inertia, and with both (:data:`ADDED`); for each: the first 6 natural
   frequencies against the identified ones (the issue's check: within 0.2 %), chi^2/dof, and the Laplace
   log-evidence with the file's ``g`` and with ``g`` unknown (Jeffreys): the Bayes factors of the added physics;
5. modal damping (``models/beam-freefree-modal.toml``: the supported physics of step 4 with a damping ratio per
   bending mode instead of one loss factor), started from the loss-factor optimum of step 4 with every ratio at
   ``eta / 2`` (the nested model's point: a loss factor gives each mode ``zeta = eta / 2``) and fitted locally
   (:func:`modal_damping_step`); its ratios against the identified ones, and its Bayes factor over step 4's;
6. ``diagnose`` the recording against the plain model: what it says the Euler-Bernoulli beam leaves out.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg as sl
from beam_import import txt_beam_to_uff

from bayespelvis.bayes.evidence import laplace_log_evidence
from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import Posterior, find_map
from bayespelvis.frf.data import FRFData
from bayespelvis.identify import polymax
from bayespelvis.io.uff import read_uff
from bayespelvis.model.assembly import PelvisModel, build_model
from bayespelvis.model.spec import ModelSpec, extended, load_model, merge_raw
from bayespelvis.update.cost import UpdateCost
from bayespelvis.update.local import local_fit
from bayespelvis.update.search import fit
from bayespelvis.workflows.diagnose import DiagnoseSettings, Diagnosis, diagnose

MODEL = Path(__file__).parents[1] / "models" / "beam-freefree.toml"
MODAL_MODEL = Path(__file__).parents[1] / "models" / "beam-freefree-modal.toml"
PEER_HZ = [51.52, 142.18, 278.66, 460.40, 687.17, 958.53]  # sdypy-EMA LSCF (tests/data/realdata/README.md)
#: Roots of ``cosh b cos b = 1``: free-free modes 1-8 (``beta_n L``).
FREE_FREE_BL = np.array([4.730040745, 7.853204624, 10.99560784, 14.13716549, 17.27875966, 20.42035225, 23.56194490,
                         26.70353756])  # fmt: skip
BAND_HZ = (20.0, 1000.0)


def free_free_shape(n: int, x: np.ndarray) -> np.ndarray:
    """Euler-Bernoulli free-free mode ``n`` (0-based) at ``x / L``, normalised to ``int phi^2 = L`` (phi(0) = 2)."""
    b = FREE_FREE_BL[n]
    s = (np.cosh(b) - np.cos(b)) / (np.sinh(b) - np.sin(b))
    return np.cosh(b * x) + np.cos(b * x) - s * (np.sinh(b * x) + np.sin(b * x))


def identified_bending_modes(data: FRFData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frequencies (Hz), damping ratios and residues (3, 6) of the 6 identified modes nearest the peer's."""
    r = polymax(data, band=(5.0, 1000.0), order_max=60)
    idx = [int(np.argmin(np.abs(r.frequency_hz - p))) for p in PEER_HZ]
    return r.frequency_hz[idx], r.damping_ratio[idx], r.shapes[:, idx]


def layout_from_residues(residues: np.ndarray, n_grid: int = 2001) -> dict[str, float]:
    """Positions (fractions of L) of the drive point x_1 and of x_2, x_3 that fit the residue ratios best.

    ``residues[j, n]`` of FRF ``j`` (hammer at ``x_j``, accelerometer at ``x_1``) and mode ``n``; the cost weighs
    each mode by its drive-point residue.
    """
    r = residues.imag
    xs = np.linspace(0.0, 0.5, n_grid)  # a free-free beam is symmetric: the half [0, L/2] says it all
    shapes = np.array([free_free_shape(n, xs) for n in range(r.shape[1])])
    best: tuple[float, float, list[float]] = (np.inf, 0.0, [])
    for i, x1 in enumerate(xs):
        if np.any(np.abs(shapes[:, i]) < 1e-3):
            continue
        pred = shapes / shapes[:, i][:, None]
        cost, found = 0.0, []
        for j in range(1, r.shape[0]):
            e = (((pred - (r[j] / r[0])[:, None]) * r[0][:, None]) ** 2).sum(axis=0)
            k = int(np.argmin(e))
            cost += float(e[k])
            found.append(float(xs[k]))
        if cost < best[0]:
            best = (cost, float(x1), found)
    return {"x1": best[1], **{f"x{j + 2}": x for j, x in enumerate(best[2])}}


def sensor_from_residues(residues: np.ndarray, frequency_hz: np.ndarray, x: list[float], n_grid: int = 2001) -> dict:
    """Where the accelerometer is (fraction of L), from the residues' signs and sizes across the modes.

    The accelerance residue of mode ``n`` in the FRF hammer ``x_j`` -> accelerometer ``x_s`` of a free-free
    beam (modal masses equal) is ``c omega_n phi_n(x_j) phi_n(x_s)``: a least-squares fit of ``c`` and ``x_s``
    over ``[0, L]``. A drive-point FRF (``x_s = x_1``) has residues of one sign in every mode.

    Returns
    -------
    dict
        ``x_sensor``, the fit's relative residual, and that of the drive-point hypothesis ``x_s = x_1``.
    """
    r = residues.imag  # (n_frf, n_mode)
    xs = np.linspace(0.0, 1.0, n_grid)
    phi_j = np.array([free_free_shape(n, np.asarray(x)) for n in range(r.shape[1])]).T  # (n_frf, n_mode)
    omega = 2 * np.pi * np.asarray(frequency_hz)

    def misfit(x_s: float) -> float:
        pred = omega * np.array([free_free_shape(n, np.array(x_s)) for n in range(r.shape[1])]) * phi_j
        c = np.sum(pred * r) / np.sum(pred * pred)
        return float(np.sum((r - c * pred) ** 2) / np.sum(r**2))

    costs = np.array([misfit(v) for v in xs])
    k = int(np.argmin(costs))
    return {"x_sensor": float(xs[k]), "relative_misfit": float(costs[k]), "drive_point_misfit": misfit(x[0])}


def natural_frequencies(model: PelvisModel, theta: np.ndarray) -> np.ndarray:
    """The first 6 bending frequencies (Hz): undamped, above the suspension's rigid-body modes."""
    lam = sl.eigh(model.matrix("K", theta), model.matrix("M", theta), eigvals_only=True)
    f = np.sqrt(np.abs(lam)) / (2 * np.pi)
    return f[f > 10.0][:6]


def _table(label: str, model_hz: np.ndarray, ident_hz: np.ndarray) -> list[dict[str, float]]:
    print(f"\n{label}\n{'mode':>4} {'model (Hz)':>11} {'identified':>11} {'error (%)':>10}")
    rows = []
    for k, (a, b) in enumerate(zip(model_hz, ident_hz, strict=True)):
        err = 100 * (a / b - 1)
        print(f"{k + 1:>4} {a:11.3f} {b:11.3f} {err:+10.4f}")
        rows.append({"mode": k + 1, "model_hz": float(a), "identified_hz": float(b), "error_pct": float(err)})
    return rows


#: Physics the plain Euler-Bernoulli file leaves out, as model-file fragments (priors: an accelerometer of up to
#: 1 % of the beam's 20 kg per metre; a rotary inertia per length up to rho_A (r / L)^2 with r / L = 0.012).
ADDED = {
    "sensor_mass": {
        "parameters": {"m_acc": {"value": 0.02, "unit": "kg", "prior": {"distribution": "uniform", "lower": 0.0,
                                                                         "upper": 0.2}}},
        "terms": [{"law": "point_mass", "parameter": "m_acc", "points": "measurement"}],
    },
    "rotary_inertia": {
        "geometry": {"rotary_inertia": "rho_I"},  # merged into the file's [geometry] (candidate_models)
        "parameters": {"rho_I": {"value": 3e-4, "unit": "kg m", "prior": {"distribution": "uniform", "lower": 0.0,
                                                                          "upper": 3e-3}}},
    },
}  # fmt: skip


def candidate_models(spec: ModelSpec) -> dict[str, PelvisModel]:
    """The file's model and the file with each added physics and with both (:data:`ADDED`)."""
    added = {k: dict(v) for k, v in ADDED.items()}
    for v in added.values():  # a fragment's [geometry] replaces the file's: give it the whole table
        if "geometry" in v:
            v["geometry"] = {**spec.raw["geometry"], **v["geometry"]}
    both = merge_raw(added["sensor_mass"], added["rotary_inertia"])
    fragments = {"Euler-Bernoulli": None, **{f"+ {k}": v for k, v in added.items()}, "+ both": both}
    return {k: build_model(spec if f is None else extended(spec, f, name=k)) for k, f in fragments.items()}


def evidence_row(model: PelvisModel, rec: FRFData, theta: np.ndarray, f_id: np.ndarray, label: str) -> dict[str, Any]:
    """MAP from a fitted vector, its Laplace log-evidence (g known and g unknown), chi^2/dof, the frequencies."""
    free = model.free_parameters(model.spec.default_version)
    post = Posterior(FRFLikelihood(model, rec, free, fixed=theta))
    m = find_map(post, theta[model.parameters.indices(free)])
    ev = laplace_log_evidence(post, m)
    w = post.likelihood.whitened_residuals(m.theta)
    # g unknown (Jeffreys, marginalised): the noise absorbs the misfit, the conservative evidence
    post_j = Posterior(FRFLikelihood(model, rec, free, fixed=theta, noise="jeffreys"))
    ev_j = laplace_log_evidence(post_j, find_map(post_j, m.theta))
    return {
        "theta": dict(zip(free, m.theta.tolist(), strict=True)),
        "sd": dict(zip(free, (np.sqrt(np.diag(m.covariance)) * post.scale).tolist(), strict=True)),
        "log_evidence": ev.log_z,
        "log_evidence_jeffreys": ev_j.log_z,
        "at_bound": ev.diagnostic,
        "chi2_per_dof": float(w @ w / (w.size - len(free))),
        "frequencies": _table(label, natural_frequencies(model, post.likelihood.full(m.theta)), f_id),
    }


def evidence_table(models: dict[str, PelvisModel], rec: FRFData, f_id: np.ndarray) -> dict[str, Any]:
    """Fit each model (4 starts), its Laplace log-evidence under the file's noise model, its frequencies."""
    out: dict[str, Any] = {}
    for label, model in models.items():
        t0 = time.perf_counter()
        res = fit(model, rec, n_starts=4, weights=(1.0, 1.0), rng=np.random.default_rng(0))
        out[label] = evidence_row(model, rec, res.theta, f_id, label) | {"seconds": time.perf_counter() - t0}
    base, base_j = (out["Euler-Bernoulli"][k] for k in ("log_evidence", "log_evidence_jeffreys"))
    print(f"\n{'model':>20} {'log B vs EB':>14} {'(g unknown)':>12} {'chi2/dof':>10} {'max |err| %':>11}")
    for label, row in out.items():
        row["log_bayes_factor"] = row["log_evidence"] - base
        row["log_bayes_factor_jeffreys"] = row["log_evidence_jeffreys"] - base_j
        worst = max(abs(r["error_pct"]) for r in row["frequencies"])
        print(
            f"{label:>20} {row['log_bayes_factor']:14.4g} {row['log_bayes_factor_jeffreys']:12.1f} "
            f"{row['chi2_per_dof']:10.1f} {worst:11.3f}"
        )
    return out


def modal_damping_step(rec: FRFData, supported: dict[str, Any], f_id: np.ndarray) -> dict[str, Any]:
    """Step 5: the modal-damping file from the loss-factor optimum ``supported`` (a row of :func:`evidence_table`).

    The start is the nested model's point: the loss-factor model's parameters, every ratio ``eta / 2``; a local fit
    frees everything. (A global search from the file's nominal values lands in other basins: the 1 Hz lines sit
    20-200 half-power bandwidths from the peaks, docs/beam.md.)
    """
    t0 = time.perf_counter()
    model = build_model(load_model(MODAL_MODEL))
    start = model.parameters.nominal.copy()
    for name, value in supported["theta"].items():
        if name in model.parameters.names and name != "eta":
            start[model.parameters.index(name)] = value
    assert model.modal_damping is not None
    start[model.parameters.indices(model.modal_damping.parameters)] = supported["theta"]["eta"] / 2
    cost = UpdateCost(model, rec, model.free_parameters(), weights=(1.0, 1.0), fixed=start)
    theta = cost.theta(local_fit(cost, cost.x_of(start), max_nfev=1000).x)
    row = evidence_row(model, rec, theta, f_id, "modal damping")
    row["seconds"] = time.perf_counter() - t0
    row["log_bayes_factor_over_loss_factor"] = row["log_evidence"] - supported["log_evidence"]
    row["log_bayes_factor_over_loss_factor_jeffreys"] = (
        row["log_evidence_jeffreys"] - supported["log_evidence_jeffreys"]
    )
    print(
        f"modal damping: log B over the loss factor {row['log_bayes_factor_over_loss_factor']:.4g} "
        f"(g unknown {row['log_bayes_factor_over_loss_factor_jeffreys']:.1f}), chi2/dof {row['chi2_per_dof']:.1f}"
    )
    return row


def diagnose_step(model: PelvisModel, rec: FRFData, n_boot: int, report: dict[str, Any]) -> Diagnosis:
    """``diagnose`` of the plain model (``identify`` off), printed and put in ``report["diagnose"]``."""
    t0 = time.perf_counter()
    d = diagnose(model, rec, DiagnoseSettings(n_boot=n_boot, identify=False), progress=print)
    report["diagnose"] = d.to_json()
    report["diagnose"]["seconds"] = time.perf_counter() - t0
    report["diagnose"]["final_parameters"] = dict(
        zip(d.final.model.parameters.names, d.final.theta.tolist(), strict=True)
    )
    print("\nverdict:", d.verdict, "found:", d.found, f"({report['diagnose']['seconds']:.0f} s)")
    for c in report["diagnose"]["candidates"]:
        print(f"  {c['name']:>24}: score p = {c['score_p_value']:.3g}, log B = {c['log_bayes_factor']}, {c['where']}")
    print("chi2/dof:", report["diagnose"]["improvement"])
    return d


def run(out: Path, n_boot: int) -> dict[str, Any]:
    """Steps 1-5 of the module docstring; returns the JSON report."""
    report: dict[str, Any] = {}
    uff = txt_beam_to_uff(out / "beam_freefree.uff", BAND_HZ)
    data = read_uff(uff)
    report["noise_g"] = data.noise_g
    f_id, z_id, res = identified_bending_modes(data)
    report["identified"] = {"frequency_hz": f_id.tolist(), "damping_ratio": z_id.tolist()}
    report["layout"] = layout_from_residues(res)
    report["sensor"] = sensor_from_residues(res, f_id, list(report["layout"].values()))
    print("identified (Hz):", np.round(f_id, 3).tolist(), "\nlayout (x / L):", report["layout"], report["sensor"])
    spec = load_model(MODEL)
    rec = data.as_kind("receptance").band(*BAND_HZ)
    models = candidate_models(spec)
    report["models"] = evidence_table(models, rec, f_id)
    report["modal_damping"] = modal_damping_step(rec, report["models"]["+ both"], f_id)
    report["modal_damping"]["identified_damping_ratio"] = z_id.tolist()
    model = models["Euler-Bernoulli"]
    d = diagnose_step(model, rec, n_boot, report)
    report["after"] = _table(f"after diagnose ({d.verdict})", natural_frequencies(d.final.model, d.final.theta), f_id)
    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/analysis/beam")
    parser.add_argument("--n-boot", type=int, default=200)
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = run(out, args.n_boot)
    (out / "beam_realdata.json").write_text(json.dumps(report, indent=1, default=float))


if __name__ == "__main__":
    main()
