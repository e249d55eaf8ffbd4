"""Entry point of the ``bayespelvis`` command.

Every user error (bad argument, bad model or data file) prints one line
``bayespelvis: error: ...`` on stderr and exits with status 2; an interrupt exits
with 130 without a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from bayespelvis import __version__
from bayespelvis.cli import demo, identify, modes, report, sample, simulate, study, update
from bayespelvis.errors import BayespelvisError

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
    for module in (demo, simulate, modes, identify, update, sample, report, study):
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args))
    except BayespelvisError as exc:
        print(f"bayespelvis {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader of our output went away (e.g. `| head`): stop quietly
        sys.stdout = open(os.devnull, "w")
        return 0
    except OSError as exc:
        print(
            f"bayespelvis {args.command}: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print(f"bayespelvis {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
