"""``bayespelvis simulate``: the receptances of a case as a UFF 58 file (optionally with Eq. 8 noise).

``--specimen SEED`` draws the physical parameters of a specimen (nominal x
U(1 - spread, 1 + spread), ``--spread`` default 0.15) instead of the book
values; ``--set name=value`` sets any parameter of the truth (e.g. a sensor
mass of ``--model models/pelvis-sensors.toml``). The recording does not say
what its truth is: ``--record-truth`` writes it (every parameter, the case,
the specimen's seed and spread) beside it, as ``OUT.truth.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bayespelvis.cli.common import (
    add_model_option,
    add_specimen_options,
    case_for_model,
    model_from_args,
    output_path,
    parse_case,
    print_json,
    truth_from_args,
)
from bayespelvis.errors import ParameterError
from bayespelvis.frf.data import KIND_UNITS, simulate
from bayespelvis.frf.grids import GRIDS
from bayespelvis.frf.noise import PAPER_NOISE_FACTOR
from bayespelvis.io.files import write_text
from bayespelvis.io.uff import write_uff
from bayespelvis.model.cases import Case

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    p = sub.add_parser("simulate", help="synthesize the 28 receptances of a case (UFF 58)", description=__doc__)
    p.add_argument(
        "--case",
        type=parse_case,
        default=None,
        help="case of Table 2, 1-7 (default 7; a model without the paper's factors f_k, f_c: its own values)",
    )
    p.add_argument(
        "--grid",
        choices=list(GRIDS),
        default="modal",
        help="frequency grid (default modal: 0.05 Hz lines from 0 to the model's f_max_hz; pelvis 0-550 Hz)",
    )
    add_specimen_options(p)
    p.add_argument("--record-truth", action="store_true", help="write the true parameter values to OUT.truth.json")
    p.add_argument("--noise", action="store_true", help="add Eq. 8 noise")
    p.add_argument("--seed", type=int, default=None, help="seed of the noise (required with --noise)")
    p.add_argument("--noise-factor", type=float, default=PAPER_NOISE_FACTOR, help="g / max|alpha| (default 5e-6)")
    p.add_argument("--ascii", action="store_true", help="ASCII UFF 58 (12 digits) instead of binary 58b (exact)")
    p.add_argument("--out", required=True, help="output UFF file")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    add_model_option(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    out = output_path(args.out, args=args)
    if args.record_truth:  # checked before anything is written: a refused truth file leaves the recording alone
        output_path(f"{out}.truth.json", "truth file")
    if args.noise and args.seed is None:
        raise ParameterError("--noise needs --seed N (noise is always seeded)")
    if args.seed is not None and args.seed < 0:
        raise ParameterError(f"--seed {args.seed}: must be >= 0")
    if not args.noise and args.noise_factor != PAPER_NOISE_FACTOR:
        raise ParameterError(f"--noise-factor {args.noise_factor} applies with --noise only")
    if not 1e-14 <= args.noise_factor < 1:  # below, g is the values' round-off and the file is refused when read
        raise ParameterError(f"--noise-factor {args.noise_factor}: must lie in [1e-14, 1) (g / max|alpha|)")
    model = model_from_args(args)
    case: Case | None = case_for_model(args.case, model)  # a model without f_k, f_c: its own values
    theta, meta = truth_from_args(args, model, case)
    truth_record = {**meta, "model": model.spec.name, "truth": model.parameters.as_dict(theta)}
    meta = {k: v for k, v in meta.items() if k not in ("specimen", "spread", "set")}
    rng = np.random.default_rng(args.seed) if args.noise else None
    data = simulate(
        model,
        theta,
        grid=args.grid,
        noise=args.noise,
        rng=rng,
        noise_factor=args.noise_factor,
        meta={**meta, "seed": args.seed if args.noise else None},
    )
    kind = model.spec.noise_kind  # written in the kind whose noise has the amplitude g= (the file's unit)
    write_uff(out, data if kind == "receptance" else data.as_kind(kind), binary=not args.ascii)
    if args.record_truth:
        write_text(Path(f"{out}.truth.json"), json.dumps(truth_record, indent=1) + "\n", "truth file")
    summary = {
        **meta,
        "model": model.spec.name,
        "specimen": args.specimen,
        "grid": args.grid,
        "n_frf": data.n_out,
        "n_freq": int(data.frequency_hz.size),
        "noise_g": data.noise_g,
        "out": str(out),
    }
    if args.json:
        print_json(summary)
    else:
        unit = KIND_UNITS[model.spec.noise_kind] + (
            "" if model.spec.noise_kind == "receptance" else " of the model's noise_kind"
        )
        noise = f", Eq. 8 noise g = {data.noise_g:.3e} {unit} (seed {args.seed})" if args.noise else ", noise-free"
        what = f"{data.n_out} {model.spec.noise_kind}s x {data.frequency_hz.size} lines"
        which = f"case {case.number}, " if case is not None else ""
        print(f"wrote {what} ({which}grid {args.grid}{noise}) to {out}")
    return 0
