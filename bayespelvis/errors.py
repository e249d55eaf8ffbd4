"""One exception family for bayespelvis.

Every error a user can cause (a bad model file, bad data, a bad argument) is a
subclass of :class:`BayespelvisError`, which is itself a :class:`ValueError`, so
``except ValueError`` keeps working for callers that do not know the package.
The message is one line and names the offending field or value; the CLI prints
it and exits with status 2.
"""

from __future__ import annotations

__all__ = [
    "BayespelvisError",
    "ConvergenceWarning",
    "DataError",
    "ModelError",
    "ParameterError",
    "SpectrumError",
    "first_line",
]


class BayespelvisError(ValueError):
    """Base class of every user-facing error of the package."""


class ModelError(BayespelvisError):
    """A model file or model description is invalid.

    The message starts with the dotted path of the first bad field in the file,
    e.g. ``geometry.springs.iliolumbar.ilium``.
    """


class SpectrumError(ModelError):
    """The model's values give no usable structure (fewer underdamped modes than dofs, FRFs beyond floating
    point): raised by the solvers, not by the file's parser, so the CLI names the values the user gave (``--set``,
    ``--fix``)."""


class DataError(BayespelvisError):
    """Measured or synthesized data (FRFs, frequency axes, files) are invalid."""


class ParameterError(BayespelvisError):
    """A parameter vector, a parameter name or a numerical option is invalid."""


class ConvergenceWarning(RuntimeWarning):
    """An iterative solver stopped before meeting its convergence test."""


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type name when empty), for one-line errors."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
