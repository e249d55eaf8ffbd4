"""Mode hops: starts of a local fit with some of the model's modes moved to frequencies the recording shows.

Where modes are sharp (damping ratios of 0.01-0.1 %, half-power bandwidths below 1 Hz), Eq. 6 as a function of
one mode's frequency is flat more than a few bandwidths away from the recording's peak, with a local minimum
wherever that frequency crosses a noise peak: a fit whose mode stopped 3-10 % off (at 40 x the paper's noise,
`docs/diagnose.md`) cannot reach its peak by local steps. A hop moves the modes first, in the parameters: the
smallest change ``x - x_0`` (dimensionless, relative to the nominal values) that puts the chosen modes ``r`` at
their target frequencies (a mode to be held is chosen with its own frequency as target; the others are free),

    min_x  sum_r (ln f_r(x) - ln f_r*)^2 / tol^2 + ||x - x_0||^2,      tol = 1e-3 (0.1 % in frequency),

and the local fit of Eq. 6 starts there; the hop is kept only when that fit beats the start (the caller's rule).
The modes are the exact poles of Eq. 1 (:func:`~bayespelvis.modal.exact.exact_poles`) for a polynomial model and
the fixed point of Eqs. 9-15 otherwise.

The targets come from the recording: the poles PolyMAX identifies (paired with the model's modes by frequency,
:func:`pair_frequencies`) and the peaks of the fit's residual power
(:func:`~bayespelvis.identify.diagnostics.residual_peaks`).
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares, linear_sum_assignment

from bayespelvis.errors import ConvergenceWarning, ModelError, ParameterError
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.update.cost import UpdateCost

__all__ = ["mode_frequencies", "move_modes", "pair_frequencies"]

#: Relative frequency tolerance of a hop's targets (the ``tol`` of the module docstring).
_TOL = 1e-3


def mode_frequencies(model: PelvisModel, theta: ArrayLike) -> NDArray[np.float64]:
    """Natural frequencies ``|s_r| / 2 pi`` of the model's modes in ascending order (n_modes,), Hz.

    Raises
    ------
    ModelError
        If the modes cannot be computed (overdamped modes, a fixed point that does not converge).
    """
    from bayespelvis.modal.exact import exact_poles
    from bayespelvis.modal.fixed_point import fixed_point_modes

    if model.polynomial:
        poles = exact_poles(model, theta).upper
    else:
        with warnings.catch_warnings():  # a mode that does not converge is raised below, once
            warnings.simplefilter("ignore", ConvergenceWarning)
            fp = fixed_point_modes(model, theta)
        if not np.all(fp.converged):
            raise ModelError(
                f"the fixed point (Eqs. 9-15) did not converge for modes {np.flatnonzero(~fp.converged) + 1}"
            )
        poles = fp.poles
    return np.sort(np.abs(poles) / (2.0 * np.pi))


def move_modes(
    cost: UpdateCost, x0: ArrayLike, modes: ArrayLike, target_hz: ArrayLike, max_nfev: int = 15
) -> NDArray[np.float64]:
    """The smallest change of ``x0`` that puts modes ``modes`` at ``target_hz`` (module docstring).

    Parameters
    ----------
    cost : UpdateCost
        Gives the model, the free parameters, their dimensionless scale and bounds.
    x0 : (n_free,) array_like
        Start, dimensionless.
    modes : (k,) array_like of int
        Indices of the modes (ascending frequency) that have targets.
    target_hz : (k,) array_like
        Their target frequencies, Hz, positive.
    max_nfev : int
        Iterations of ``least_squares`` (finite-difference Jacobians of the modes, one modal solve per free
        parameter each).

    Returns
    -------
    (n_free,) ndarray
        Dimensionless values inside the bounds.
    """
    x0 = cost.clip(np.asarray(x0, dtype=float))
    idx = np.asarray(modes, dtype=int)
    target = np.asarray(target_hz, dtype=float)
    if idx.shape != target.shape or idx.ndim != 1:
        raise ParameterError(f"modes {idx.shape} and target_hz {target.shape} must be two vectors of one length")
    if not np.all(np.isfinite(target) & (target > 0)):
        raise ParameterError(f"target frequencies must be positive, got {target}")
    lo, hi = cost.bounds
    fail = np.full(idx.size + x0.size, 1e3)

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        try:
            f = mode_frequencies(cost.model, cost.theta(np.clip(x, lo, hi)))
        except (ValueError, FloatingPointError):  # the package's errors and LinAlgError are ValueErrors
            return fail
        if f.size <= idx.max(initial=-1) or not np.all(np.isfinite(f) & (f > 0)):
            return fail
        return np.concatenate([np.log(f[idx] / target) / _TOL, x - x0])

    return np.asarray(least_squares(residuals, x0, bounds=(lo, hi), x_scale="jac", max_nfev=max_nfev).x)


def pair_frequencies(
    model_hz: ArrayLike, identified_hz: ArrayLike, max_log_ratio: float = 0.1
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Pair the model's modes with identified poles one to one, by the least total ``|ln(f_model / f_identified)|``.

    Pairs further apart than ``max_log_ratio`` (0.1: about 10 %) are dropped, and frequencies that are not positive
    are left unpaired.

    Returns
    -------
    model_idx, identified_idx : (k,) ndarray of int
    """
    fm = np.asarray(model_hz, dtype=float)
    fi = np.asarray(identified_hz, dtype=float)
    mi, ii = np.flatnonzero(np.isfinite(fm) & (fm > 0)), np.flatnonzero(np.isfinite(fi) & (fi > 0))
    if mi.size == 0 or ii.size == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    dist = np.abs(np.log(fm[mi, None] / fi[None, ii]))
    rows, cols = linear_sum_assignment(dist)
    keep = dist[rows, cols] <= max_log_ratio
    return mi[rows[keep]].astype(np.intp), ii[cols[keep]].astype(np.intp)
