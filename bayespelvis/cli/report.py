"""``bayespelvis report``: figures, diagnostics table and an index page for a sampling run (run.nc)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bayespelvis.bayes.runs import load_run
from bayespelvis.errors import ParameterError

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    p = sub.add_parser(
        "report", help="report of a sampling run (corner, trace, rank, PPC, modal posteriors)", description=__doc__
    )
    p.add_argument("run_file", metavar="run.nc", help="netCDF written by bayespelvis sample")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--outputs", default="drive", help="comma-separated outputs for the predictive check (default drive)"
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from bayespelvis.plots.report import write_report

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {args.out!r} exists and is not a folder")
    data = load_run(args.run_file)
    outputs = [o.strip() for o in args.outputs.split(",") if o.strip()]
    table4 = None
    case = data.meta.get("case")
    if isinstance(case, int):
        from bayespelvis.model.paper import table4_percent

        table4 = np.asarray(table4_percent()[:, case - 1])
    index = write_report(data, out, modal=data.modal, outputs=outputs, table4_percent=table4)
    print(f"report: {index}")
    return 0
