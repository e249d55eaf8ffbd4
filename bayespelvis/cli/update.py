"""``bayespelvis update``: fit the model's free parameters to FRFs (Eq. 6; the paper's versions A and B).

``bayespelvis update data.uff --version B --out fit.json`` updates the model on
measured (or simulated) receptances; ``bayespelvis update --case 7 --specimen 3``
runs the synthetic study: a specimen (the physical parameters drawn +-15 %
about the nominal) with the case's factors is simulated on the 56-line grid
with Eq. 8 noise (``--seed``), updated from the model file alone, and compared
with the truth. ``--version`` names a version of the model file; ``--free`` and
``--fix`` choose the free parameters by hand.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from bayespelvis.cli.common import (
    add_model_option,
    add_specimen_options,
    add_version_options,
    case_for_model,
    check_count,
    exact_mode_records,
    free_from_args,
    mode_records,
    model_from_args,
    output_path,
    parse_case,
    print_json,
    truth_from_args,
)
from bayespelvis.cli.recording import check_recording, choose_lines
from bayespelvis.errors import DataError, ModelError, ParameterError, first_line
from bayespelvis.frf.data import FRFData, simulate
from bayespelvis.io.files import write_text
from bayespelvis.io.uff import read_uff
from bayespelvis.modal.fixed_point import fixed_point_modes
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.spec import LineRule
from bayespelvis.update.evaluation import compare_to_truth
from bayespelvis.update.paper import PAPER_MAX_TRIALS, paper_procedure
from bayespelvis.update.result import UpdateResult
from bayespelvis.update.search import global_search

__all__ = ["add_parser", "result_record", "run"]

_log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    p = sub.add_parser("update", help="fit the physical parameters to FRFs (Eq. 6)", description=__doc__)
    p.add_argument("data", nargs="?", help="UFF file of the 28 receptances (or use --case)")
    p.add_argument("--case", type=parse_case, help="synthetic study: simulate this case of Table 2 (1-7)")
    add_version_options(p)
    add_specimen_options(p)
    p.add_argument(
        "--method", choices=("global", "paper"), default="global", help="global search (default) or the paper's"
    )
    p.add_argument("--starts", type=int, default=4, help="Latin-hypercube starts after the equation-error start")
    p.add_argument("--max-trials", type=int, default=PAPER_MAX_TRIALS, help="paper's procedure: start sets")
    p.add_argument("--seed", type=int, default=0, help="seed of the starts (and of the noise with --case)")
    p.add_argument("--noise-free", action="store_true", help="with --case: no Eq. 8 noise")
    p.add_argument(
        "--lines",
        choices=("model", "updating", "all"),
        default="model",
        help="the lines of the file to fit: the model file's [model] lines (default; the pelvis files: the 56 "
        "lines of the updating grid, those the file lacks named), the updating grid's, or every line",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", help="write the full result (optimum, cost, trial log, modes) as JSON")
    add_model_option(p)
    p.set_defaults(run=run)


def _check(args: argparse.Namespace) -> None:
    if (args.data is None) == (args.case is None):
        raise ParameterError("give either a data file or --case N (not both)")
    check_count(args.starts, "--starts")
    check_count(args.max_trials, "--max-trials")
    if args.seed < 0:
        raise ParameterError(f"--seed {args.seed}: must be >= 0")
    if args.noise_free and args.case is None:
        raise ParameterError("--noise-free applies to --case only")
    if args.method == "paper" and (args.fix or args.free):
        raise ParameterError("--method paper runs the paper's versions; --free and --fix need --method global")
    if args.case is None and (args.specimen is not None or args.set_values):
        raise ParameterError("--specimen and --set apply to --case only")


def _load(args: argparse.Namespace, model: PelvisModel) -> tuple[FRFData, np.ndarray | None]:
    if args.case is not None:
        theta, meta = truth_from_args(args, model, case_for_model(args.case, model))
        noisy = not args.noise_free
        rng = np.random.default_rng(args.seed) if noisy else None
        data = simulate(model, theta, "updating", noise=noisy, rng=rng, meta=meta)
        return data, theta
    source = str(args.data)
    rec = check_recording(model, read_uff(args.data), source)
    for note in rec.notes:
        _log.info(f"{source}: {note}")
    rule = LineRule(updating=True) if args.lines == "updating" else model.spec.lines
    stride = 1 if args.lines == "all" else None
    try:
        choice = choose_lines(rec.data, stride=stride, source=source, note=rec.conversion_note, rule=rule)
    except DataError as exc:
        raise DataError(str(exc).replace("--band F_MIN F_MAX and --stride K", "--lines all")) from None
    _log.info(f"lines: {choice.describe()}")
    return choice.data, None


def _exact_fallback(model: PelvisModel, theta: Any, reason: str) -> tuple[list[dict[str, Any]], str]:
    """The exact poles' mode records of a polynomial model, or none (with the reason) when they fail too."""
    if not model.polynomial:
        return [], reason
    try:
        return exact_mode_records(model, theta), reason
    except ModelError as exc:  # an overdamped mode at this optimum: the fit is reported without modes
        return [], first_line(exc)


def result_record(result: UpdateResult, model: PelvisModel) -> dict[str, Any]:
    """JSON record of a result: SI units, damping as fractions, modes of the updated model.

    When the fixed-point solver (Eqs. 9-15) has no solution for the model at the optimum (a beam with
    structural damping), ``modes`` are the exact poles (with a warning) or, for a model without them, empty.
    """
    try:
        mode_list = mode_records(fixed_point_modes(model, result.theta))
    except ModelError as exc:
        mode_list, reason = _exact_fallback(model, result.theta, first_line(exc))
        if mode_list:
            note = f"fixed point unavailable ({reason}): the modes are the exact poles"
            warnings.warn(note, UserWarning, stacklevel=2)
        else:
            warnings.warn(f"modes of the updated model left out: {reason}", UserWarning, stacklevel=2)
    trials = [
        {
            "index": t.index,
            "origin": t.origin,
            "screening_cost": t.screening.cost if t.screening is not None else None,
            "accepted": t.accepted,
            "cost": t.full.cost if t.full is not None else None,
            "nfev": (t.screening.nfev if t.screening else 0) + (t.full.nfev if t.full else 0),
            "status": t.full.status if t.full is not None else None,
        }
        for t in result.trials
    ]
    return {
        "version": result.version,
        "method": result.method,
        "parameters": result.parameters,
        "free": list(result.names),
        "cost": result.cost,
        "noise_floor": result.noise_floor,
        "success": result.success,
        "message": result.message,
        "trials": len(result.trials),
        "local_fits": result.n_local_fits,
        "wall_time_s": result.wall_time,
        "optima": [{"cost": o.cost, "trials": list(o.trials), "converged": o.converged} for o in result.optima],
        "trial_log": trials,
        "modes": mode_list,
    }


#: Cost over the noise floor above which the fit is said not to reach the recording's noise. The cost of the truth
#: under Eq. 8 noise is the floor within a few per cent (relative SD sqrt(1.67 / n) with weights (1, 10): 3.3 % on
#: 28 x 56 lines), so 1.5 is beyond any noise draw: a missing physics, a wrong sign or unit, a local optimum.
MISFIT_RATIO = 1.5


def _misfit_note(result: UpdateResult) -> None:
    """Warn when the fit leaves a misfit beyond the recording's noise (its ``g=``): the search's "success" is then
    that of the optimiser, not of the model."""
    floor = result.noise_floor
    if floor is None or not floor > 0 or not result.cost > MISFIT_RATIO * floor:
        return
    warnings.warn(
        f"the fit's cost is {result.cost / floor:.3g} times the noise floor of the recording's g: the model does not "
        "describe it within its noise (a local optimum, or physics, units or signs the model lacks: bayespelvis "
        "diagnose locates it)",
        UserWarning,
        stacklevel=2,
    )


def run(args: argparse.Namespace) -> int:
    _check(args)
    out: Path | None = output_path(args.out, args=args) if args.out else None
    model = model_from_args(args)
    names, held, label = free_from_args(args, model)
    data, truth = _load(args, model)
    rng = np.random.default_rng(args.seed)
    version = names if label == "custom" else label
    fixed = model.parameters.vector(held)
    if args.method == "paper":
        centre = truth if truth is not None else None
        result = paper_procedure(model, data, version, centre=centre, max_trials=args.max_trials, rng=rng)
    else:
        result = global_search(model, data, version, n_starts=args.starts, rng=rng, fixed=fixed)
    record = result_record(result, model)
    _misfit_note(result)
    if truth is not None:
        cmp = compare_to_truth(model, result.theta, truth)
        record["case"] = int(args.case)
        record["truth"] = model.parameters.as_dict(truth)
        record["parameter_error"] = dict(zip(model.parameters.names, cmp.parameter_error.tolist(), strict=True))
        record["frequency_error"] = cmp.frequency_error.tolist()
        record["damping_error"] = cmp.damping_error.tolist()
    if out is not None:
        write_text(out, json.dumps(record, indent=1) + "\n", "fit file")
    if args.json:
        print_json({k: record[k] for k in ("version", "parameters", "cost", "success", "trials", "modes")})
        return 0 if result.success else 1
    specimen = f", specimen {args.specimen}" if args.specimen is not None else ", nominal parameters"
    src = (
        f"case {args.case}{specimen} ({'noise-free' if args.noise_free else f'Eq. 8 noise, seed {args.seed}'})"
        if truth is not None
        else args.data
    )
    floor = f", noise floor {result.noise_floor:.3e}" if result.noise_floor is not None else ""
    print(
        f"version {result.version}, {result.method} search on {src}: cost {result.cost:.4e} (m/N)^2{floor}; "
        f"{len(result.trials)} trials, {result.n_local_fits} local fits, {len(result.optima)} optima, "
        f"{result.wall_time:.1f} s; {'success' if result.success else 'NOT successful'} ({result.message})"
    )
    print(f"{'parameter':>10} {'value':>14}" + (f" {'truth':>14} {'error':>10}" if truth is not None else ""))
    for i, (name, value) in enumerate(result.parameters.items()):
        line = f"{name:>10} {value:14.6g}"
        if truth is not None:
            err = record["parameter_error"][name]
            line += f" {truth[i]:14.6g} {100 * err:9.3f}" + ("%" if truth[i] != 0 else " (abs/100)")
        print(line)
    if out is not None:
        print(f"wrote {out}")
    if not result.success:
        print(f"bayespelvis update: the search did not succeed ({result.message}); exit status 1", file=sys.stderr)
        return 1
    return 0
