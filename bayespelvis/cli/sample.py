"""``bayespelvis sample``: emcee posterior of a model's free parameters for a case or for your own UFF data.

Synthetic: ``bayespelvis sample --case 7 --version B [--specimen SEED]`` simulates the
case (on a specimen drawn away from the nominal with ``--specimen``) on the
chosen grid with Eq. 8 noise (seeded), samples, and writes the checkpoint
(``--out run.h5``, resumed when it exists) and the run's netCDF beside it
(``run.nc``). Your recordings: ``bayespelvis sample data.uff --version B``
(every output of the model, labelled as in the model file; receptance,
mobility or accelerance, converted to receptance; noise model ``gaussian``
with the file's ``g=``, ``jeffreys`` when the file carries none). The file is
checked against the model before any work. The posterior is computed on the
lines of the model file's ``[model] lines`` (the pelvis files: the updating
grid's lines, 0-550 Hz every 10 Hz, taken from the recording, the lines the
``--case`` runs simulate; a beam: its band, at most 1000 lines) unless
``--band``/``--stride`` choose the recording's own lines; the output says which. The netCDF stores the per-line
log-likelihood (PSIS-LOO) when the run has at most 600 lines, or on request
(``--pointwise``).
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from bayespelvis._format import format_sd, format_with_sd
from bayespelvis.bayes.likelihood import NOISE_MODELS
from bayespelvis.bayes.sampler import MOVES, SamplerSettings, ensure_checkpoint_free
from bayespelvis.bayes.workflow import POINTWISE_LINES, posterior_summary, run_study
from bayespelvis.cli.common import (
    add_model_option,
    add_specimen_options,
    add_version_options,
    case_for_model,
    check_sampler_counts,
    free_from_args,
    model_from_args,
    output_path,
    parse_case,
    print_json,
    truth_from_args,
)
from bayespelvis.cli.recording import add_line_options, check_recording, lines_from_args
from bayespelvis.errors import ParameterError
from bayespelvis.frf.data import KIND_UNITS, FRFData, simulate
from bayespelvis.frf.grids import GRIDS
from bayespelvis.io.uff import read_uff
from bayespelvis.model.assembly import PelvisModel

__all__ = ["add_parser", "run"]

_log = logging.getLogger(__name__)
#: Lines of a 56-line run: the sampler's cost per step grows with the lines beyond it.
_CASE_LINES = 56


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    p = sub.add_parser(
        "sample", help="emcee posterior of the free parameters (a version of the model file)", description=__doc__
    )
    p.add_argument(
        "data", nargs="?", help="UFF 58 file with every output of the model (receptance, mobility or accelerance)"
    )
    p.add_argument("--case", type=parse_case, help="synthetic case of Table 2, 1-7")
    add_version_options(p)
    add_specimen_options(p)
    p.add_argument(
        "--grid",
        choices=list(GRIDS),
        default="updating",
        help="--case: grid of the synthetic data (default updating, 56 lines)",
    )
    add_line_options(p)
    p.add_argument(
        "--pointwise",
        action=argparse.BooleanOptionalAction,
        default=None,
        help=f"store the per-line log-likelihood in the netCDF (for PSIS-LOO; default: with at most "
        f"{POINTWISE_LINES} lines)",
    )
    p.add_argument("--walkers", type=int, default=64, help="walkers per ensemble (default 64)")
    p.add_argument("--ensembles", type=int, default=2, help="independent ensembles (default 2)")
    p.add_argument("--moves", choices=list(MOVES), default="de")
    p.add_argument("--max-steps", type=int, default=20000)
    p.add_argument("--chunk", type=int, default=500, help="steps between convergence checks")
    p.add_argument(
        "--noise-model",
        choices=list(NOISE_MODELS),
        help="likelihood noise model (default gaussian with the data's g, else jeffreys)",
    )
    p.add_argument("--seed", type=int, default=1, help="seed of the data noise and of the sampler")
    p.add_argument("--start", metavar="FIT.json", help="start from an updating optimum ({'parameters': {name: value}})")
    p.add_argument(
        "--modal-draws",
        type=int,
        default=1000,
        help="posterior draws through the fixed-point solver (the exact poles where it has no solution)",
    )
    p.add_argument("--out", default="run.h5", help="checkpoint file (HDF5); the netCDF is written beside it")
    p.add_argument("--progress", action="store_true", help="progress bars")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_model_option(p)
    p.set_defaults(run=run)


def _start(path: str | None, model: PelvisModel) -> NDArray[np.float64] | None:
    if path is None:
        return None
    p = Path(path)
    if not p.is_file():
        raise ParameterError(f"--start {path!r} does not exist")
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
        values = obj["parameters"]
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, OSError):
        raise ParameterError(f"--start {path!r} is not a JSON object with 'parameters': {{name: value}}") from None
    if not isinstance(values, dict) or not values:
        raise ParameterError(f"--start {path!r}: 'parameters' must be an object {{name: value}}, got {values!r:.60}")
    for k, v in values.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
            raise ParameterError(f"--start {path!r}: parameters.{k}: expected a finite number, got {v!r:.60}")
    return model.parameters.vector({k: float(v) for k, v in values.items()})


def _recording(args: argparse.Namespace, model: PelvisModel, meta: dict[str, object]) -> FRFData:
    """The user's file checked against the model (before any heavy work) and its lines, each step stated."""
    source = str(args.data)
    rec = check_recording(model, read_uff(args.data), source)
    _check_noise_model(args, rec.data)
    for note in rec.notes:
        _log.info(f"{source}: {note}")
    choice = lines_from_args(args, rec, source, model.spec.lines)
    _log.info(f"lines: {choice.describe()}")
    if choice.n_lines > 2 * _CASE_LINES:
        _log.info(
            f"{choice.n_lines} lines: each step costs about {choice.n_lines / _CASE_LINES:.0f} times a 56-line run's "
            f"(the --case runs take minutes); --stride K or --band F_MIN F_MAX choose fewer"
        )
    meta.update({"data": source, "lines": choice.record(), "kind": rec.kind})
    return choice.data


def _check_noise_model(args: argparse.Namespace, data: FRFData) -> None:
    if args.noise_model in ("gaussian", "eq8") and data.noise_g is None:
        raise ParameterError(
            f"--noise-model {args.noise_model} needs the noise amplitude g= of the file's ID lines "
            f"({args.data} has none); use --noise-model jeffreys (g unknown)"
        )


def _noise_model(args: argparse.Namespace, data: FRFData, model: PelvisModel) -> str:
    """The noise model of the likelihood, stated for a user's file."""
    _check_noise_model(args, data)
    noise = args.noise_model or ("gaussian" if data.noise_g is not None else "jeffreys")
    if args.data is not None:
        kind = model.spec.noise_kind
        g = f" with the file's g = {data.noise_g:.4g} {KIND_UNITS[kind]}" if noise in ("gaussian", "eq8") else ""
        g += (
            f" (noise of one amplitude in the {kind}s: the model file's noise_kind)"
            if g and kind != "receptance"
            else ""
        )
        why = " (the file declares no noise amplitude g=)" if args.noise_model is None and noise == "jeffreys" else ""
        _log.info(f"noise model: {noise}{g}{why}")
    return noise


def run(args: argparse.Namespace) -> int:
    if (args.data is None) == (args.case is None):
        raise ParameterError("give either a data file or --case N")
    if args.case is not None and (args.band is not None or args.stride is not None):
        raise ParameterError("--band and --stride choose lines of a data file; --case simulates on --grid")
    if args.stride is not None and args.stride < 1:
        raise ParameterError(f"--stride {args.stride}: must be >= 1")
    if args.band is not None and not (0 <= args.band[0] < args.band[1] < float("inf")):
        raise ParameterError(
            f"--band {args.band[0]:g} {args.band[1]:g}: must be two frequencies 0 <= F_MIN < F_MAX, Hz"
        )
    out = output_path(args.out, args=args)
    netcdf = _netcdf_path(out)
    check_sampler_counts(args)
    if args.seed < 0:
        raise ParameterError(f"--seed {args.seed}: must be >= 0")
    ensure_checkpoint_free(out)  # another run writing this checkpoint: refuse before any work
    if out.suffix not in (".h5", ".hdf5"):
        raise ParameterError(f"--out {args.out!r}: the checkpoint must end in .h5 or .hdf5")
    settings = SamplerSettings(
        n_walkers=args.walkers,
        n_ensembles=args.ensembles,
        chunk=args.chunk,
        max_steps=args.max_steps,
        min_steps=min(1000, args.max_steps),
        moves=args.moves,
        seed=args.seed,
    )
    model = model_from_args(args)
    names, held, label = free_from_args(args, model)
    check_sampler_counts(args, len(names))
    if args.walkers < 2 * len(names):
        raise ParameterError(f"--walkers {args.walkers}: must be at least twice the {len(names)} free parameters")
    meta: dict[str, object] = {"seed": args.seed, "version": label}
    start = _start(args.start, model)  # checked before the recording is read (its notes), as the other options
    truth = None
    if args.case is None and (args.specimen is not None or args.set_values):
        raise ParameterError("--specimen and --set apply to --case only")
    if args.case is not None:
        truth, truth_meta = truth_from_args(args, model, case_for_model(args.case, model))
        data = simulate(model, truth, args.grid, noise=True, rng=np.random.default_rng(args.seed), meta=truth_meta)
        meta.update({**truth_meta, "grid": args.grid})
    else:
        data = _recording(args, model, meta)
    noise = _noise_model(args, data, model)
    if start is not None:
        meta["start"] = str(args.start)
    result = run_study(
        model,
        data,
        version=names,
        fixed=held,
        start=start,
        settings=settings,
        noise=noise,
        checkpoint=out,
        netcdf=netcdf,
        truth=truth,
        modal_draws=args.modal_draws,
        meta=meta,
        progress=args.progress,
        pointwise=args.pointwise,
    )
    summary = posterior_summary(result)
    if "lines" in meta:
        summary["lines"] = meta["lines"]
    if args.json:
        print_json(summary)
    else:
        s = result.sampling
        d = s.diagnostics
        print(
            f"{'converged' if s.converged else 'NOT converged'} after {s.n_steps} steps x {settings.n_ensembles} "
            f"ensembles x {settings.n_walkers} walkers (tau {np.max(s.tau):.0f}, max R-hat {d.max_rhat_between:.4f}, "
            f"min ESS bulk {d.min_ess_bulk:.0f} / tail {d.min_ess_tail:.0f})"
        )
        units = result.posterior.likelihood.space.units()
        print(f"{'parameter':>10} {'unit':>6} {'mean':>14} {'sd':>10} {'sd/mean':>9} {'R-hat':>7} {'ESS':>7}")
        for (n, v), unit in zip(summary["parameters"].items(), units, strict=True):
            rel = v["sd"] / abs(v["mean"]) if v["mean"] else float("nan")
            mean, sd = format_with_sd(v["mean"], v["sd"]), format_sd(v["sd"])
            print(f"{n:>10} {unit:>6} {mean:>14} {sd:>10} {rel:9.2e} {v['r_hat']:7.4f} {v['ess_bulk']:7.0f}")
        print("(values in SI units, to two significant digits of their posterior SD)")
        if "lines" in meta:
            lines = meta["lines"]
            print(f"lines:      {lines['n_lines']} of {lines['n_available']} ({lines['rule']})")  # type: ignore[index]
        print(f"checkpoint: {out}\nrun:        {result.path}")
    return 0


def _netcdf_path(checkpoint: Path) -> Path:
    """The netCDF beside the checkpoint, checked before the sampling: a writable file name, and not a file of
    someone else's (one that exists while its checkpoint does not is not this run's result)."""
    nc = checkpoint.with_suffix(".nc")
    output_path(str(nc), "netCDF file")
    if nc.exists() and not checkpoint.exists():
        raise ParameterError(
            f"netCDF file '{nc}' exists and its checkpoint '{checkpoint}' does not: it is not a result of this run;"
            " move it or choose another --out"
        )
    return nc
