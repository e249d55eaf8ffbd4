"""``bayespelvis modes``: the modal table of a case (fixed point, Eqs. 9-15; optionally exact poles)."""

from __future__ import annotations

import argparse

from bayespelvis.cli.common import add_model_option, mode_records, model_from_args, parse_case, print_json
from bayespelvis.errors import ParameterError
from bayespelvis.modal.exact import exact_poles
from bayespelvis.modal.fixed_point import PAPER_TOLERANCE, fixed_point_modes
from bayespelvis.model.cases import get_case

__all__ = ["TOL_MAX", "add_parser", "format_table", "run"]

#: Largest ``--tol``: a relative change of 1 % per iteration stops at the first step, whose damping is that of
#: the starting guess, not a fixed point of Eqs. 9-15.
TOL_MAX = 1e-2


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    p = sub.add_parser("modes", help="modal table of a case (Tables 3-4)", description=__doc__)
    p.add_argument("--case", type=parse_case, default=7, help="case of Table 2, 1-7 (default 7)")
    p.add_argument(
        "--exact", action="store_true", help="also the exact poles of the complex quadratic and the differences"
    )
    p.add_argument(
        "--tol",
        type=float,
        default=PAPER_TOLERANCE,
        help=f"Eq. 14 relative tolerance, in (0, {TOL_MAX:g}] (default 1e-6, the paper's)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_model_option(p)
    p.set_defaults(run=run)


def format_table(records: list[dict[str, object]], header: str) -> str:
    """Plain-text modal table (frequency Hz, damping %, iterations; exact poles when present)."""
    exact = "exact_frequency_hz" in records[0]
    cols = f"{'mode':>4} {'freq (Hz)':>11} {'damping (%)':>11} {'iter':>4} {'conv':>5}"
    if exact:
        cols += f" {'exact f (Hz)':>12} {'exact zeta (%)':>14} {'df (Hz)':>10} {'dzeta (pp)':>10}"
    lines = [header, cols]
    for r in records:
        f, z = float(r["frequency_hz"]), 100 * float(r["damping_ratio"])  # type: ignore[arg-type]
        line = f"{r['mode']:>4} {f:11.4f} {z:11.4f} {r['iterations']:>4} {'yes' if r['converged'] else 'NO':>5}"
        if exact:
            fe, ze = float(r["exact_frequency_hz"]), 100 * float(r["exact_damping_ratio"])  # type: ignore[arg-type]
            line += f" {fe:12.4f} {ze:14.4f} {fe - f:10.4f} {ze - z:10.4f}"
        lines.append(line)
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if not 0 < args.tol <= TOL_MAX:
        raise ParameterError(f"--tol {args.tol:g}: must lie in (0, {TOL_MAX:g}] (a relative change; the paper's 1e-6)")
    model = model_from_args(args)
    case = get_case(args.case)
    theta = case.theta(model)
    result = fixed_point_modes(model, theta, tol=args.tol)
    exact = exact_poles(model, theta) if args.exact else None
    records = mode_records(result, exact)
    if args.json:
        print_json({"case": case.number, **case.settings, "modes": records})
    else:
        header = f"case {case.number} ({case.label}), model {model.spec.name}: fixed point Eqs. 9-15, tol {args.tol:g}"
        print(format_table(records, header))
    return 0
