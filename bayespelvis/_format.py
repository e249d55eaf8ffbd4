"""Numbers for people: a value written with the digits its uncertainty supports (reports, command output)."""

from __future__ import annotations

import numpy as np

__all__ = ["format_sd", "format_with_sd"]


def _decimals(sd: float) -> int:
    """Decimal places that show two significant digits of ``sd`` (negative: round to tens, hundreds, ...)."""
    return int(1 - np.floor(np.log10(sd)))


def format_with_sd(value: float, sd: float) -> str:
    """``value`` with the digits its SD supports: two significant digits of ``sd``.

    ``format_with_sd(123596.16, 334.2)`` is ``"123600"``, ``format_with_sd(0.53411984, 8.2e-5)``
    ``"0.534120"``; values below 1e-3 or from 1e6 in magnitude are written with an exponent
    (``format_with_sd(1.2345678e-7, 1.1e-9)`` is ``"1.235e-07"``). A zero or non-finite SD gives
    6 significant digits.
    """
    if not (np.isfinite(sd) and sd > 0) or not np.isfinite(value):
        return f"{value:.6g}"
    mag = abs(value)
    if mag != 0 and (mag < 1e-3 or mag >= 1e6):
        digits = max(0, int(np.floor(np.log10(mag))) - int(np.floor(np.log10(sd))) + 1)
        return f"{value:.{digits}e}"
    dec = _decimals(sd)
    if dec <= 0:
        return f"{round(value, dec):.0f}"
    return f"{value:.{dec}f}"


def format_sd(sd: float) -> str:
    """The SD to two significant digits (``330``, ``4.0``, ``0.0081``, ``8.2e-05``)."""
    return format_with_sd(sd, sd) if np.isfinite(sd) and sd > 0 else f"{sd:g}"
