"""A concealed effect's threshold taken at the re-fitted baseline, and the tool at multiples of it.

The benchmark's threshold (``analysis/diagnose_benchmark.py``, :func:`own_threshold`) is the effect whose expected
score, with the baseline re-fitted to first order (the projection ``I - P``), reaches the family's ``z_crit``.
Where the model file's own parameters absorb much of the effect, the re-fitted baseline's score is smaller: the
power law of case 1 at "3 x" had ``z = 2.2`` in its recording, and the tool said ``none``. Here ``z(psi)`` is
the score of the noise-free recording with the effect at the baseline fitted to it (a local fit of Eq. 6 from the
specimen, within the priors), on the diagnosis lines; the threshold is ``z(psi) = z_crit`` (linear interpolation
on a geometric scan from the first-order design's ``psi``). Then the tool runs on the benchmark's recording
(its specimen and noise draw) with the effect at each ``--psi``.

Usage (a benchmark folder with its ``thresholds/`` and ``runs/``, e.g. from ``diagnose_benchmark.py --out DIR``)::

    python analysis/diagnose_refit_threshold.py --bench DIR --job conc_stiffness_frequency_law_3x_paper \
        --psi 0.0117 0.0167 0.02 0.04

Results: docs/diagnose.md (fourteenth session).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import analysis.diagnose_benchmark as bm


def refit_scores(cand: Any, theta: Any, factor: float, psis: np.ndarray, max_lines: int) -> list[tuple[float, float]]:
    """``(psi, z)``: the candidate's score at the baseline fitted to the noise-free recording with the effect."""
    from bayespelvis.diagnose.baseline import baseline_state
    from bayespelvis.diagnose.screen import screen
    from bayespelvis.frf.data import simulate
    from bayespelvis.update.cost import UpdateCost
    from bayespelvis.update.local import local_fit
    from bayespelvis.workflows.diagnose import select_lines

    model = bm._model()
    names = model.free_parameters()
    out = []
    for psi in map(float, psis):
        truth, th = bm._truth_of(cand, theta, psi)
        eff = simulate(truth, th, "modal")
        g = factor * float(np.abs(eff.H).max())  # Eq. 8's amplitude of the recording with the effect
        lines = select_lines(eff, max_lines, model.spec.lines.band)
        cost = UpdateCost(model, lines, names, fixed=theta, weights=(1.0, 1.0), within_prior=True)
        fit = local_fit(cost, cost.clip(cost.x_of(theta)))
        base = baseline_state(model, lines, fit.theta, names, g)
        base = type(base)(**{**base.__dict__, "residual": base.project_out(base.residual)})
        out.append((psi, float(screen(base, [cand]).z[0])))
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bench", required=True, help="benchmark folder (thresholds/, runs/)")
    p.add_argument("--job", required=True, help="id of a concealed job of that benchmark")
    p.add_argument("--psi", type=float, nargs="*", default=[], help="effects to run the tool at")
    p.add_argument("--max-lines", type=int, default=200)
    p.add_argument("--bootstrap", type=int, default=400)
    a = p.parse_args(argv)
    bench = Path(a.bench)
    keys = ("id", "kind", "family", "level", "case", "noise", "index")
    job = {k: v for k, v in json.loads((bench / "runs" / f"{a.job}.json").read_text()).items() if k in keys}
    thr = json.loads(bm._thresholds_path(bench, job["case"], job["noise"]).read_text())["families"][job["family"]]
    cand = bm._subcandidate(job["family"])
    _, theta = bm._specimen(job)
    factor = bm.NOISE[job["noise"]]
    first = bm.own_threshold(cand, theta, thr["z_crit"], job["level"], factor, a.max_lines)
    scores = refit_scores(cand, theta, factor, first["psi"] * np.geomspace(0.25, 4.0, 13), a.max_lines)
    print(f"z_crit {thr['z_crit']:.3f}; first-order design at {job['level']:g} x: psi {first['psi']:.5g}")
    for psi, z in scores:
        print(f"  psi {psi:.5g}: score at the re-fitted baseline z = {z:.3f}")
    ps, zs = np.array(scores).T
    k = int(np.argmax(zs >= thr["z_crit"])) if np.any(zs >= thr["z_crit"]) else -1
    if k > 0:
        psi_thr = float(np.interp(thr["z_crit"], zs[k - 1 : k + 1], ps[k - 1 : k + 1]))
        print(f"threshold at the re-fitted baseline: psi {psi_thr:.5g} (first order: {first['threshold']:.5g})")
    for psi in a.psi:
        bm.own_threshold = lambda *_args, psi=psi: {"psi": psi, "threshold": np.nan, "threshold_linear": np.nan,
                                                    "g_plain": np.nan}  # fmt: skip
        t0 = time.time()
        rec = bm.run_job(dict(job, id=f"refit_psi_{psi:g}_{job['id']}"), str(bench), a.max_lines, a.bootstrap)
        d = rec["diagnosis"]
        named = next((c for c in d["candidates"] if c["name"] == d["missing_physics"]), None)
        est = {} if named is None else {n: f"{v['mean']:.4g} +- {v['sd']:.2g}" for n, v in named["parameters"].items()}
        print(
            f"psi {psi:g} (truth {rec['truth_added']}): {d['missing_physics']}, p {d['mismatch']['p_value']:.3g},"
            f" {est}, chi2/dof {d['improvement']['chi2_per_dof_before']:.4f} ->"
            f" {d['improvement']['chi2_per_dof_after']:.4f}, {time.time() - t0:.0f} s"
        )


if __name__ == "__main__":
    main()
