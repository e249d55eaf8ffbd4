"""The updating cost of Eqs. 6-7 as a residual vector for ``scipy.optimize.least_squares``.

Eq. 6, ``J(p) = sum_k sum_m a Re(ds_km)^2 + b Im(ds_km)^2`` with
``ds = alpha_syn(omega_k, m, p) - alpha_meas(omega_k, m)`` (Eq. 7), is an
unnormalised sum of squares in (m/N)^2, and the paper's thresholds (1e-13 for
screening, 1e-17 for termination) are absolute numbers on that scale. Here

    r = [sqrt(a) Re(ds), sqrt(b) Im(ds)] / s_r,     J = s_r^2 ||r||^2,

with ``s_r`` a fixed residual scale (default ``max |alpha_meas|``) so that the
optimiser works with numbers of order one; :meth:`UpdateCost.cost` returns
``J`` itself in (m/N)^2.

Parameters are dimensionless, ``x_i = theta_i / s_i``: ``s_i`` is the nominal
value (Table 1) for masses, stiffnesses and damping coefficients, and 1 for the
factors ``f_k``, ``f_c`` (nominal 0, so they are kept absolute). Version A
frees the 18 constant parameters with ``f_k = f_c = 0`` fixed; version B frees
all 20 (Section 3.3.1). Bounds keep the model physical: masses, stiffnesses
and damping coefficients within ``[1e-2, 1e2]`` times nominal, ``f_k, f_c`` in
``[0, 10]``.

When the model file's ``noise_kind`` is not receptance (noise of one amplitude in, e.g., accelerances),
every line's residual is weighted by ``w_k = s_min / s_k = (omega_k / omega_max)^p``
(:func:`~bayespelvis.frf.data.noise_line_scale`): Eq. 6 taken on the FRFs of that kind, divided by
``omega_max^p`` so that ``J`` stays in (m/N)^2 and equals the receptance cost at the highest line.

The analytic Jacobian comes from :class:`~bayespelvis.update.kernel.FRFKernel`
(the forward model's FRF derivatives on the data's grid); the FRF is cached so
that ``least_squares``' separate calls of ``fun`` and ``jac`` at one point
cost one evaluation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import FRFData, noise_line_scale
from bayespelvis.frf.grids import FrequencyGrid
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.scales import RELATIVE_KINDS, parameter_scale
from bayespelvis.update.kernel import FRFKernel, GeneralKernel, frf_kernel

__all__ = [
    "DEFAULT_FACTOR_BOUNDS",
    "DEFAULT_RELATIVE_BOUNDS",
    "PAPER_WEIGHTS",
    "UpdateCost",
    "on_grid",
    "version_label",
    "version_parameters",
]

#: Eq. 6 weights ``(a, b)`` of the real and imaginary parts (Section 3.3).
PAPER_WEIGHTS: tuple[float, float] = (1.0, 10.0)
#: Bounds of masses, stiffnesses and damping coefficients, as multiples of nominal.
DEFAULT_RELATIVE_BOUNDS: tuple[float, float] = (1e-2, 1e2)
#: Bounds of the factors ``f_k``, ``f_c`` (absolute).
DEFAULT_FACTOR_BOUNDS: tuple[float, float] = (0.0, 10.0)


def version_parameters(model: PelvisModel, version: str | Sequence[str] | None) -> tuple[str, ...]:
    """Free parameter names of a version of the model file (``"A"``, ``"B"`` for the paper) or an explicit list.

    Parameters
    ----------
    model : PelvisModel
    version : str or sequence of str, optional
        Default: the file's default version.
    """
    return model.free_parameters(version)


def version_label(model: PelvisModel, version: str | Sequence[str] | None) -> str:
    """The name a result records for a version: the file's version name, or ``"custom"`` for a list."""
    if version is None:
        return model.default_version
    if isinstance(version, str):
        return next((v for v in model.versions if v.lower() == version.strip().lower()), version)
    return "custom"


def on_grid(data: FRFData, grid: FrequencyGrid | ArrayLike, atol_hz: float = 1e-6) -> FRFData:
    """The lines of ``data`` at the frequencies of ``grid`` (e.g. the 12 screening lines of 56).

    Parameters
    ----------
    data : FRFData
    grid : FrequencyGrid or (n,) array_like, Hz
    atol_hz : float
        Matching tolerance, Hz.

    Raises
    ------
    DataError
        If a grid frequency has no line in the data.
    """
    f = grid.frequency_hz if isinstance(grid, FrequencyGrid) else np.asarray(grid, dtype=float)
    idx = np.searchsorted(data.frequency_hz, f - atol_hz)
    idx = np.minimum(idx, data.frequency_hz.size - 1)
    bad = np.abs(data.frequency_hz[idx] - f) > atol_hz
    if np.any(bad):
        raise DataError(f"the data have no line at {f[bad][0]} Hz (they span {data.frequency_hz.size} lines)")
    from dataclasses import replace

    return replace(data, frequency_hz=data.frequency_hz[idx], H=data.H[:, idx])


def _parameter_box(
    model: PelvisModel, name: str, relative_bounds: tuple[float, float], factor_bounds: tuple[float, float]
) -> tuple[bool, float, float, float]:
    """``(absolute, scale, lower, upper)`` of one free parameter, bounds in units of ``scale``.

    Masses, stiffnesses, damping coefficients and frequencies (and modal damping
    ratios, :func:`~bayespelvis.model.scales.parameter_scale`) are scaled by
    their nominal and bounded by ``relative`` multiples of it; dimensionless
    factors (``scale = 1``) by ``factor``; other absolute parameters (a delay)
    by their prior's support, in units of its width (``[0, 10]`` x the nominal
    or 1 when the prior is unbounded).
    """
    scale, relative = parameter_scale(model, name)
    if relative and model.parameters.kinds[model.parameters.index(name)] == "factor":
        # a modal-damping ratio (scaled by its nominal): its prior's support, within [0, relative_bounds[1]]
        prior = model.spec.parameter(name).prior
        lo, hi = prior.support() if prior is not None else (0.0, np.inf)
        return False, scale, max(lo, 0.0) / scale, min(hi / scale, relative_bounds[1])
    if relative:
        return False, scale, relative_bounds[0], relative_bounds[1]
    i = model.parameters.index(name)
    kind = model.parameters.kinds[i]
    if kind in RELATIVE_KINDS:  # a mass, stiffness, ... with nominal 0 cannot be scaled by it
        raise ParameterError(f"parameter {name!r} has a nominal value <= 0 and cannot be scaled by it")
    if kind == "factor":
        return True, 1.0, factor_bounds[0], factor_bounds[1]
    prior = model.spec.parameter(name).prior
    lo, hi = prior.support() if prior is not None else (0.0, np.inf)
    lo = max(lo, 0.0)
    return True, scale, lo / scale, (hi / scale if np.isfinite(hi) else 10.0)


class UpdateCost:
    """Residuals and Jacobian of Eq. 6 for one data set and one set of free parameters.

    Parameters
    ----------
    model : PelvisModel
        Any model (the fast kernel of :func:`~bayespelvis.update.kernel.kernel_applicable`
        when it has the form of Eq. 1, else the general one).
    data : FRFData
        Measured receptances, one per model output, in the model's output order.
    version : str or sequence of str, optional
        A version of the model file (default: its default version, ``"B"`` for the
        paper's 20 parameters of Section 3.3.1) or a list of free parameter names.
    fixed : (n_param,) array_like, optional
        Full vector (SI) giving the parameters that are not free (default: the
        model's nominal values).
    weights : (float, float), optional
        ``(a, b)`` of Eq. 6 (default: the model file's ``cost_weights``; the paper's files ``(1, 10)``).
    residual_scale : float, optional, m/N
        ``s_r`` (default ``max_k w_k |alpha_meas|``, the line weights of the model's noise kind).
    relative_bounds : (float, float)
        Bounds of masses, stiffnesses, damping and frequencies as multiples of nominal.
    factor_bounds : (float, float)
        Bounds of dimensionless factors (the paper's ``f_k``, ``f_c``). Other absolute
        parameters (a delay) are bounded by their prior's support.
    within_prior : bool
        Bound every free parameter by its prior's support as well (a MAP search under uniform priors; the
        diagnosis's baseline, whose evidence and scores are taken under the prior).

    Raises
    ------
    DataError
        If the data are not receptances or do not have one FRF per model output.
    ParameterError
        If a weight, scale or bound is invalid.
    """

    def __init__(
        self,
        model: PelvisModel,
        data: FRFData,
        version: str | Sequence[str] | None = None,
        fixed: ArrayLike | None = None,
        weights: tuple[float, float] | None = None,
        residual_scale: float | None = None,
        relative_bounds: tuple[float, float] = DEFAULT_RELATIVE_BOUNDS,
        factor_bounds: tuple[float, float] = DEFAULT_FACTOR_BOUNDS,
        within_prior: bool = False,
    ) -> None:
        if data.kind != "receptance":
            raise DataError(f"the updating cost compares receptances; the data are {data.kind!r} (use as_kind)")
        if data.n_out != model.n_out:
            raise DataError(f"the data have {data.n_out} FRFs, the model has {model.n_out} outputs")
        model_labels = tuple(c.label for c in model.outputs)
        if not data.labels[0].startswith("frf") and data.labels != model_labels:
            bad = next(i for i, (a, b) in enumerate(zip(data.labels, model_labels, strict=True)) if a != b)
            raise DataError(
                f"FRF {bad} is labelled {data.labels[bad]!r}, the model's output {bad} is {model_labels[bad]!r}"
            )
        a, b = (float(v) for v in (model.spec.cost_weights if weights is None else weights))
        if not (np.isfinite(a) and np.isfinite(b) and a >= 0 and b >= 0 and a + b > 0):
            raise ParameterError(f"weights (a, b) must be finite, >= 0 and not both 0, got {weights}")
        space = model.parameters
        self.model = model
        self.data = data
        self.names = version_parameters(model, version)
        self.free = space.subset(self.names)
        self._idx = space.indices(self.names)
        self.fixed = space.nominal.copy() if fixed is None else space.check(fixed).copy()
        if self.fixed.ndim != 1:
            raise ParameterError(f"fixed must be one full parameter vector, got shape {self.fixed.shape}")
        self.weights = (a, b)
        lo_r, hi_r = relative_bounds
        lo_f, hi_f = factor_bounds
        if not 0 < lo_r < 1 < hi_r:
            raise ParameterError(f"relative_bounds must satisfy 0 < lower < 1 < upper, got {relative_bounds}")
        if not 0 <= lo_f < hi_f:
            raise ParameterError(f"factor_bounds must satisfy 0 <= lower < upper, got {factor_bounds}")
        boxes = [_parameter_box(model, n, relative_bounds, factor_bounds) for n in self.names]
        #: whether a parameter is absolute (a factor, a delay: may be 0) rather than scaled by its nominal
        self.is_factor = np.array([b[0] for b in boxes])
        #: dimensionless parameter scale s_i: theta_i = s_i x_i
        self.scale = np.array([b[1] for b in boxes])
        self.lower = np.array([b[2] for b in boxes])
        self.upper = np.array([b[3] for b in boxes])
        if within_prior:
            self._bound_by_prior()
        self.kernel: FRFKernel | GeneralKernel = frf_kernel(model, data.omega, self.names)
        scale = noise_line_scale(model.spec.noise_kind, data.omega)
        #: line weight w_k of each residual component (n_residuals,), None when all are 1 (receptance noise)
        self._rows: NDArray[np.float64] | None = None
        #: receptance amplitude, in this cost, of unit noise of the model's noise kind (1 for receptance noise)
        self.noise_unit = 1.0
        if scale is not None:
            self.noise_unit = float(scale.min())
            self._rows = np.tile(self.noise_unit / scale, 2 * data.n_out)
        h = data.H
        weighted = np.abs(h) if self._rows is None else np.abs(h) * self._rows[: h.size].reshape(h.shape)
        self.residual_scale = float(weighted.max()) if residual_scale is None else float(residual_scale)
        if not (np.isfinite(self.residual_scale) and self.residual_scale > 0):
            raise ParameterError(f"residual_scale must be a positive number, got {residual_scale}")
        sw = np.sqrt(np.array([a, b])) / self.residual_scale
        self._sw = sw
        self._target = self._weighted(h)
        self._jscale = np.empty((2, 1, self.names.__len__()))
        self._jscale[0, 0] = sw[0] * self.scale
        self._jscale[1, 0] = sw[1] * self.scale
        self._dh: NDArray[np.complex128] | None = None
        self._cache_x: NDArray[np.float64] | None = None
        self._cache_r: NDArray[np.float64] | None = None
        self.n_evaluations = 0
        self.n_jacobians = 0

    def _bound_by_prior(self) -> None:
        """Intersect the box with each free parameter's prior support (dimensionless)."""
        for i, name in enumerate(self.names):
            prior = self.model.spec.parameter(name).prior
            if prior is None:
                continue
            lo, hi = prior.support()
            self.lower[i] = max(self.lower[i], lo / self.scale[i])
            self.upper[i] = min(self.upper[i], hi / self.scale[i])
            if not self.lower[i] < self.upper[i]:
                box = (self.lower[i] * self.scale[i], self.upper[i] * self.scale[i])
                raise ParameterError(
                    f"parameter {name!r}: its prior's support [{lo:g}, {hi:g}] does not overlap the updating box"
                    f" [{box[0]:g}, {box[1]:g}] (SI)"
                )

    # ------------------------------------------------------------------ parameters
    @property
    def n_free(self) -> int:
        """Number of free parameters."""
        return len(self.names)

    @property
    def n_residuals(self) -> int:
        """Length of the residual vector, ``2 n_out n_freq``."""
        return int(self._target.size)

    @property
    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(lower, upper)`` of the dimensionless parameters, for ``least_squares``."""
        return self.lower.copy(), self.upper.copy()

    def theta(self, x: ArrayLike) -> NDArray[np.float64]:
        """Full parameter vector (SI) of dimensionless free values ``x`` (n_free,)."""
        xv = np.asarray(x, dtype=float)
        if xv.shape != (self.n_free,):
            raise ParameterError(f"x has shape {xv.shape}, expected ({self.n_free},)")
        t = self.fixed.copy()
        t[self._idx] = self.scale * xv
        return t

    def x_of(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Dimensionless free values of a full parameter vector (SI)."""
        t = self.model.parameters.check(theta)
        if t.ndim != 1:
            raise ParameterError(f"x_of takes one full vector, got shape {t.shape}")
        return np.asarray(t[self._idx] / self.scale, dtype=float)

    def clip(self, x: ArrayLike) -> NDArray[np.float64]:
        """``x`` moved inside the bounds (strictly, as ``least_squares`` requires of a start)."""
        xv = np.asarray(x, dtype=float)
        span = self.upper - self.lower
        return np.asarray(np.clip(xv, self.lower + 1e-12 * span, self.upper - 1e-12 * span), dtype=float)

    # ------------------------------------------------------------------ residuals
    def _check_x(self, x: ArrayLike) -> NDArray[np.float64]:
        xv = np.asarray(x, dtype=float)
        if xv.shape != (self.n_free,):
            raise ParameterError(f"x has shape {xv.shape}, expected ({self.n_free},)")
        if not np.all(np.isfinite(xv)):
            raise ParameterError(f"x has non-finite entries: {xv}")
        return xv

    def residuals(self, x: ArrayLike) -> NDArray[np.float64]:
        """Weighted, scaled residual vector ``r(x)`` (2 n_out n_freq,), dimensionless (Eqs. 6-7)."""
        xv = self._check_x(x)
        if self._cache_x is not None and np.array_equal(xv, self._cache_x):
            assert self._cache_r is not None
            return self._cache_r.copy()
        h = self.kernel.frf(self.theta(xv))
        self.n_evaluations += 1
        r = self._weighted(h)
        r -= self._target
        self._cache_x, self._cache_r = xv.copy(), r
        return r.copy()

    def jacobian(self, x: ArrayLike) -> NDArray[np.float64]:
        """``dr/dx`` (n_residuals, n_free), analytic."""
        return self.residuals_jacobian(x)[1]

    def residuals_jacobian(
        self, x: ArrayLike, out: NDArray[np.float64] | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Residuals and Jacobian at one point (one kernel evaluation).

        Parameters
        ----------
        x : (n_free,) array_like
        out : (n_residuals, n_free) ndarray, optional
            Where to write the Jacobian (an optimiser reuses one array).

        Returns
        -------
        r : (n_residuals,) ndarray
        jac : (n_residuals, n_free) ndarray (``out`` when given)
        """
        xv = self._check_x(x)
        n = self.n_free
        if out is not None and (out.shape != (self.n_residuals, n) or out.dtype != np.float64):
            raise ParameterError(f"out must be a float array of shape {(self.n_residuals, n)}, got {out.shape}")
        if self._dh is None:
            self._dh = np.empty((self.data.n_out, self.data.frequency_hz.size, n), dtype=complex)
        h, dh = self.kernel.frf_jacobian_ofp(self.theta(xv), out=self._dh)
        self.n_jacobians += 1
        r = self._weighted(h)
        r -= self._target
        self._cache_x, self._cache_r = xv.copy(), r
        jac = np.empty((self.n_residuals, n)) if out is None else out
        parts = jac.reshape(2, -1, n)
        np.multiply(dh.real.reshape(-1, n), self._jscale[0], out=parts[0])
        np.multiply(dh.imag.reshape(-1, n), self._jscale[1], out=parts[1])
        if self._rows is not None:
            jac *= self._rows[:, None]
        return r.copy(), jac

    def _weighted(self, h: NDArray[np.complex128]) -> NDArray[np.float64]:
        """``[sqrt(a) Re, sqrt(b) Im] / s_r`` of FRFs (n_out, n_freq), times the line weights, flattened."""
        r = np.concatenate([self._sw[0] * h.real.ravel(), self._sw[1] * h.imag.ravel()])
        if self._rows is not None:
            r *= self._rows
        return r

    def cost(self, x: ArrayLike) -> float:
        """Eq. 6, ``J`` in (m/N)^2, at dimensionless ``x``."""
        r = self.residuals(x)
        return float(self.residual_scale**2 * (r @ r))

    def cost_theta(self, theta: ArrayLike) -> float:
        """Eq. 6 at a full parameter vector (SI); parameters that are not free must equal ``fixed``."""
        t = self.model.parameters.check(theta)
        other = np.setdiff1d(np.arange(t.size), self._idx)
        if not np.allclose(t[other], self.fixed[other], rtol=1e-12, atol=0):
            bad = self.model.parameters.names[other[np.argmax(~np.isclose(t[other], self.fixed[other]))]]
            raise ParameterError(f"parameter {bad!r} is not free in this cost and differs from its fixed value")
        return self.cost(self.x_of(t))

    @property
    def data_cost(self) -> float:
        """Eq. 6 of a model that predicts 0, ``J(H = 0)``: the data's own weighted energy, (m/N)^2."""
        return self.cost_of_residuals(self._target)

    def cost_of_residuals(self, r: ArrayLike) -> float:
        """Eq. 6 from a residual vector of this cost."""
        rv = np.asarray(r, dtype=float)
        return float(self.residual_scale**2 * (rv @ rv))
