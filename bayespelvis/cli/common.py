"""Options and helpers shared by the subcommands."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from bayespelvis.errors import ParameterError
from bayespelvis.io.files import check_output_path
from bayespelvis.model.assembly import PelvisModel, build_model
from bayespelvis.model.spec import KIND_LOWER, load_model

__all__ = [
    "LIMITS",
    "add_model_option",
    "add_specimen_options",
    "add_version_options",
    "check_count",
    "check_sampler_counts",
    "figure_path",
    "free_from_args",
    "mode_records",
    "model_from_args",
    "output_path",
    "parse_assignments",
    "parse_case",
    "print_json",
    "truth_from_args",
]


def add_model_option(parser: argparse.ArgumentParser) -> None:
    """``--model FILE``: a model file instead of the embedded default."""
    parser.add_argument(
        "--model", metavar="FILE", help="model file (.toml or .json); default: the embedded models/pelvis.toml"
    )


def model_from_args(args: argparse.Namespace) -> PelvisModel:
    """The model of ``--model`` (or the default)."""
    return build_model(load_model(args.model))


#: Bounds of the counts a user types (lowest, highest): above them a run would exhaust the machine's memory or
#: days of its time. Walkers: one batch of 64 x 28 x 56 complex FRFs is 1.6 MB, 2048 walkers 50 MB per line
#: set; the checkpoint holds ensembles x walkers x steps x (n + 1) doubles (checked by check_sampler_counts).
LIMITS: dict[str, tuple[int, int]] = {
    "--walkers": (2, 2048),
    "--ensembles": (2, 16),
    "--max-steps": (1, 1_000_000),
    "--chunk": (10, 1_000_000),
    "--modal-draws": (0, 20_000),
    "--starts": (0, 1000),
    "--max-trials": (1, 20_000),
    "--order-max": (2, 200),
    "--add-modes": (0, 20),
    "--workers": (1, 64),
}
#: Largest checkpoint a sampling run may grow to, bytes.
CHECKPOINT_MAX_BYTES = 8 * 2**30


def check_count(value: int, option: str) -> int:
    """``value`` if it lies within :data:`LIMITS` of ``option``; else a ParameterError naming both."""
    lo, hi = LIMITS[option]
    if not lo <= value <= hi:
        raise ParameterError(f"{option} {value}: must lie in [{lo}, {hi}]")
    return value


def check_sampler_counts(args: argparse.Namespace, n_free: int | None = None) -> None:
    """``--walkers``, ``--ensembles``, ``--max-steps``, ``--chunk``, ``--modal-draws`` within their limits,
    and (given the number of free parameters) the checkpoint they would write below :data:`CHECKPOINT_MAX_BYTES`."""
    for option in ("--walkers", "--ensembles", "--max-steps", "--chunk", "--modal-draws"):
        attr = option.lstrip("-").replace("-", "_")
        if hasattr(args, attr):
            check_count(getattr(args, attr), option)
    if n_free is None:
        return
    # chain, log prob, acceptance and HDF5 overhead: 151 MB measured for 2 x 64 walkers x 5000 steps of 20 parameters
    size = 8.0 * args.walkers * args.ensembles * args.max_steps * (n_free + 10)
    if size > CHECKPOINT_MAX_BYTES:
        raise ParameterError(
            f"--walkers {args.walkers} x --ensembles {args.ensembles} x --max-steps {args.max_steps}: the checkpoint "
            f"could grow to {size / 2**30:.0f} GB (more than {CHECKPOINT_MAX_BYTES / 2**30:.0f} GB); give fewer"
        )


def parse_case(text: str) -> int:
    """argparse type for ``--case``: 1-7."""
    from bayespelvis.model.cases import get_case

    try:
        return get_case(text).number
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def case_for_model(number: int | None, model: PelvisModel) -> Any:
    """The paper's case ``number`` (default 7) when the model has the parameters it sets, else None.

    A model without ``f_k, f_c`` (a beam) takes its own values when ``--case`` is left out; an explicit
    ``--case`` for it is a ``ParameterError`` naming what the case sets.
    """
    from bayespelvis.model.cases import get_case

    case = get_case(7 if number is None else number)
    if set(case.settings) <= set(model.parameters.names):
        return case
    if number is not None:
        raise ParameterError(
            f"--case {number} sets {sorted(case.settings)}, which model {model.spec.name!r} does not have "
            "(leave --case out: the model's own values, or --specimen/--set)"
        )
    return None


#: Options naming files a command reads (``args`` attribute -> option), which no output may replace.
_INPUTS = {
    "data": "the recording",
    "model": "the model file (--model)",
    "start": "the start file (--start)",
    "truth": "the truth file (--truth)",
    "run_file": "the run file",
}


def output_path(text: str, option: str = "--out", args: argparse.Namespace | None = None) -> Path:
    """Check an output file before any work: its folder exists and is writable, it is not a device or folder, and
    (given the command's ``args``) it is none of the files the command reads.

    Returns
    -------
    Path
        The path as given (a writer later replaces it atomically, following a symbolic link).

    Raises
    ------
    ParameterError
        Naming the option and the value (:func:`bayespelvis.io.files.check_output_path`).
    """
    check_output_path(text, option)
    out = Path(text)
    for attr, what in _INPUTS.items():
        given = getattr(args, attr, None) if args is not None else None
        if given and out.exists() and Path(given).exists() and os.path.samefile(out, given):
            raise ParameterError(f"{option} {text!r} is {what} ({given!s}), which it reads: give another file")
    return out


def figure_path(text: str, option: str = "--plot") -> Path:
    """:func:`output_path` for a figure, whose extension must be a format matplotlib writes (png, pdf, svg, ...)."""
    p = output_path(text, option)
    fmt = p.suffix.lstrip(".").lower()
    if fmt not in _FIGURE_FORMATS:
        raise ParameterError(
            f"{option} {text!r}: format {fmt or '(none)'!r} is not one of {', '.join(_FIGURE_FORMATS)}"
        )
    return p


_FIGURE_FORMATS = ("eps", "jpeg", "jpg", "pdf", "pgf", "png", "ps", "raw", "rgba", "svg", "svgz", "tif", "tiff", "webp")


def print_json(obj: dict[str, Any]) -> None:
    """One JSON object on stdout (NumPy scalars converted)."""

    def default(o: Any) -> Any:
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        raise TypeError(f"not JSON serialisable: {type(o).__name__}")

    json.dump(obj, sys.stdout, default=default)
    sys.stdout.write("\n")


def mode_records(result: Any, exact: Any | None = None) -> list[dict[str, Any]]:
    """``modes`` list of the JSON conventions: SI units, damping as a fraction."""
    out = []
    idx = None
    if exact is not None:
        from bayespelvis.modal.tracking import pair_modes

        idx = pair_modes(result.poles, result.shapes, exact.upper, exact.shapes[:, : exact.n_modes]).index_b
    for r in range(result.n_modes):
        rec: dict[str, Any] = {
            "mode": r + 1,
            "frequency_hz": float(result.frequency_hz[r]),
            "damping_ratio": float(result.damping_ratio[r]),
            "iterations": int(result.iterations[r]),
            "converged": bool(result.converged[r]),
            "method": "fixed point",
        }
        if exact is not None and idx is not None:
            rec["exact_frequency_hz"] = float(exact.frequency_hz[idx[r]])
            rec["exact_damping_ratio"] = float(exact.damping_ratio[idx[r]])
        out.append(rec)
    return out


def exact_mode_records(model: PelvisModel, theta: Any) -> list[dict[str, Any]]:
    """``modes`` records of the exact poles (SI, damping as a fraction, ``method = "exact poles"``).

    For a model the fixed point (Eqs. 9-15) has no solution for but which has exact poles (a finite-element
    beam with a loss factor: frozen at a low mode, ``eta K / omega_r`` overdamps its high modes).
    """
    from bayespelvis.modal.exact import exact_poles

    ex = exact_poles(model, theta)
    return [
        {"mode": k + 1, "frequency_hz": float(f), "damping_ratio": float(z), "method": "exact poles"}
        for k, (f, z) in enumerate(zip(ex.frequency_hz, ex.damping_ratio, strict=True))
    ]


# --------------------------------------------------------------------------- free parameters and specimens


def add_version_options(parser: argparse.ArgumentParser) -> None:
    """``--version NAME`` (a version of the model file), ``--free a,b``, ``--fix name=value,...``."""
    parser.add_argument(
        "--version",
        metavar="NAME",
        help="free-parameter set of the model file (default: the file's default version; the paper's: A, B)",
    )
    parser.add_argument(
        "--free", metavar="A,B,...", help="free exactly these parameters (instead of a version of the file)"
    )
    parser.add_argument(
        "--fix",
        metavar="NAME=VALUE,...",
        help="hold these parameters at the given values (SI units) and take them out of the free set",
    )


def parse_assignments(text: str | None, model: PelvisModel, option: str) -> dict[str, float]:
    """``name=value,name=value`` -> {name: value}, names checked against the model, values finite."""
    if not text:
        return {}
    out: dict[str, float] = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ParameterError(f"{option} {text!r}: expected name=value pairs separated by commas, got {item!r}")
        if name not in model.parameters.names:
            raise ParameterError(f"{option}: {name!r} is not a parameter of the model; known: {model.parameters.names}")
        if name in out:
            raise ParameterError(f"{option} {text!r}: {name} is given twice")
        try:
            x = float(value)
        except ValueError:
            raise ParameterError(f"{option}: value {value!r} of {name} is not a number") from None
        if not np.isfinite(x):
            raise ParameterError(f"{option}: value {value!r} of {name} is not finite")
        kind = model.parameters.kinds[model.parameters.index(name)]
        lower, open_ = KIND_LOWER[kind]
        if x < lower or (open_ and x == lower):
            bound = f"> {lower:g}" if open_ else f">= {lower:g}"
            raise ParameterError(f"{option}: {name} is a {kind} and must be {bound}, got {x:g}")
        out[name] = x
    return out


def free_from_args(args: argparse.Namespace, model: PelvisModel) -> tuple[tuple[str, ...], dict[str, float], str]:
    """Free parameter names, held values and the version label from ``--version``/``--free``/``--fix``.

    Returns
    -------
    names : tuple of str
    fixed : dict of str to float
        Parameters held at a given value (the other non-free ones keep their nominal).
    label : str
        The version name, or ``"custom"`` when ``--free`` or ``--fix`` changed it.
    """
    if args.free is not None and args.version:
        raise ParameterError("give --version or --free, not both")
    if args.free is not None:
        given = [n.strip() for n in args.free.split(",") if n.strip()]
        if not given:
            raise ParameterError(f"--free {args.free!r}: names no parameter (e.g. --free m_sac,k_ph)")
        if len(set(given)) != len(given):
            twice = next(n for n in given if given.count(n) > 1)
            raise ParameterError(f"--free {args.free!r}: {twice} is given twice")
        names = model.free_parameters(given)
        label = "custom"
    else:
        names = model.free_parameters(args.version)
        label = model.default_version if args.version is None else args.version
    fixed = parse_assignments(args.fix, model, "--fix")
    if fixed:
        names = tuple(n for n in names if n not in fixed)
        label = "custom"
        if not names:
            raise ParameterError("--fix holds every free parameter: nothing left to fit")
    return names, fixed, label


def add_specimen_options(parser: argparse.ArgumentParser) -> None:
    """``--specimen SEED``, ``--spread S``, ``--set name=value,...`` for synthetic data."""
    parser.add_argument(
        "--specimen",
        type=int,
        metavar="SEED",
        help="draw the physical parameters of a specimen away from the nominal (seeded); default: the nominal",
    )
    parser.add_argument(
        "--spread", type=float, default=None, help="specimen: nominal x U(1 - spread, 1 + spread) (default 0.15)"
    )
    parser.add_argument(
        "--set",
        dest="set_values",
        metavar="NAME=VALUE,...",
        help="set parameters of the truth (SI units), e.g. a concealed sensor mass: --set m_sensor=0.004",
    )


def truth_from_args(args: argparse.Namespace, model: PelvisModel, case: Any) -> tuple[Any, dict[str, Any]]:
    """The true parameter vector of synthetic data: the case on a specimen (or the nominal), with ``--set``.

    ``case`` None: no case of Table 2 (a model without the paper's factors): the specimen or the nominal values.

    Returns
    -------
    theta : (n_param,) ndarray
    meta : dict
        Provenance: the case's settings, the specimen seed and spread (never the drawn values).
    """
    from bayespelvis.model.specimens import DEFAULT_SPREAD, draw_specimen

    meta: dict[str, Any] = {} if case is None else {"case": case.number, **case.settings}
    if args.spread is not None and args.specimen is None:
        raise ParameterError("--spread needs --specimen SEED")
    if args.specimen is not None and args.specimen < 0:
        raise ParameterError(f"--specimen {args.specimen}: must be >= 0")
    base = None
    if args.specimen is not None:
        spread = DEFAULT_SPREAD if args.spread is None else args.spread
        base = draw_specimen(model, np.random.default_rng(args.specimen), spread)
        meta.update({"specimen": args.specimen, "spread": spread})
    if case is None:
        theta = model.parameters.nominal.copy() if base is None else base
    else:
        theta = case.theta(model, base)
    values = parse_assignments(args.set_values, model, "--set")
    for name, value in values.items():
        theta[model.parameters.index(name)] = value
        if name in meta:  # a case's setting (f_k, f_c) set otherwise: the provenance says the value used
            meta[name] = value
    if values:
        meta["set"] = values
    return theta, meta
