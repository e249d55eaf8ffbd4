"""Output laws on computed FRFs: ``H_out = F(omega; q) H`` and its chain rule.

The structural receptances ``H = T Z^-1 b`` of every route
(:mod:`bayespelvis.frf.synthesis`, :mod:`bayespelvis.frf.modal_route`) pass
through :func:`apply_output_laws`; the derivatives
(:func:`bayespelvis.frf.derivatives.frf_jacobian`, the updating kernel) through
:func:`output_law_jacobian`:

    dH_out/dp = F dH/dp (structural p),   dH_out/dq = (dF/dq) H (output-law q).

A model without output laws passes through untouched (no copy).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from bayespelvis.model.assembly import PelvisModel

__all__ = ["apply_output_laws", "output_factor", "output_law_jacobian"]


def output_factor(
    model: PelvisModel, theta: NDArray[np.float64], omega: NDArray[np.float64], rows: Sequence[int] | None = None
) -> NDArray[np.complex128] | None:
    """The product ``F`` of the output laws, (n_rows or 1, n_freq) or (n_batch, n_rows or 1, n_freq); None if none.

    Parameters
    ----------
    model : PelvisModel
    theta : (n_param,) or (n_batch, n_param) ndarray
        Validated full parameter vector(s).
    omega : (n_freq,) ndarray, rad/s
    rows : sequence of int, optional
        The output rows the FRFs hold (default all, in model order).
    """
    if not model.output_laws:
        return None
    law = model.output_law_values(theta)
    f: NDArray[np.complex128] | None = None
    for ol in model.output_laws:
        part = ol.factor(omega, law, model.n_out)
        f = part if f is None else f * part
    assert f is not None
    if rows is not None and f.shape[-2] != 1:
        f = f[..., np.asarray(rows, dtype=np.intp), :]
    return f


def apply_output_laws(
    model: PelvisModel,
    theta: NDArray[np.float64],
    omega: NDArray[np.float64],
    h: NDArray[np.complex128],
    rows: Sequence[int] | None = None,
) -> NDArray[np.complex128]:
    """``F H``: structural FRFs (n_rows, n_freq) or (n_batch, n_rows, n_freq) through the output laws."""
    f = output_factor(model, theta, omega, rows)
    return h if f is None else h * f


def output_law_jacobian(
    model: PelvisModel,
    theta: NDArray[np.float64],
    omega: NDArray[np.float64],
    h: NDArray[np.complex128],
    dh: NDArray[np.complex128],
    names: Sequence[str],
    rows: Sequence[int] | None = None,
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """FRFs and derivatives through the output laws (chain rule).

    Parameters
    ----------
    model : PelvisModel
    theta : (n_param,) ndarray
    omega : (n_freq,) ndarray, rad/s
    h : (n_rows, n_freq) complex ndarray
        Structural FRFs.
    dh : (n_p, n_rows, n_freq) complex ndarray
        Their derivatives by ``names`` (zero rows for output-law parameters).
    names : sequence of str
    rows : sequence of int, optional

    Returns
    -------
    h_out : (n_rows, n_freq) complex ndarray
    dh_out : (n_p, n_rows, n_freq) complex ndarray
    """
    f = output_factor(model, theta, omega, rows)
    if f is None:
        return h, dh
    dh_out = dh * f
    law = model.output_law_values(theta)
    sel = None if rows is None else np.asarray(rows, dtype=np.intp)
    for ol in model.output_laws:
        others: NDArray[np.complex128] | None = None
        for other in model.output_laws:
            if other is not ol:
                part = other.factor(omega, law, model.n_out)
                others = part if others is None else others * part
        for p in ol.parameters:
            if p not in names:
                continue
            d = ol.factor_derivative(omega, law, model.n_out, p)
            if others is not None:
                d = d * others
            if sel is not None and d.shape[-2] != 1:
                d = d[..., sel, :]
            dh_out[list(names).index(p)] += d * h
    return h * f, dh_out
