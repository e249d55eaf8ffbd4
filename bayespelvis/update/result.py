"""Result objects of the updating searches (frozen dataclasses).

:class:`Trial` is one start (where it came from, its screening fit if any,
whether it was accepted, its full fit); :class:`Optimum` is one distinct end
point (a local minimum of Eq. 6) with the trials that reached it;
:class:`UpdateResult` is what :func:`~bayespelvis.update.search.fit`,
:func:`~bayespelvis.update.search.global_search` and
:func:`~bayespelvis.update.paper.paper_procedure` return: the best optimum with
its residuals and Jacobian, every distinct optimum, and the trial log.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bayespelvis.update.local import LocalFit

__all__ = ["Optimum", "Trial", "UpdateResult"]


@dataclass(frozen=True)
class Trial:
    """One start of a search.

    Attributes
    ----------
    index : int
        0-based position in the log.
    origin : str
        ``"equation-error"``, ``"latin-hypercube"``, ``"random"`` (paper) or ``"given"``.
    x0 : (n_free,) ndarray
        Start, dimensionless.
    screening : LocalFit or None
        The cheap fit on the screening grid (paper's procedure).
    accepted : bool or None
        Whether the screening met the acceptance criterion (None: no screening).
    full : LocalFit or None
        The fit on the full grid (None when the screening was not accepted).
    """

    index: int
    origin: str
    x0: NDArray[np.float64]
    screening: LocalFit | None
    accepted: bool | None
    full: LocalFit | None

    @property
    def local_fits(self) -> int:
        """Number of local fits made for this start (0-2)."""
        return int(self.screening is not None) + int(self.full is not None)


@dataclass(frozen=True)
class Optimum:
    """One distinct local minimum of Eq. 6.

    Attributes
    ----------
    theta : (n_param,) ndarray
        Full parameter vector, SI units.
    x : (n_free,) ndarray
        Free parameters, dimensionless.
    cost : float, (m/N)^2
        Eq. 6.
    trials : tuple of int
        Trials whose full fit ended here.
    converged : bool
        Whether at least one of those fits met its tolerances.
    """

    theta: NDArray[np.float64]
    x: NDArray[np.float64]
    cost: float
    trials: tuple[int, ...]
    converged: bool


@dataclass(frozen=True)
class UpdateResult:
    """The outcome of an updating search on one data set.

    Attributes
    ----------
    version : str
        ``"A"``, ``"B"`` or ``"custom"``.
    method : str
        ``"global"`` (:func:`~bayespelvis.update.search.global_search`) or ``"paper"``.
    names : tuple of str
        Free parameters.
    parameter_names : tuple of str
        Names of the entries of ``theta`` (the model's parameter space).
    theta : (n_param,) ndarray
        Best parameter vector found, SI units (all parameters, 20 by default).
    x : (n_free,) ndarray
        Its free parameters, dimensionless (``theta_free = scale * x``).
    scale : (n_free,) ndarray
        SI value of one dimensionless unit of each free parameter.
    cost : float, (m/N)^2
        Eq. 6 at ``theta`` on the full grid.
    residual_norm : float, m/N
        ``sqrt(cost)``.
    residuals : (n_res,) ndarray
        Weighted residuals ``r`` (dimensionless, ``cost = residual_scale^2 |r|^2``).
    jacobian : (n_res, n_free) ndarray
        ``dr/dx`` at ``theta`` (dimensionless); ``dr/dtheta = jacobian / scale``.
    residual_scale : float, m/N
    weights : (float, float)
        ``(a, b)`` of Eq. 6.
    noise_floor : float or None, (m/N)^2
        Expected Eq. 6 of the true parameters for the data's Eq. 8 noise,
        ``n_out n_freq (a + b) g^2 / 2``, when the data carry ``noise_g``.
    success : bool
        Whether a converged optimum was found (paper: a screening was accepted
        and its full fit converged).
    status : int
        Status of the best optimum's fit (``least_squares`` codes, -2: cost_tol).
    message : str
    optima : tuple of Optimum
        Every distinct end point, best first.
    trials : tuple of Trial
        The log, in order.
    n_local_fits : int
        Screening plus full fits.
    n_evaluations, n_jacobians : int
        Residual and Jacobian evaluations (all grids).
    wall_time : float, s
    threshold : float or None, (m/N)^2
        Screening acceptance threshold (paper's procedure).
    """

    version: str
    method: str
    names: tuple[str, ...]
    parameter_names: tuple[str, ...]
    theta: NDArray[np.float64]
    x: NDArray[np.float64]
    scale: NDArray[np.float64]
    cost: float
    residual_norm: float
    residuals: NDArray[np.float64]
    jacobian: NDArray[np.float64]
    residual_scale: float
    weights: tuple[float, float]
    noise_floor: float | None
    success: bool
    status: int
    message: str
    optima: tuple[Optimum, ...]
    trials: tuple[Trial, ...]
    n_local_fits: int
    n_evaluations: int
    n_jacobians: int
    wall_time: float
    threshold: float | None = None

    @property
    def jacobian_si(self) -> NDArray[np.float64]:
        """``dr/dtheta`` (n_res, n_free) per SI unit of each free parameter."""
        return np.asarray(self.jacobian / self.scale[None, :])

    @property
    def parameters(self) -> dict[str, float]:
        """Every parameter of ``theta`` by name, SI units."""
        return {n: float(v) for n, v in zip(self.parameter_names, self.theta, strict=True)}

    @property
    def free_parameters(self) -> dict[str, float]:
        """The free parameters by name, SI units."""
        return {n: float(v * s) for n, v, s in zip(self.names, self.x, self.scale, strict=True)}
