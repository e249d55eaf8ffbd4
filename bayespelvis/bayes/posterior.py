"""The posterior ``p(theta | D) ~ p(D | theta) p(theta)`` in scaled coordinates, its mode and Laplace approximation.

The sampler works in dimensionless coordinates ``x = theta / scale`` with
``scale`` the nominal value of each physical parameter and 1 for the factors
``f_k, f_c`` (whose nominal value may be 0). The MAP is found by
``scipy.optimize.least_squares`` on the whitened residuals with the analytic
Jacobian (:func:`~bayespelvis.frf.derivatives.frf_jacobian`) inside the prior
support; the Laplace approximation ``Sigma = (J^T J)^-1`` (Gauss-Newton
Hessian of the negative log-likelihood; the uniform priors are flat) seeds the
walkers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.priors import IndependentPrior, model_prior
from bayespelvis.errors import ParameterError
from bayespelvis.frf.derivatives import frf_jacobian
from bayespelvis.model.scales import parameter_scale

__all__ = ["MapResult", "Posterior", "find_map"]


@dataclass(frozen=True)
class Posterior:
    """Log posterior density over the free parameters of a likelihood, in scaled coordinates.

    Parameters
    ----------
    likelihood : FRFLikelihood
    prior : IndependentPrior, optional
        Over ``likelihood.free`` (default: the model file's priors).
    """

    likelihood: FRFLikelihood
    prior: IndependentPrior | None = None
    scale: NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        lik = self.likelihood
        prior = model_prior(lik.model, lik.free) if self.prior is None else self.prior
        if prior.names != lik.free:
            raise ParameterError(f"prior is over {prior.names}, the likelihood's free parameters are {lik.free}")
        scale = np.array([parameter_scale(lik.model, n)[0] for n in lik.free])
        object.__setattr__(self, "prior", prior)
        object.__setattr__(self, "scale", scale)

    @property
    def names(self) -> tuple[str, ...]:
        """Free parameter names."""
        return self.likelihood.free

    @property
    def ndim(self) -> int:
        """Number of free parameters."""
        return len(self.likelihood.free)

    def to_theta(self, x: ArrayLike) -> NDArray[np.float64]:
        """Physical values (SI) of scaled coordinates."""
        return np.asarray(x, dtype=float) * self.scale

    def to_x(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Scaled coordinates of physical values."""
        return np.asarray(theta, dtype=float) / self.scale

    def log_prob(self, x: ArrayLike) -> NDArray[np.float64]:
        """Log posterior (unnormalised) at scaled points (n,) or (n_batch, n); ``-inf`` outside the prior.

        Raises
        ------
        ParameterError
            If the likelihood is NaN at a point inside the prior support (a model
            or data defect, never silently turned into -inf).
        """
        xb = np.atleast_2d(np.asarray(x, dtype=float))
        theta = self.to_theta(xb)
        assert self.prior is not None
        lp = self.prior.log_pdf(theta)
        inside = np.isfinite(lp)
        if np.any(inside):
            ll = self.likelihood(theta[inside])
            if np.any(np.isnan(ll)):
                bad = theta[inside][np.flatnonzero(np.isnan(ll))[0]]
                raise ParameterError(
                    "log-likelihood is NaN at "
                    + ", ".join(f"{n}={v:.6g}" for n, v in zip(self.names, bad, strict=True))
                )
            lp[inside] += ll
        return lp if np.ndim(x) == 2 else lp[0]

    def __call__(self, x: ArrayLike) -> NDArray[np.float64]:
        return self.log_prob(x)


@dataclass(frozen=True)
class MapResult:
    """Maximum a posteriori point and its Laplace approximation.

    Attributes
    ----------
    x : (n,) ndarray
        Scaled coordinates of the MAP.
    theta : (n,) ndarray, SI
    log_prob : float
    covariance : (n, n) ndarray
        Laplace covariance in scaled coordinates.
    success : bool
    message : str
    n_evaluations : int
    """

    x: NDArray[np.float64]
    theta: NDArray[np.float64]
    log_prob: float
    covariance: NDArray[np.float64]
    success: bool
    message: str
    n_evaluations: int

    @property
    def sd(self) -> NDArray[np.float64]:
        """Laplace standard deviations, scaled coordinates."""
        return np.sqrt(np.diag(self.covariance))


def _whitened_jacobian(post: Posterior, theta: NDArray[np.float64]) -> NDArray[np.float64]:
    lik = post.likelihood
    full = lik.full(theta)
    _, dh = frf_jacobian(lik.model, full, lik.omega, parameters=lik.free)
    dh = dh[:, lik.rows, :]
    re, im = dh.real, dh.imag
    if lik.noise == "eq6":
        im = im * np.sqrt(10.0)
    jac = np.concatenate([re.reshape(len(lik.free), -1), im.reshape(len(lik.free), -1)], axis=1).T
    if lik.noise in ("gaussian", "eq8"):
        per_line = lik.noise_amplitude / np.sqrt(2.0)  # g is known for these
    else:
        per_line = lik.line_scale  # the units of the noise kind, as whitened_residuals
    if per_line is not None:  # rows: (re, im) x outputs x lines, lines fastest
        jac = jac / np.tile(per_line, 2 * lik.rows.size)[:, None]
    return jac * post.scale[None, :]


# Relative round-off of the Gaussian cost near its minimum (measured ~2e-10 on the screening grid, case 7).
_COST_ROUNDOFF = 1e-8


def _gauss_newton_polish(
    posterior: Posterior,
    x: NDArray[np.float64],
    cost: float,
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    max_steps: int = 8,
) -> tuple[NDArray[np.float64], float]:
    """Full Gauss-Newton steps from the trust-region end point, while they stay inside the box and lower the cost.

    The trust-region solver stops on ``xtol`` once its radius has shrunk, which
    can leave the end point ~1e-2 posterior SD short of the stationary point
    along correlated directions; a few undamped steps finish the job to
    round-off, so that the MAP (and the Laplace evidence built on it) does not
    depend on the start.

    Close to the optimum the cost itself is known only to its round-off (the FRFs
    to ~1e-12 of their peak, i.e. ~1e-7 of the noise SD per residual, ~1e-7 in a
    cost of ~300), while the Gauss-Newton step is known far better. A step whose
    predicted decrease lies below that level is therefore accepted without the
    cost test as long as the steps keep shrinking (the iteration contracts) and
    the cost does not rise by more than that round-off.
    """
    lik = posterior.likelihood
    previous = np.inf
    for _ in range(max_steps):
        r = lik.whitened_residuals(posterior.to_theta(x))
        jac = _whitened_jacobian(posterior, posterior.to_theta(x))
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        moved = float(np.linalg.norm(jac @ step))  # change of the fit, in noise SDs
        trial = x + step
        if np.any(trial < lo) or np.any(trial > hi):
            break
        r_trial = lik.whitened_residuals(posterior.to_theta(trial))
        cost_trial = 0.5 * float(r_trial @ r_trial)
        roundoff = _COST_ROUNDOFF * max(1.0, cost)
        below_roundoff = 0.5 * moved**2 < roundoff and moved < previous and cost_trial <= cost + roundoff
        if not (cost_trial < cost or below_roundoff):
            break
        x, cost, previous = trial, cost_trial, moved
        if moved < 1e-6:  # the step moved the fit by < 1e-6 noise SD (round-off leaves ~4e-7)
            break
    return x, cost


def find_map(posterior: Posterior, start: ArrayLike, max_nfev: int = 200) -> MapResult:
    """Local MAP search (Gauss-Newton trust region) from ``start`` (SI values of the free parameters).

    With the flat priors of the model file, the MAP is the least-squares optimum
    inside the prior box. For ``"eq8"`` the Gaussian least-squares optimum is
    returned (a good start; the exact density is not a sum of squares).

    Raises
    ------
    ParameterError
        If ``start`` lies outside the prior support.
    """
    theta0 = np.asarray(start, dtype=float)
    if theta0.shape != (posterior.ndim,):
        raise ParameterError(f"start has shape {theta0.shape}, expected ({posterior.ndim},)")
    assert posterior.prior is not None
    if not posterior.prior.contains(theta0):
        outside = [
            f"{n}={v:.6g} not in [{lo:.6g}, {hi:.6g}]"
            for n, v, lo, hi in zip(posterior.names, theta0, posterior.prior.lower, posterior.prior.upper, strict=True)
            if not lo <= v <= hi
        ]
        raise ParameterError(f"start point lies outside the prior: {'; '.join(outside)}")
    lo = posterior.to_x(posterior.prior.lower)
    hi = posterior.to_x(posterior.prior.upper)
    x0 = np.clip(posterior.to_x(theta0), lo, hi)
    lik = posterior.likelihood
    sol = least_squares(
        lambda x: lik.whitened_residuals(posterior.to_theta(x)),
        x0,
        jac=lambda x: _whitened_jacobian(posterior, posterior.to_theta(x)),
        bounds=(lo, hi),
        method="trf",
        x_scale="jac",
        xtol=1e-14,
        ftol=1e-14,
        gtol=1e-14,
        max_nfev=max_nfev,
    )
    x_map, cost = _gauss_newton_polish(posterior, sol.x, float(sol.cost), lo, hi)
    jac = _whitened_jacobian(posterior, posterior.to_theta(x_map))
    cov = np.linalg.pinv(jac.T @ jac)
    if lik.noise in ("jeffreys", "eq6"):
        cov *= 2.0 * cost / lik.n_real  # plug-in variance of the marginalised scale
    return MapResult(
        x=x_map,
        theta=posterior.to_theta(x_map),
        log_prob=float(posterior.log_prob(x_map)),
        covariance=0.5 * (cov + cov.T),
        success=bool(sol.success),
        message=str(sol.message),
        n_evaluations=int(sol.nfev),
    )
