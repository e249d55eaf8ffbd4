"""The ``bayespelvis`` command line: one module per subcommand, ``main`` in :mod:`bayespelvis.cli.main`.

:func:`entry` is the console script: it imports :mod:`bayespelvis.cli.main` (NumPy, SciPy and every
subcommand, about a second) inside the interrupt handler, so that Ctrl-C while it loads exits with 130 and one
line, as it does during a command.
"""

from __future__ import annotations

import sys

__all__ = ["entry"]


def entry() -> int:
    """The ``bayespelvis`` console script: :func:`bayespelvis.cli.main.main`, interrupts included."""
    try:
        from bayespelvis.cli.main import main

        return main()
    except KeyboardInterrupt:
        print("bayespelvis: interrupted", file=sys.stderr)
        return 130
