"""``bayespelvis sample``: emcee posterior of a model's free parameters for a case or for your own UFF data.

Synthetic: ``bayespelvis sample --case 7 --version B [--specimen SEED]`` simulates the
case (on a specimen drawn away from the nominal with ``--specimen``) on the
chosen grid with Eq. 8 noise (seeded), samples, and writes the checkpoint
(``--out run.h5``, resumed when it exists) and the run's netCDF beside it
(``run.nc``). Your recordings: ``bayespelvis sample data.uff --version B``
(28 receptances labelled as the model's outputs; noise model ``jeffreys`` when
the file carries no noise amplitude).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from bayespelvis.bayes.likelihood import NOISE_MODELS
from bayespelvis.bayes.sampler import MOVES, SamplerSettings, ensure_checkpoint_free
from bayespelvis.bayes.workflow import posterior_summary, run_study
from bayespelvis.cli.common import (
    add_model_option,
    add_specimen_options,
    add_version_options,
    free_from_args,
    model_from_args,
    output_path,
    parse_case,
    print_json,
    truth_from_args,
)
from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import simulate
from bayespelvis.frf.grids import GRIDS
from bayespelvis.io.uff import read_uff
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.cases import get_case

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    p = sub.add_parser(
        "sample", help="emcee posterior of the free parameters (a version of the model file)", description=__doc__
    )
    p.add_argument("data", nargs="?", help="UFF 58 file of receptances (omit with --case)")
    p.add_argument("--case", type=parse_case, help="synthetic case of Table 2, 1-7")
    add_version_options(p)
    add_specimen_options(p)
    p.add_argument(
        "--grid",
        choices=list(GRIDS),
        default="updating",
        help="grid of the synthetic data (default updating, 56 lines)",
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
    p.add_argument("--modal-draws", type=int, default=1000, help="posterior draws through the fixed-point solver")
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
        obj = json.loads(p.read_text())
        values = obj["parameters"]
    except (json.JSONDecodeError, KeyError, TypeError):
        raise ParameterError(f"--start {path!r} is not a JSON object with 'parameters': {{name: value}}") from None
    return model.parameters.vector({k: float(v) for k, v in values.items()})


def run(args: argparse.Namespace) -> int:
    if (args.data is None) == (args.case is None):
        raise ParameterError("give either a data file or --case N")
    out = output_path(args.out)
    if args.max_steps < 1:
        raise ParameterError(f"--max-steps {args.max_steps}: must be >= 1")
    if args.modal_draws < 0:
        raise ParameterError(f"--modal-draws {args.modal_draws}: must be >= 0")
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
    meta: dict[str, object] = {"seed": args.seed, "version": label}
    truth = None
    if args.case is None and (args.specimen is not None or args.set_values):
        raise ParameterError("--specimen and --set apply to --case only")
    if args.case is not None:
        truth, truth_meta = truth_from_args(args, model, get_case(args.case))
        data = simulate(model, truth, args.grid, noise=True, rng=np.random.default_rng(args.seed), meta=truth_meta)
        meta.update({**truth_meta, "grid": args.grid})
    else:
        data = read_uff(args.data)
        meta.update({"data": str(args.data)})
    noise = args.noise_model or ("gaussian" if data.noise_g is not None else "jeffreys")
    if data.kind not in ("receptance", "mobility", "accelerance"):
        raise DataError(f"data {args.data!r}: FRF kind {data.kind!r} is not declared (UFF ordinate type)")
    start = _start(args.start, model)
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
        netcdf=out.with_suffix(".nc"),
        truth=truth,
        modal_draws=args.modal_draws,
        meta=meta,
        progress=args.progress,
    )
    summary = posterior_summary(result)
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
        print(f"{'parameter':>10} {'mean':>14} {'sd':>10} {'sd/mean':>9} {'R-hat':>7} {'ESS':>7}")
        for n, v in summary["parameters"].items():
            rel = v["sd"] / abs(v["mean"]) if v["mean"] else float("nan")
            print(f"{n:>10} {v['mean']:14.8g} {v['sd']:10.3g} {rel:9.2e} {v['r_hat']:7.4f} {v['ess_bulk']:7.0f}")
        print(f"checkpoint: {out}\nrun:        {result.path}")
    return 0
