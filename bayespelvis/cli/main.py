"""Entry point of the ``bayespelvis`` command.

Every user error (bad argument, bad model or data file) prints one line
``bayespelvis: error: ...`` on stderr and exits with status 2; an interrupt exits
with 130 without a traceback. A command runs under the package's BLAS thread
policy (:mod:`bayespelvis._threads`: one thread for the small-matrix hot loops,
unless the user set ``OPENBLAS_NUM_THREADS`` or ``OMP_NUM_THREADS``), so a command
typed in a shell is as fast as one run through ``make``. Notices of the library
(e.g. "resumed checkpoint ... at step N") go to stderr as
``bayespelvis <command>: ...`` lines.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any, NoReturn

import numpy as np

from bayespelvis import __version__
from bayespelvis._threads import blas_threads
from bayespelvis.cli import demo, diagnose, identify, modes, report, sample, simulate, study, update
from bayespelvis.errors import BayespelvisError, SpectrumError, first_line

__all__ = ["build_parser", "main"]


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with all subcommands."""
    parser = _Parser(prog="bayespelvis", description="System identification of the frequency-dependent pelvis model.")
    parser.add_argument("--version", action="version", version=f"bayespelvis {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for module in (demo, simulate, modes, identify, update, sample, report, study, diagnose):
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    with blas_threads(children=True), _notices(args.command):
        return _run(args)


@contextmanager
def _notices(command: str) -> Iterator[None]:
    """One-line notices on stderr for the command's duration.

    INFO records of the ``bayespelvis`` loggers as ``bayespelvis CMD: ...`` and
    warnings (shown per the warning filters) as ``bayespelvis CMD: warning: ...``,
    instead of Python's two-line ``file:line: Category: message`` form.
    """
    logger = logging.getLogger("bayespelvis")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"bayespelvis {command}: %(message)s"))
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    show = warnings.showwarning

    def one_line(message: Warning | str, *args: Any, **kwargs: Any) -> None:
        text = first_line(message) if isinstance(message, BaseException) else str(message).strip()
        print(f"bayespelvis {command}: warning: {text}", file=sys.stderr)

    warnings.showwarning = one_line
    try:
        yield
    finally:
        warnings.showwarning = show
        logger.removeHandler(handler)
        logger.setLevel(level)


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.run(args))
    except SpectrumError as exc:  # the values give no structure of the model's kind: name those the user gave
        given = _given(args)
        if given is None:
            at = ""
        elif args.command in _EVALUATES_THE_VALUES_GIVEN:
            at = f" at {given}: check those values"
        else:  # at a fit's values, with those the user held or started from
            at = f" (at the fit's values, with {given})"
        print(f"bayespelvis {args.command}: error: {first_line(exc)}{at}", file=sys.stderr)
        return 2
    except BayespelvisError as exc:
        print(f"bayespelvis {args.command}: error: {first_line(exc)}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader of our output went away (e.g. `| head`): stop quietly
        sys.stdout = open(os.devnull, "w")
        return 0
    except OSError as exc:
        where = f": {exc.filename}" if exc.filename else ""
        print(f"bayespelvis {args.command}: error: {exc.strerror or first_line(exc)}{where}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"bayespelvis {args.command}: error: out of memory (reduce the sizes given)", file=sys.stderr)
        return 2
    except np.linalg.LinAlgError as exc:
        # a matrix of the model singular or not finite: extreme values in the model file, --set or --fix
        print(f"bayespelvis {args.command}: error: {_numerical(args, exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"bayespelvis {args.command}: interrupted", file=sys.stderr)
        return 130


#: Commands whose model is evaluated at the values the user gave (not at a fit's): a SpectrumError is theirs.
_EVALUATES_THE_VALUES_GIVEN = ("simulate", "modes", "demo")


def _numerical(args: argparse.Namespace, exc: Exception) -> str:
    """One line for a linear-algebra failure, naming the values the user gave that can cause it."""
    where = _given(args) or "the model file's values"
    return f"the model's matrices are singular or not finite ({first_line(exc)}) at {where}: check those values"


def _given(args: argparse.Namespace) -> str | None:
    """The values the user gave that set the model's matrices (``--set``, ``--fix``, ``--model``), if any."""
    given = [
        f"{opt} {v}"
        for opt, v in (("--set", getattr(args, "set_values", None)), ("--fix", getattr(args, "fix", None)))
        if v
    ]
    model = getattr(args, "model", None)
    return ", ".join(given + ([f"--model {model}"] if model else [])) or None


if __name__ == "__main__":
    sys.exit(main())
