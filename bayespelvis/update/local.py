"""One local fit of Eq. 6: ``scipy.optimize.least_squares`` (trust-region reflective) with the analytic Jacobian.

The fit works in the deviation ``u = (x - x0) / step`` from the start ``x0``
(dimensionless parameters of :class:`~bayespelvis.update.cost.UpdateCost`), so
that ``least_squares``' first trust region has radius ``step`` (default 1 %
of nominal) instead of the norm of ``x0``: a first step of the size of the
parameters themselves would throw the start away.

Termination: ``least_squares``' relative tolerances ``ftol``, ``xtol``,
``gtol``, and optionally the paper's absolute tolerance on the cost (Section
3.3.2: the fit stops when an accepted step lowers ``J`` by less than
``cost_tol``, 1e-17 in (m/N)^2).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import OptimizeResult, least_squares

from bayespelvis.errors import ParameterError
from bayespelvis.update.cost import UpdateCost

__all__ = ["PAPER_COST_TOL", "LocalFit", "local_fit"]

#: Section 3.3.2: termination tolerance on the cost function, (m/N)^2.
PAPER_COST_TOL = 1e-17

_STATUS = {
    -2: "stopped by cost_tol (decrease of the cost) or stop_below (cost below a threshold)",
    -1: "improper input parameters",
    0: "the maximum number of function evaluations was exceeded",
    1: "gtol termination condition is satisfied",
    2: "ftol termination condition is satisfied",
    3: "xtol termination condition is satisfied",
    4: "both ftol and xtol termination conditions are satisfied",
}


@dataclass(frozen=True)
class LocalFit:
    """Result of one local fit.

    Attributes
    ----------
    x0, x : (n_free,) ndarray
        Start and end, dimensionless (``theta = scale * x`` for the free parameters).
    theta : (n_param,) ndarray
        End as a full parameter vector, SI units.
    cost0, cost : float, (m/N)^2
        Eq. 6 at start and end.
    nfev, njev : int
        Residual and Jacobian evaluations.
    status : int
        ``least_squares`` status; ``-2`` when ``cost_tol`` stopped it.
    message : str
    success : bool
        ``status`` is not 0 (evaluation budget exhausted) nor -1.
    optimality : float
        Infinity norm of the bound-scaled gradient of ``||r||^2 / 2`` at the end (dimensionless).
    wall_time : float, s
    grid_lines : int
        Number of frequency lines of the cost.
    """

    x0: NDArray[np.float64]
    x: NDArray[np.float64]
    theta: NDArray[np.float64]
    cost0: float
    cost: float
    nfev: int
    njev: int
    status: int
    message: str
    success: bool
    optimality: float
    wall_time: float
    grid_lines: int


def local_fit(
    cost: UpdateCost,
    x0: ArrayLike,
    *,
    step: float = 0.01,
    max_nfev: int = 400,
    ftol: float = 1e-12,
    xtol: float = 1e-12,
    gtol: float = 1e-12,
    cost_tol: float | None = None,
    stop_below: float | None = None,
) -> LocalFit:
    """Minimise Eq. 6 from one start.

    Parameters
    ----------
    cost : UpdateCost
    x0 : (n_free,) array_like
        Start, dimensionless; moved strictly inside the bounds.
    step : float
        Radius of the first trust region (dimensionless, i.e. relative to nominal).
    max_nfev : int
        Budget of residual evaluations.
    ftol, xtol, gtol : float
        ``least_squares`` tolerances (relative change of cost, of ``x``; scaled gradient).
    cost_tol : float, optional, (m/N)^2
        Stop when an accepted step lowers Eq. 6 by less than this (paper: 1e-17).
    stop_below : float, optional, (m/N)^2
        Stop as soon as Eq. 6 falls below this (a screening that only has to decide acceptance).

    Returns
    -------
    LocalFit
    """
    if not (np.isfinite(step) and step > 0):
        raise ParameterError(f"step must be a positive number, got {step}")
    if not (isinstance(max_nfev, int) and max_nfev >= 1):
        raise ParameterError(f"max_nfev must be a positive integer, got {max_nfev!r}")
    for name, tol in (("ftol", ftol), ("xtol", xtol), ("gtol", gtol)):
        if not (np.isfinite(tol) and tol >= 0):
            raise ParameterError(f"{name} must be a number >= 0, got {tol}")
    if cost_tol is not None and not (np.isfinite(cost_tol) and cost_tol > 0):
        raise ParameterError(f"cost_tol must be a positive number, got {cost_tol}")
    if stop_below is not None and not (np.isfinite(stop_below) and stop_below > 0):
        raise ParameterError(f"stop_below must be a positive number, got {stop_below}")
    start = cost.clip(np.asarray(x0, dtype=float))
    if start.shape != (cost.n_free,):
        raise ParameterError(f"x0 has shape {start.shape}, expected ({cost.n_free},)")
    t0 = time.perf_counter()
    nfev0, njev0 = cost.n_evaluations, cost.n_jacobians
    cost_start = cost.cost(start)
    s2 = cost.residual_scale**2
    previous = [2.0 * 0.5 * cost_start / s2]  # ||r||^2

    def fun(u: NDArray[np.float64]) -> NDArray[np.float64]:
        return cost.residuals(start + step * u)

    jac_buffer = np.empty((cost.n_residuals, cost.n_free))

    def jac(u: NDArray[np.float64]) -> NDArray[np.float64]:
        # least_squares keeps one Jacobian until it asks for the next: one array serves every call
        out = cost.residuals_jacobian(start + step * u, out=jac_buffer)[1]
        out *= step
        return out

    def callback(intermediate_result: OptimizeResult) -> None:
        rr = 2.0 * float(intermediate_result.cost)
        if cost_tol is not None and previous[0] - rr < cost_tol / s2:
            raise StopIteration
        if stop_below is not None and rr * s2 < stop_below:
            raise StopIteration
        previous[0] = rr

    res = least_squares(
        fun,
        np.zeros(cost.n_free),
        jac=jac,
        bounds=((cost.lower - start) / step, (cost.upper - start) / step),
        method="trf",
        x_scale=1.0,
        ftol=ftol or None,
        xtol=xtol or None,
        gtol=gtol or None,
        max_nfev=max_nfev,
        callback=callback if (cost_tol is not None or stop_below is not None) else None,
    )
    x = start + step * res.x
    status = int(res.status)
    return LocalFit(
        x0=start,
        x=x,
        theta=cost.theta(x),
        cost0=cost_start,
        cost=float(2.0 * res.cost * s2),
        nfev=cost.n_evaluations - nfev0,
        njev=cost.n_jacobians - njev0,
        status=status,
        message=_STATUS.get(status, str(res.message)),
        success=status not in (0, -1),
        optimality=float(res.optimality) / step,
        wall_time=time.perf_counter() - t0,
        grid_lines=int(cost.data.frequency_hz.size),
    )
