"""Options and helpers shared by the subcommands."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from bayespelvis.errors import ParameterError
from bayespelvis.model.assembly import PelvisModel, build_model
from bayespelvis.model.spec import load_model

__all__ = ["add_model_option", "mode_records", "model_from_args", "output_path", "parse_case", "print_json"]


def add_model_option(parser: argparse.ArgumentParser) -> None:
    """``--model FILE``: a model file instead of the embedded default."""
    parser.add_argument(
        "--model", metavar="FILE", help="model file (.toml or .json); default: the embedded models/pelvis.toml"
    )


def model_from_args(args: argparse.Namespace) -> PelvisModel:
    """The model of ``--model`` (or the default)."""
    return build_model(load_model(args.model))


def parse_case(text: str) -> int:
    """argparse type for ``--case``: 1-7."""
    from bayespelvis.model.cases import get_case

    try:
        return get_case(text).number
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def output_path(text: str) -> Path:
    """Check that an output file can be created (its folder exists)."""
    p = Path(text)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ParameterError(f"--out {text!r}: folder {str(parent)!r} does not exist")
    if p.is_dir():
        raise ParameterError(f"--out {text!r} is a folder, expected a file name")
    return p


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
        }
        if exact is not None and idx is not None:
            rec["exact_frequency_hz"] = float(exact.frequency_hz[idx[r]])
            rec["exact_damping_ratio"] = float(exact.damping_ratio[idx[r]])
        out.append(rec)
    return out
