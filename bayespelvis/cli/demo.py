"""``bayespelvis demo``: the main job on the embedded default model.

1. Draws a specimen (``--specimen``, default 1: the physical parameters
   +-15 % about the nominal; ``--nominal`` for the book values), simulates a
   case on the 0.05 Hz grid with Eq. 8 noise, prints its modal table (fixed
   point and exact poles), and writes the data (UFF 58) and the drive-point
   figure (Fig. 4 analog).
2. Samples the posterior of the model's default version (B: 20 parameters) on
   the 56 lines of the updating grid taken from that recording (its noise)
   until the stated diagnostics are met, from the updating optimum (the fit
   knows only the model file), pushes 1000 draws through the fixed-point
   solver, and writes the run (netCDF) and its report.
"""

from __future__ import annotations

import argparse

import numpy as np

from bayespelvis.cli.common import (
    add_model_option,
    add_specimen_options,
    mode_records,
    model_from_args,
    parse_case,
    truth_from_args,
)
from bayespelvis.cli.modes import format_table
from bayespelvis.errors import ParameterError
from bayespelvis.frf.data import simulate
from bayespelvis.frf.grids import UPDATING_GRID
from bayespelvis.io.files import check_report_folder, output_folder, save_figure
from bayespelvis.io.uff import write_uff
from bayespelvis.modal.exact import exact_poles
from bayespelvis.modal.fixed_point import fixed_point_modes
from bayespelvis.model.cases import get_case

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    p = sub.add_parser("demo", help="main job: simulate a case, modal table, drive-point plot", description=__doc__)
    p.add_argument("--case", type=parse_case, default=7, help="case of Table 2, 1-7 (default 7)")
    p.add_argument("--seed", type=int, default=2007, help="noise seed (default 2007)")
    p.add_argument("--out", default="out", help="output folder (created; default ./out)")
    p.add_argument("--no-sample", action="store_true", help="skip the posterior sampling (forward model only)")
    add_specimen_options(p)
    p.add_argument("--nominal", action="store_true", help="simulate the book values instead of a specimen")
    p.set_defaults(specimen=1)
    add_model_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from bayespelvis.plots.frf import plot_drive_point

    out = check_report_folder(args.out, "--out")
    if not args.no_sample:
        check_report_folder(out / "report", "--out")
    if args.seed < 0:
        raise ParameterError(f"--seed {args.seed}: must be >= 0")
    model = model_from_args(args)
    case = get_case(args.case)
    if args.nominal:
        args.specimen = None
    theta, meta = truth_from_args(args, model, case)
    meta["seed"] = args.seed
    modes = fixed_point_modes(model, theta)
    exact = exact_poles(model, theta) if model.polynomial else None
    who = f"specimen {args.specimen}" if args.specimen is not None else "nominal parameters"
    header = f"case {case.number} ({case.label}), {who}, model {model.spec.name}: fixed point Eqs. 9-15 vs exact poles"
    print(format_table(mode_records(modes, exact), header))
    noisy = simulate(model, theta, "modal", noise=True, rng=np.random.default_rng(args.seed), meta=meta)
    clean = simulate(model, theta, "modal", meta=meta)
    output_folder(out)
    uff = write_uff(out / f"case{case.number}_noisy.uff", noisy)
    fig = plot_drive_point(
        noisy,
        reference=clean,
        modes_hz=modes.frequency_hz,
        title=f"Drive-point receptance, case {case.number} ({case.label})",
    )
    png = out / f"case{case.number}_drive_point.png"
    save_figure(fig, png, dpi=130)
    print(f"\nEq. 8 noise g = {noisy.noise_g:.3e} m/N (5e-6 x max|alpha|), seed {args.seed}")
    print(f"outputs: {uff} (28 receptances, 11001 lines, UFF 58b)")
    print(f"         {png} (drive-point receptance, Fig. 4 analog)")
    if args.no_sample:
        return 0
    from bayespelvis.bayes.runs import load_run
    from bayespelvis.bayes.sampler import SamplerSettings
    from bayespelvis.bayes.workflow import run_study
    from bayespelvis.model.paper import table4_percent
    from bayespelvis.plots.report import write_report
    from bayespelvis.update.cost import on_grid

    data = on_grid(noisy, UPDATING_GRID)
    version = model.default_version
    print(
        f"\nsampling version {version} on the 56 lines of the updating grid (g = {data.noise_g:.3e} m/N) ...",
        flush=True,
    )
    ckpt = out / f"case{case.number}_{version}.h5"
    result = run_study(
        model,
        data,
        version,
        settings=SamplerSettings(seed=args.seed),
        checkpoint=ckpt,
        netcdf=ckpt.with_suffix(".nc"),
        truth=theta,
        meta={**meta, "grid": "updating"},
    )
    s = result.sampling
    d = s.diagnostics
    print(
        f"{'converged' if s.converged else 'NOT converged'}: {s.n_steps} steps x 2 ensembles x 64 walkers, "
        f"tau {s.tau.max():.0f}, max R-hat {d.max_rhat_between:.4f}, "
        f"min ESS bulk {d.min_ess_bulk:.0f} / tail {d.min_ess_tail:.0f}"
    )
    assert result.path is not None
    index = write_report(
        load_run(result.path),
        out / "report",
        modal=result.modal,
        table4_percent=table4_percent()[:, case.number - 1] if args.specimen is None else None,
        prior_check=result.prior_check,
    )
    print(f"         {result.path} (posterior, netCDF)")
    print(f"         {index} (report)")
    return 0
