"""``bayespelvis study``: every case x version posterior in parallel (dask.distributed), reports and a summary."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from bayespelvis.bayes.sampler import SamplerSettings
from bayespelvis.cli.common import check_count, check_sampler_counts
from bayespelvis.errors import ParameterError
from bayespelvis.io.files import check_report_folder, output_folder, write_text
from bayespelvis.model.assembly import build_model
from bayespelvis.model.spec import load_model

__all__ = ["add_parser", "parse_cases", "run"]


def parse_cases(text: str) -> list[int]:
    """``"1-7"``, ``"1,3,5"`` or ``"2"`` -> case numbers (each in 1..7)."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        a, sep, b = part.partition("-")
        try:
            lo, hi = (int(a), int(b)) if sep else (int(a), int(a))
        except ValueError:
            raise ParameterError(f"--cases {text!r}: expected e.g. 1-7 or 1,3,5") from None
        if not 1 <= lo <= hi <= 7:
            raise ParameterError(f"--cases {text!r}: cases run from 1 to 7")
        if set(range(lo, hi + 1)) & set(out):
            raise ParameterError(
                f"--cases {text!r}: case {sorted(set(range(lo, hi + 1)) & set(out))[0]} is given twice"
            )
        out += list(range(lo, hi + 1))
    return sorted(out)


def _check_cases_fit(cases: list[int], model: Any) -> None:
    """Each case's ``f_k, f_c`` (Table 2) must be parameters of the model: a study runs the paper's cases."""
    from bayespelvis.model.cases import get_case

    for c in cases:
        missing = sorted(set(get_case(c).settings) - set(model.parameters.names))
        if missing:
            raise ParameterError(
                f"--cases: case {c} sets {missing}, which model {model.spec.name!r} does not have (a study runs "
                "the paper's cases; for this model use sample or diagnose on a recording)"
            )


#: The file in a study's folder that holds the options its runs depend on (checked when the study is run again).
STUDY_OPTIONS = "study-options.json"
_RUN_OPTIONS = ("seed", "grid", "walkers", "ensembles")  # not --max-steps: a study may be extended


def _check_study_folder(args: argparse.Namespace, model: Any) -> None:
    """A study run again into its folder must have the options its checkpoints were made with (else refused)."""
    here = {f"--{k.replace('_', '-')}": getattr(args, k) for k in _RUN_OPTIONS}
    here["--model"] = model.spec.name
    check_report_folder(args.out, "--out")
    path = Path(args.out) / STUDY_OPTIONS
    if path.is_file() and any(Path(args.out).glob("case*_*.h5")):  # only runs made with them hold it to them
        try:
            there = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ParameterError(f"--out {args.out!r}: {STUDY_OPTIONS} cannot be read ({exc})") from None
        if not isinstance(there, dict):
            raise ParameterError(f"--out {args.out!r}: {STUDY_OPTIONS} holds {type(there).__name__}, not the options")
        diff = [f"{k} {there.get(k)!r} there, {v!r} here" for k, v in here.items() if there.get(k) != v]
        if diff:
            raise ParameterError(
                f"--out {args.out!r} holds a study with other options ({'; '.join(diff)}): use another --out, or "
                "the same options to resume it"
            )
    output_folder(args.out)
    write_text(path, json.dumps(here, indent=1) + "\n")


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    p = sub.add_parser(
        "study", help="all cases x versions in parallel (dask), with reports and a summary", description=__doc__
    )
    p.add_argument("--cases", default="1-7", help="cases, e.g. 1-7 or 1,3 (default 1-7)")
    p.add_argument("--versions", default="A,B", help="versions, e.g. A,B (default)")
    p.add_argument("--out", default="study", help="output folder")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing dask scheduler (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=2, help="LocalCluster workers (default 2)")
    p.add_argument("--walkers", type=int, default=64)
    p.add_argument("--ensembles", type=int, default=2)
    p.add_argument("--max-steps", type=int, default=20000)
    p.add_argument("--grid", choices=["updating", "screening", "modal"], default="updating")
    p.add_argument("--seed", type=int, default=1000, help="specimen and data seed of case c: seed + c")
    p.add_argument("--no-report", action="store_true")
    p.add_argument(
        "--modal-draws", type=int, default=1000, help="posterior draws through the fixed-point solver per run"
    )
    p.add_argument("--model", metavar="FILE", help="model file (default: the embedded one)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from bayespelvis.workflows.batch import format_summary, run_batch

    cases = parse_cases(args.cases)
    versions = [v.strip() for v in args.versions.split(",") if v.strip()]
    model = build_model(load_model(args.model))
    bad = [v for v in versions if v not in model.versions]
    if len(set(versions)) != len(versions):
        raise ParameterError(f"--versions {args.versions!r}: a version is given twice")
    if bad or not versions:
        raise ParameterError(
            f"--versions {args.versions!r}: each must be a version of the model file {list(model.versions)}"
        )
    _check_cases_fit(cases, model)
    check_count(args.workers, "--workers")
    if args.seed < 0:
        raise ParameterError(f"--seed {args.seed}: must be >= 0 (case c draws its specimen and noise with seed + c)")
    if args.max_steps < 10:
        raise ParameterError(
            f"--max-steps {args.max_steps}: must be >= 10 (the sampler checks convergence every 10+ steps)"
        )
    counts = argparse.Namespace(**{**vars(args), "chunk": max(10, min(500, args.max_steps))})
    check_sampler_counts(counts, len(model.parameters.names))
    _check_study_folder(args, model)
    settings = SamplerSettings(
        n_walkers=args.walkers,
        n_ensembles=args.ensembles,
        max_steps=args.max_steps,
        min_steps=min(1000, args.max_steps),
        chunk=min(500, args.max_steps),
    )
    summary = run_batch(
        cases,
        versions,
        args.out,
        settings=settings,
        scheduler=args.scheduler,
        n_workers=args.workers,
        base_seed=args.seed,
        grid=args.grid,
        model_path=args.model,
        report=not args.no_report,
        modal_draws=args.modal_draws,
    )
    print(format_summary(summary))
    print(f"\nsummary: {args.out}/summary.md, runs and reports in {args.out}/")
    if summary["failed"]:
        print(
            f"{len(summary['failed'])} run(s) failed (listed above); the same command resumes them from checkpoints",
            file=sys.stderr,
        )
        return 1
    return 0
