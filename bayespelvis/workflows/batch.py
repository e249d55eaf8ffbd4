"""The whole study (cases x versions) in parallel with dask.distributed.

Each task draws the case's specimen (the physical parameters +-15 % about the
nominal, seed ``base_seed + case``) and simulates its data (the same seed:
every version sees the same data), samples one version's posterior from the
updating optimum (the fit knows only the model file), writes its netCDF and
report, and returns a summary row: convergence, coverage of the truth, the
posterior-predictive check, and Laplace and importance-sampling evidences.
When the first two versions of a case (by name) are done, they are compared by PSIS-LOO
(:mod:`bayespelvis.bayes.compare`). Runs on a ``LocalCluster`` (one
single-threaded process per worker) or on an existing scheduler.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bayespelvis.bayes.sampler import SamplerSettings
from bayespelvis.errors import ParameterError, first_line
from bayespelvis.io.files import write_text

__all__ = ["format_summary", "run_batch", "study_task"]


def study_task(
    case: int,
    version: str,
    out_dir: str,
    settings: dict[str, Any],
    base_seed: int = 1000,
    grid: str = "updating",
    model_path: str | None = None,
    report: bool = True,
    modal_draws: int = 1000,
) -> dict[str, Any]:
    """One (case, version) run on the case's specimen; returns its summary row (plain types, for the scheduler)."""
    import os

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from bayespelvis.bayes.workflow import run_study
    from bayespelvis.frf.data import simulate
    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.cases import get_case
    from bayespelvis.model.spec import load_model
    from bayespelvis.model.specimens import draw_specimen

    model = build_model(load_model(model_path))
    rng = np.random.default_rng(base_seed + case)
    truth = get_case(case).theta(model, draw_specimen(model, rng))
    data = simulate(model, truth, grid, noise=True, rng=rng, meta={"case": case, "specimen": base_seed + case})
    model.free_parameters(version)  # an unknown version fails here, before any work
    index = list(model.versions).index(version) if version in model.versions else 0
    s = SamplerSettings(**{**settings, "seed": base_seed + 10 * case + index})
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    nc = out / f"case{case}_{version}.nc"
    res = run_study(
        model,
        data,
        version,
        settings=s,
        checkpoint=out / f"case{case}_{version}.h5",
        netcdf=nc,
        truth=truth,
        modal_draws=modal_draws,
        meta={"case": case, "grid": grid},
    )
    row = _summary_row(res, model, truth, case, version, np.random.default_rng(base_seed + case))
    row["netcdf"] = str(nc)
    if report:
        _report(res, nc, out / f"report_case{case}_{version}", case)
    return row


def _summary_row(
    res: Any, model: Any, truth: NDArray[np.float64], case: int, version: str, rng: np.random.Generator
) -> dict[str, Any]:
    """Convergence, coverage, predictive check, evidences and modal spread of one run."""
    from bayespelvis.bayes.checks import coverage
    from bayespelvis.bayes.evidence import importance_log_evidence, laplace_log_evidence

    post = res.posterior
    flat = res.sampling.flat()
    names = res.sampling.names
    d = res.sampling.diagnostics
    row: dict[str, Any] = {
        "case": case,
        "version": version,
        "converged": bool(res.sampling.converged),
        "n_steps": int(res.sampling.n_steps),
        "tau_max": float(np.max(res.sampling.tau)),
        "max_rhat": float(d.max_rhat_between),
        "min_ess": float(min(d.min_ess_bulk, d.min_ess_tail)),
        "elapsed_s": float(res.sampling.history[-1].get("elapsed_s", np.nan)) if res.sampling.history else float("nan"),
    }
    assert post.prior is not None
    cov = coverage(flat, truth[model.parameters.indices(names)], names, post.prior.lower, post.prior.upper)
    row.update({"mahalanobis2": cov.mahalanobis2, "coverage_p": cov.p_value, "n_outside95": int(cov.outside95.sum())})
    row["z"] = dict(zip(names, cov.z.tolist(), strict=True))
    ppc = res.check
    assert ppc is not None  # simulated data carry their noise amplitude g
    row.update({"ppc_p": ppc.p_value, "ppc_chi2_per_dof": ppc.chi2_per_dof, "ppc_flagged": bool(ppc.flagged)})
    lap = laplace_log_evidence(post, res.map)
    imp = importance_log_evidence(post, flat[rng.choice(flat.shape[0], min(5000, flat.shape[0]), replace=False)], rng)
    row.update(
        {
            "log_z_laplace": lap.log_z,
            "log_z_importance": imp.log_z,
            "log_z_importance_err": imp.log_z_err,
            "importance_rel_ess": imp.diagnostic,
        }
    )
    if res.modal is not None:
        zr = res.modal.damping_ratio
        row["damping_rel_sd"] = (zr.std(axis=0, ddof=1) / zr.mean(axis=0)).tolist()
        row["damping_bias_rel"] = (zr.mean(axis=0) / res.modal.reference.damping_ratio - 1).tolist()
        row["frequency_bias_rel"] = (
            res.modal.frequency_hz.mean(axis=0) / res.modal.reference.frequency_hz - 1
        ).tolist()
    return row


def _report(res: Any, nc: Path, folder: Path, case: int) -> None:
    from bayespelvis.bayes.runs import load_run
    from bayespelvis.plots.report import write_report

    write_report(load_run(nc), folder, modal=res.modal, table4_percent=None, prior_check=res.prior_check)


def run_batch(
    cases: Sequence[int],
    versions: Sequence[str],
    out_dir: str | Path,
    settings: SamplerSettings | None = None,
    scheduler: str | None = None,
    n_workers: int = 2,
    base_seed: int = 1000,
    grid: str = "updating",
    model_path: str | None = None,
    report: bool = True,
    modal_draws: int = 1000,
) -> dict[str, Any]:
    """Run every (case, version) on dask and compare the versions; writes ``summary.json`` and ``summary.md``."""
    from dask.distributed import Client, LocalCluster, as_completed

    settings = SamplerSettings() if settings is None else settings
    sdict = asdict(replace(settings))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cluster = None
    if scheduler is None:
        # ":0": a free port for the scheduler's HTTP server (None still binds 8787 and warns when it is taken)
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=":0")
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=30)
        except (ValueError, OSError, TimeoutError) as exc:  # a malformed address, or no scheduler there
            raise ParameterError(f"--scheduler {scheduler!r}: cannot connect ({first_line(exc)})") from None
    rows: list[dict[str, Any]] = []
    failed: list[dict[str, Any]] = []
    try:
        futures = {
            client.submit(
                study_task,
                c,
                v,
                str(out),
                sdict,
                base_seed,
                grid,
                model_path,
                report,
                modal_draws,
                pure=False,
                key=f"case{c}-{v}",
            ): (c, v)
            for c in cases
            for v in versions
        }
        for fut in as_completed(list(futures)):
            try:
                rows.append(fut.result())
            except Exception as exc:  # one failed run must not take the others down
                c, v = futures[fut]
                failed.append({"case": c, "version": v, "error": first_line(exc)})
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    rows.sort(key=lambda r: (r["case"], r["version"]))
    comparisons = _compare(rows)
    summary = {
        "runs": rows,
        "comparisons": comparisons,
        "failed": sorted(failed, key=lambda r: (r["case"], r["version"])),
    }
    write_text(out / "summary.json", json.dumps(summary, indent=1))
    write_text(out / "summary.md", format_summary(summary) + "\n")
    return summary


def _compare(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    import xarray as xr

    from bayespelvis.bayes.compare import compare_versions

    out = []
    by_case: dict[int, dict[str, dict[str, Any]]] = {}
    for r in rows:
        by_case.setdefault(r["case"], {})[r["version"]] = r
    for case, runs in sorted(by_case.items()):
        if len(runs) < 2:
            continue
        a, b = (runs[v] for v in sorted(runs)[:2])  # the first two versions by name (the paper's A, then B)
        with (
            xr.open_datatree(a["netcdf"], engine="h5netcdf") as da,
            xr.open_datatree(b["netcdf"], engine="h5netcdf") as db,
        ):
            comp = compare_versions(da, db, a["log_z_laplace"], b["log_z_laplace"], a["ppc_flagged"], b["ppc_flagged"])
        out.append({"case": case, **asdict(comp), "sentence": comp.sentence()})
    return out


_RUN_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("case", "case", "d"),
    ("version", "version", "s"),
    ("converged", "converged", "yn"),
    ("steps", "n_steps", "d"),
    ("tau", "tau_max", ".0f"),
    ("max R-hat", "max_rhat", ".4f"),
    ("min ESS", "min_ess", ".0f"),
    ("mahal^2", "mahalanobis2", ".3g"),
    ("outside 95 %", "n_outside95", "d"),
    ("PPC p", "ppc_p", ".3f"),
    ("chi2/dof", "ppc_chi2_per_dof", ".3g"),
    ("log Z (Laplace)", "log_z_laplace", ".1f"),
    ("log Z (IS)", "log_z_importance", ".1f"),
)


def _cell(value: Any, fmt: str) -> str:
    if fmt == "yn":
        return "yes" if value else "NO"
    if value is None:
        return "-"
    return format(value, fmt)


def _table(header: Sequence[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return out + ["| " + " | ".join(r) + " |" for r in rows]


def format_summary(summary: dict[str, Any]) -> str:
    """Markdown tables of the runs and of the A/B comparisons."""
    runs = [[_cell(r[key], fmt) for _, key, fmt in _RUN_COLUMNS] for r in summary["runs"]]
    lines = _table([h for h, _, _ in _RUN_COLUMNS], runs)
    if summary["comparisons"]:
        comp = [
            [
                str(c["case"]),
                _cell(c["elpd_diff"], ".1f"),
                _cell(c["diff_se"], ".1f"),
                _cell(c["log_bayes_factor"], ".1f"),
                c["sentence"],
            ]
            for c in summary["comparisons"]
        ]
        lines += ["", *_table(["case", "elpd_loo B - A", "SE", "log BF B:A", "verdict"], comp)]
    for f in summary.get("failed", []):
        lines.append(f"\nFAILED: case {f['case']} version {f['version']}: {f['error']}")
    return "\n".join(lines)
