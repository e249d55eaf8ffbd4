"""``bayespelvis report``: figures, tables and an index page for a sampling run (run.nc).

The report draws the model on the 0.05 Hz lines over the data, so it needs the
run's model: ``--model FILE`` or, by default, the model file the run records
(``model_path``), else the embedded default when the run is of that model. For
a run on a user's recording whose file is still where the run says, the
recording's own lines are drawn too. ``--truth FILE.truth.json`` (written by
``simulate --record-truth``) locates the truth in the posterior of a run on a
recording that does not carry it.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from bayespelvis.bayes.runs import RunData, load_run
from bayespelvis.cli.common import add_model_option
from bayespelvis.errors import BayespelvisError, ModelError, ParameterError, first_line
from bayespelvis.io.files import check_report_folder
from bayespelvis.model.assembly import PelvisModel, build_model
from bayespelvis.model.spec import load_model

__all__ = ["add_parser", "run", "run_model", "truth_from_file"]

_log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    p = sub.add_parser(
        "report",
        help="report of a sampling run (tables, corner, trace, rank, PPC, model on the fine grid, modes)",
        description=__doc__,
    )
    p.add_argument("run_file", metavar="run.nc", help="netCDF written by bayespelvis sample")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--outputs",
        help="comma-separated outputs for the predictive figures (default: drive, or the run's first output "
        "when it has no 'drive')",
    )
    p.add_argument(
        "--truth",
        metavar="FILE.truth.json",
        help="the true parameters of the data (simulate --record-truth) when the run does not carry them",
    )
    add_model_option(p)
    p.set_defaults(run=run)


def run_model(run_data: RunData, path: str | None) -> PelvisModel | None:
    """The run's model: ``--model`` (checked to be the run's), else the recorded file, else None (said why).

    Raises
    ------
    ParameterError
        If ``--model`` is another model than the run's, or lacks its parameters.
    """
    name = run_data.attrs.get("model")
    if path is not None:
        model = build_model(load_model(path))
        if name is not None and model.spec.name != name:
            raise ParameterError(f"--model {path!r} is model {model.spec.name!r}; the run is of model {name!r}")
    else:
        recorded = run_data.attrs.get("model_path")
        try:
            model = build_model(load_model(recorded if recorded and Path(str(recorded)).is_file() else None))
        except ModelError as exc:
            _log.info(f"the run's model file cannot be read ({first_line(exc)}); give it with --model")
            return None
        if name is not None and model.spec.name != name:
            where = (
                f"{recorded!r} now holds model {model.spec.name!r}"
                if recorded and Path(str(recorded)).is_file()
                else f"{recorded!r} is not at hand"
            )
            _log.info(
                f"the run is of model {name!r}, its model file {where}: the fine-grid figure is left out (give --model)"
            )
            return None
    missing = [n for n in run_data.names if n not in model.parameters.names]
    if missing:
        raise ParameterError(f"model {model.spec.name!r} has no parameters {missing} of the run")
    return model


def truth_from_file(path: str, run_data: RunData) -> np.ndarray:
    """The run's free parameters from a ``simulate --record-truth`` file (``{"truth": {name: value}}``).

    Raises
    ------
    ParameterError
        If the file is missing, not such JSON, or lacks a parameter of the run.
    """
    p = Path(path)
    if not p.is_file():
        raise ParameterError(f"--truth {path!r} does not exist")
    try:
        values: Any = json.loads(p.read_text(encoding="utf-8"))["truth"]
        truth = np.array([float(values[n]) for n in run_data.names])
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ParameterError(
            f"--truth {path!r} is not a truth file with every parameter of the run ({first_line(exc)})"
        ) from None
    if not np.all(np.isfinite(truth)):
        raise ParameterError(f"--truth {path!r}: values must be finite")
    return truth


def _recording(run_data: RunData, model: PelvisModel) -> tuple[np.ndarray, np.ndarray, list[str]] | None:
    """The recording's own lines when the run names its file and it still reads as the model's recording."""
    from bayespelvis.cli.recording import check_recording
    from bayespelvis.io.uff import read_uff

    source = run_data.meta.get("data")
    if not isinstance(source, str) or not Path(source).is_file():
        return None
    try:
        rec = check_recording(model, read_uff(source), source).data
    except BayespelvisError as exc:
        _log.info(f"the run's recording is left out of the fine-grid figure: {first_line(exc)}")
        return None
    return rec.frequency_hz, rec.H, list(rec.labels)


def run(args: argparse.Namespace) -> int:
    from bayespelvis.bayes.fine_grid import fine_grid_bands
    from bayespelvis.plots.report import write_report

    out = check_report_folder(args.out, "--out")
    data = load_run(args.run_file)
    if args.outputs is None:  # the pelvis's drive point; another model's first output
        args.outputs = "drive" if "drive" in data.outputs else data.outputs[0]
    outputs = [o.strip() for o in args.outputs.split(",") if o.strip()]
    missing = [o for o in outputs if o not in data.outputs]
    if not outputs or missing:
        raise ParameterError(f"--outputs {args.outputs!r}: not outputs of the run ({', '.join(data.outputs[:3])} ...)")
    if args.truth is not None:
        data = replace(data, meta={**data.meta, "truth": truth_from_file(args.truth, data).tolist()})
    model = run_model(data, args.model)
    fine = recording = None
    if model is not None:
        fine = fine_grid_bands(model, data, outputs)
        recording = _recording(data, model)
    table4 = None
    case = data.meta.get("case")
    if isinstance(case, int):
        from bayespelvis.model.paper import table4_percent

        table4 = np.asarray(table4_percent()[:, case - 1])
    created = not out.exists()
    try:
        index = write_report(
            data, out, modal=data.modal, outputs=outputs, table4_percent=table4, fine_grid=fine, recording=recording
        )
    except BaseException:
        if created:  # a folder this run made holds only what it wrote: a failed report leaves none behind
            shutil.rmtree(out, ignore_errors=True)
        raise
    print(f"report: {index}")
    return 0
