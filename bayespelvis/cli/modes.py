"""``bayespelvis modes``: the modal table of a case (fixed point, Eqs. 9-15; optionally exact poles)."""

from __future__ import annotations

import argparse
import warnings

from bayespelvis.cli.common import (
    add_model_option,
    case_for_model,
    exact_mode_records,
    mode_records,
    model_from_args,
    parse_case,
    print_json,
)
from bayespelvis.errors import ModelError, ParameterError, first_line
from bayespelvis.modal.exact import exact_poles
from bayespelvis.modal.fixed_point import PAPER_TOLERANCE, fixed_point_modes

__all__ = ["TOL_MAX", "add_parser", "format_table", "run"]

#: Largest ``--tol``: a relative change of 1 % per iteration stops at the first step, whose damping is that of
#: the starting guess, not a fixed point of Eqs. 9-15.
TOL_MAX = 1e-2


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    p = sub.add_parser("modes", help="modal table of a case (Tables 3-4)", description=__doc__)
    p.add_argument(
        "--case",
        type=parse_case,
        default=None,
        help="case of Table 2, 1-7 (default 7; a model without the paper's factors f_k, f_c: its own values)",
    )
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
    if "iterations" not in records[0]:  # the exact poles alone (a model the fixed point has no solution for)
        cols = f"{'mode':>4} {'freq (Hz)':>11} {'damping (%)':>11}"
        rows = [f"{r['mode']:>4} {r['frequency_hz']:11.4f} {100 * float(r['damping_ratio']):11.4f}" for r in records]  # type: ignore[arg-type]
        return "\n".join([header, cols, *rows])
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
    case = case_for_model(args.case, model)
    theta = model.parameters.nominal if case is None else case.theta(model)
    try:
        result = fixed_point_modes(model, theta, tol=args.tol)
    except ModelError as exc:
        if not model.polynomial:
            raise
        # a finite-element model with a loss factor: frozen at a low mode, Eq. 9-10's viscous equivalent
        # eta K / omega_r overdamps the high modes, and the solver has no table; the exact poles have one
        warnings.warn(f"fixed point unavailable ({first_line(exc)}): the exact poles", UserWarning, stacklevel=2)
        records = exact_mode_records(model, theta)
        title = "exact poles"
    else:
        records = mode_records(result, exact_poles(model, theta) if args.exact else None)
        title = f"fixed point Eqs. 9-15, tol {args.tol:g}"
    if args.json:
        head = {"case": None} if case is None else {"case": case.number, **case.settings}
        print_json({**head, "modes": records})
    else:
        what = "nominal values" if case is None else f"case {case.number} ({case.label})"
        print(format_table(records, f"{what}, model {model.spec.name}: {title}"))
    return 0
