"""``bayespelvis simulate``: the 28 receptances of a case as a UFF 58 file (optionally with Eq. 8 noise)."""

from __future__ import annotations

import argparse

import numpy as np

from bayespelvis.cli.common import add_model_option, model_from_args, output_path, parse_case, print_json
from bayespelvis.errors import ParameterError
from bayespelvis.frf.data import simulate
from bayespelvis.frf.grids import GRIDS
from bayespelvis.frf.noise import PAPER_NOISE_FACTOR
from bayespelvis.io.uff import write_uff
from bayespelvis.model.cases import get_case

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    p = sub.add_parser("simulate", help="synthesize the 28 receptances of a case (UFF 58)", description=__doc__)
    p.add_argument("--case", type=parse_case, default=7, help="case of Table 2, 1-7 (default 7)")
    p.add_argument(
        "--grid", choices=list(GRIDS), default="modal", help="frequency grid (default modal: 0-550 Hz, 0.05 Hz)"
    )
    p.add_argument("--noise", action="store_true", help="add Eq. 8 noise")
    p.add_argument("--seed", type=int, default=None, help="seed of the noise (required with --noise)")
    p.add_argument("--noise-factor", type=float, default=PAPER_NOISE_FACTOR, help="g / max|alpha| (default 5e-6)")
    p.add_argument("--ascii", action="store_true", help="ASCII UFF 58 (12 digits) instead of binary 58b (exact)")
    p.add_argument("--out", required=True, help="output UFF file")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    add_model_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    out = output_path(args.out)
    if args.noise and args.seed is None:
        raise ParameterError("--noise needs --seed N (noise is always seeded)")
    if args.seed is not None and args.seed < 0:
        raise ParameterError(f"--seed {args.seed}: must be >= 0")
    if not args.noise_factor >= 0:
        raise ParameterError(f"--noise-factor {args.noise_factor}: must be >= 0")
    model = model_from_args(args)
    case = get_case(args.case)
    rng = np.random.default_rng(args.seed) if args.noise else None
    data = simulate(
        model,
        case.theta(model),
        grid=args.grid,
        noise=args.noise,
        rng=rng,
        noise_factor=args.noise_factor,
        meta={"case": case.number, "f_k": case.f_k, "f_c": case.f_c, "seed": args.seed if args.noise else None},
    )
    write_uff(out, data, binary=not args.ascii)
    summary = {
        "case": case.number,
        "f_k": case.f_k,
        "f_c": case.f_c,
        "grid": args.grid,
        "n_frf": data.n_out,
        "n_freq": int(data.frequency_hz.size),
        "noise_g": data.noise_g,
        "out": str(out),
    }
    if args.json:
        print_json(summary)
    else:
        noise = f", Eq. 8 noise g = {data.noise_g:.3e} m/N (seed {args.seed})" if args.noise else ", noise-free"
        what = f"{data.n_out} receptances x {data.frequency_hz.size} lines"
        print(f"wrote {what} (case {case.number}, grid {args.grid}{noise}) to {out}")
    return 0
