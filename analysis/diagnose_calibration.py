"""Calibration of a refit's Laplace interval at the truth's basin: one concealed recording, new noise draws.

For a concealed-effect job of ``analysis/diagnose_benchmark.py`` (its specimen, case, effect at its own threshold),
each draw simulates a new Eq. 8 noise record, fits the extended model (the plain model file plus the candidate) by
its MAP started at the truth (``diagnose.select.map_fit``) on the diagnosis lines, and standardises the tested
parameter, ``z = (psi_hat - psi) / sd``. Calibrated intervals give ``z ~ N(0, 1)``. Separates a miss of the
benchmark's own noise draw, or of a search that stopped in another basin, from a Laplace interval that is too narrow.

Run: ``python analysis/diagnose_calibration.py --thresholds DIR/thresholds --job conc_support_stiffness_3x_paper
--draws 24`` (``DIR`` a benchmark output with its threshold recordings).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import diagnose_benchmark as bench  # noqa: E402


def calibration(job_id: str, thresholds: Path, draws: int, max_lines: int = 200) -> np.ndarray:
    """Standardised errors ``z`` (draws,) of the tested parameter's MAP, started at the truth."""
    from bayespelvis.diagnose.screen import extended_model
    from bayespelvis.diagnose.select import map_fit
    from bayespelvis.frf.data import simulate
    from bayespelvis.workflows.diagnose import select_lines

    jobs = {j["id"]: j for j in bench.plan(14, 0)[1]}
    if job_id not in jobs or jobs[job_id]["kind"] != "concealed":
        raise SystemExit(f"--job {job_id!r} is not a concealed job of the benchmark")
    job = jobs[job_id]
    model = bench._model()
    _, theta = bench._specimen(job)
    ref = json.loads((thresholds / f"case{job['case']}_{job['noise']}.json").read_text())["families"][job["family"]]
    cand = bench._subcandidate(job["family"])
    factor = bench.NOISE[job["noise"]]
    own = bench.own_threshold(cand, theta, ref["z_crit"], job["level"], factor, max_lines)
    truth, th = bench._truth_of(cand, theta, own["psi"])
    ext = extended_model(model, cand)
    names = (*model.free_parameters(), *(n for n in ext.parameters.names if n not in model.parameters.names))
    start = ext.parameters.nominal.copy()
    start[ext.parameters.indices(truth.parameters.names)] = th
    k = names.index(cand.parameter)
    z = np.empty(draws)
    for d in range(draws):
        rec = simulate(truth, th, "modal", noise=True, rng=np.random.default_rng([7, d]), noise_factor=factor)
        post, res, full = map_fit(ext, select_lines(rec, max_lines, model.spec.lines.band), names, start, rec.noise_g)
        z[d] = (full[ext.parameters.index(cand.parameter)] - own["psi"]) / (res.sd[k] * post.scale[k])
    return z


def main(argv: list[str] | None = None) -> None:
    """Command line (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--thresholds", type=Path, required=True)
    ap.add_argument("--job", required=True)
    ap.add_argument("--draws", type=int, default=24)
    a = ap.parse_args(argv)
    z = calibration(a.job, a.thresholds, a.draws)
    print(f"{a.job}: {z.size} draws, mean z {z.mean():.2f}, SD {z.std(ddof=1):.2f}, |z| > 3: {np.sum(np.abs(z) > 3)}")


if __name__ == "__main__":
    main()
