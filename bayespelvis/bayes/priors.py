"""Priors of the physical parameters, as declared in the model file.

Each parameter's prior (``[parameters.<name>.prior]`` in the model file) is one
of ``uniform(lower, upper)``, ``lognormal(median, sigma)`` (``sigma`` of the
natural log), ``normal(mean, sd)`` truncated to the physical support of the
parameter's kind (a mass, a stiffness, a factor, a delay >= 0) or
``halfnormal(scale)`` (a normal of mean 0 on ``[0, inf)``). The paper's model
uses uniform +-30 % about Table 1 for masses, stiffnesses and damping, wide
enough to hold the local minima of the paper's Fig. 12, and uniform [0, 2] for
its frequency factors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.spec import KIND_LOWER, Prior

__all__ = ["IndependentPrior", "model_prior"]

_SQRT2 = np.sqrt(2.0)


@dataclass(frozen=True)
class IndependentPrior:
    """Product of independent one-dimensional priors over named parameters (SI units).

    Attributes
    ----------
    names : tuple of str
    kinds : tuple of str
        ``"uniform"``, ``"lognormal"`` or ``"normal"`` per parameter.
    a, b : (n,) ndarray
        ``lower, upper`` (uniform), ``log(median), sigma`` (lognormal), ``mean, sd`` (normal).
    lower, upper : (n,) ndarray
        Support of each parameter (``-inf``/``inf`` where unbounded; factors >= 0).
    """

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]

    @property
    def size(self) -> int:
        """Number of parameters."""
        return len(self.names)

    def _check(self, theta: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(theta, dtype=float)
        if t.shape[-1:] != (self.size,):
            raise ParameterError(f"prior over {self.size} parameters got a vector of shape {t.shape}")
        return t

    def log_pdf(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Log density (sum over parameters), ``-inf`` outside the support.

        Parameters
        ----------
        theta : (..., n) array_like, SI units

        Returns
        -------
        (...) ndarray
        """
        t = self._check(theta)
        out = np.zeros(t.shape[:-1])
        inside = np.all((t >= self.lower) & (t <= self.upper), axis=-1)
        kinds = np.array(self.kinds)
        u = kinds == "uniform"
        if np.any(u):
            out -= np.sum(np.log(self.b[u] - self.a[u]))
        ln = kinds == "lognormal"
        if np.any(ln):
            with np.errstate(divide="ignore", invalid="ignore"):
                z = (np.log(t[..., ln]) - self.a[ln]) / self.b[ln]
                out += np.sum(-0.5 * z**2 - np.log(self.b[ln] * t[..., ln] * np.sqrt(2 * np.pi)), axis=-1)
        nm = kinds == "normal"
        if np.any(nm):
            z = (t[..., nm] - self.a[nm]) / self.b[nm]
            lo, hi = self._support_cdf(nm)  # truncated at the support (factors >= 0): normalised by the mass inside
            out += np.sum(-0.5 * z**2 - np.log(self.b[nm] * np.sqrt(2 * np.pi) * (hi - lo)), axis=-1)
        return np.where(inside, out, -np.inf)

    def sample(self, rng: np.random.Generator, size: int) -> NDArray[np.float64]:
        """Independent draws (size, n), SI units."""
        if not isinstance(rng, np.random.Generator):
            raise ParameterError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        return self.ppf(rng.random((size, self.size)))

    def ppf(self, q: ArrayLike) -> NDArray[np.float64]:
        """Quantile function per parameter (the prior transform of nested sampling).

        Parameters
        ----------
        q : (..., n) array_like in [0, 1]
        """
        u = self._check(q)
        out = np.empty_like(u)
        kinds = np.array(self.kinds)
        for kind in ("uniform", "lognormal", "normal"):
            k = kinds == kind
            if not np.any(k):
                continue
            a, b, x = self.a[k], self.b[k], u[..., k]
            if kind == "uniform":
                out[..., k] = a + (b - a) * x
            elif kind == "lognormal":
                out[..., k] = np.exp(a + b * _SQRT2 * special.erfinv(2 * x - 1))
            else:
                lo, hi = self._support_cdf(k)
                out[..., k] = a + b * _SQRT2 * special.erfinv(2 * (lo + (hi - lo) * x) - 1)
        return out

    def cdf(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Distribution function per parameter, the inverse of :meth:`ppf` (0 below the support, 1 above it).

        Parameters
        ----------
        theta : (..., n) array_like, SI units
        """
        t = self._check(theta)
        out = np.empty_like(t)
        kinds = np.array(self.kinds)
        for kind in ("uniform", "lognormal", "normal"):
            k = kinds == kind
            if not np.any(k):
                continue
            a, b, x = self.a[k], self.b[k], np.clip(t[..., k], self.lower[k], self.upper[k])
            if kind == "uniform":
                out[..., k] = (x - a) / (b - a)
            elif kind == "lognormal":
                with np.errstate(divide="ignore"):
                    out[..., k] = _normal_cdf((np.log(x) - a) / b)
            else:
                lo, hi = self._support_cdf(k)
                out[..., k] = (_normal_cdf((x - a) / b) - lo) / (hi - lo)
        return np.asarray(np.clip(out, 0.0, 1.0))

    def _support_cdf(self, k: NDArray[np.bool_]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The untruncated normal CDF at the support's bounds of the normal parameters ``k`` (their truncation)."""
        a, b = self.a[k], self.b[k]
        return _normal_cdf((self.lower[k] - a) / b), _normal_cdf((self.upper[k] - a) / b)

    def contains(self, theta: ArrayLike) -> NDArray[np.bool_]:
        """Whether points lie inside the support."""
        return np.asarray(np.isfinite(self.log_pdf(theta)))


def _normal_cdf(z: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(special.ndtr(z))  # no cancellation in the lower tail (1 + erf does cancel)


def model_prior(model: PelvisModel, names: Sequence[str] | None = None) -> IndependentPrior:
    """The prior of the model file for some (default all) parameters.

    Raises
    ------
    ModelError
        If a parameter has no prior in the model file.
    """
    names = tuple(model.parameters.names if names is None else names)
    model.parameters.indices(names)
    kinds, a, b, lo, hi = [], [], [], [], []
    for name in names:
        spec = model.spec.parameter(name)
        prior: Prior | None = spec.prior
        if prior is None:
            raise ModelError(f"parameters.{name}.prior: missing (needed for sampling)")
        p = prior.params
        floor = KIND_LOWER[spec.kind][0]
        if prior.distribution == "uniform":
            kinds.append("uniform")
            a.append(p["lower"])
            b.append(p["upper"])
            lo.append(p["lower"])
            hi.append(p["upper"])
        elif prior.distribution == "lognormal":
            kinds.append("lognormal")
            a.append(np.log(p["median"]))
            b.append(p["sigma"])
            lo.append(0.0)
            hi.append(np.inf)
        else:  # normal truncated to the kind's support; halfnormal = normal(0, scale) on [0, inf)
            kinds.append("normal")
            a.append(p["mean"] if prior.distribution == "normal" else 0.0)
            b.append(p["sd"] if prior.distribution == "normal" else p["scale"])
            lo.append(floor)
            hi.append(np.inf)
    return IndependentPrior(names, tuple(kinds), np.array(a), np.array(b), np.array(lo), np.array(hi))
