"""Likelihoods of measured FRFs under the model (Eq. 1) and a noise model (Eq. 8 and variants).

The data are complex receptances ``D`` (n_out, n_freq); the residual of a
parameter vector is ``r = H(theta) - D`` on the same lines and outputs. Noise models:

``"gaussian"`` (option a)
    Real and imaginary parts independent Gaussian with variance ``g^2/2`` each,
    the first two moments of Eq. 8 noise; ``g`` known.
``"jeffreys"`` (option b)
    The same with ``g`` unknown under a Jeffreys prior ``p(g) ~ 1/g``,
    marginalised analytically: ``log L = -(n/2) log S + const``, ``S = sum |r|^2``,
    ``n = 2 n_out n_freq`` real components.
``"eq6"`` (option c)
    The noise model implied by the paper's cost (Eq. 6, a = 1, b = 10): Gaussian
    with ``var_im = var_re / 10``, the scale marginalised as in ``"jeffreys"``:
    ``log L = -(n/2) log(S_re + 10 S_im)``. Under the true isotropic Eq. 8 noise
    it over-weights the imaginary parts tenfold relative to the real ones.
``"eq8"`` (option d)
    The exact density of Eq. 8 noise ``g n_n exp(j 2 pi n_u)``: modulus
    half-normal, phase uniform, so ``p(r) = exp(-|r|^2 / 2 g^2) / (pi sqrt(2 pi) g |r|)``
    per complex residual (integrably singular at ``r = 0``); ``g`` known.

Noise of one amplitude ``g`` at every line of another FRF kind (the model file's
``[model] noise_kind``, e.g. accelerance for an impact test) is ``g s_k`` in the
receptances at line ``k``, ``s_k = omega_k^-p`` (:func:`~bayespelvis.frf.data.noise_line_scale`):
each model above is applied to ``r_k / s_k`` and the density of the receptances
gains ``-2 n_out sum_k log s_k`` (``g`` is then in the units of that kind).

Everything is vectorised over a batch of parameter vectors, so that emcee can
call it with ``vectorize=True``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaln

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import FRFData, noise_line_scale
from bayespelvis.frf.modal_route import ModalEvaluator
from bayespelvis.frf.noise import eq8_noise
from bayespelvis.frf.synthesis import auto_method, frf
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.parameters import ParameterSpace

__all__ = ["EQ6_IMAG_WEIGHT", "NOISE_MODELS", "FRFLikelihood", "match_outputs"]

#: Accepted ``noise`` options.
NOISE_MODELS = ("gaussian", "jeffreys", "eq6", "eq8")
#: The paper's Eq. 6 weight of the imaginary part (a = 1, b = 10).
EQ6_IMAG_WEIGHT = 10.0


def match_outputs(model: PelvisModel, data: FRFData, require_all: bool = True) -> NDArray[np.intp]:
    """Row of the model's outputs for each FRF of the data, matched by label.

    Parameters
    ----------
    model : PelvisModel
    data : FRFData
    require_all : bool
        Every model output must be in the data (default); otherwise a subset is used.

    Raises
    ------
    DataError
        If a data FRF is not an output of the model, an output appears twice,
        or (``require_all``) outputs are missing.
    """
    labels = [c.label for c in model.outputs]
    index = []
    for lab in data.labels:
        if lab not in labels:
            raise DataError(
                f"data FRF {lab!r} is not an output of model {model.spec.name!r} (outputs: {labels[0]} ... drive)"
            )
        index.append(labels.index(lab))
    if len(set(index)) != len(index):
        dup = sorted({data.labels[i] for i in range(len(index)) if index.count(index[i]) > 1})
        raise DataError(f"data FRFs {dup} appear more than once")
    if require_all and len(index) != len(labels):
        missing = [lab for lab in labels if lab not in data.labels]
        shown = ", ".join(missing[:6]) + (" ..." if len(missing) > 6 else "")
        raise DataError(f"data lack {len(missing)} of the model's {len(labels)} outputs: {shown}")
    return np.array(index, dtype=np.intp)


@dataclass(frozen=True)
class FRFLikelihood:
    """Log-likelihood of FRF data as a function of the free parameters.

    Parameters
    ----------
    model : PelvisModel
    data : FRFData
        Receptances (other kinds are converted), outputs matched by label (:func:`match_outputs`).
    free : sequence of str
        Parameters of the likelihood's argument, in order (e.g. the 18 of version A).
    fixed : (n_param,) array_like, optional
        Full parameter vector giving the values of the other parameters
        (default: the model's nominal values).
    noise : {"gaussian", "jeffreys", "eq6", "eq8"}
        See the module docstring.
    g : float, optional, m/N (or the units of the model's ``noise_kind``)
        Eq. 8 noise amplitude (``"gaussian"``, ``"eq8"``); default ``data.noise_g``.
    require_all_outputs : bool
        Passed to :func:`match_outputs`.
    """

    model: PelvisModel
    data: FRFData
    free: tuple[str, ...]
    fixed: NDArray[np.float64] | None = None
    noise: str = "gaussian"
    g: float | None = None
    require_all_outputs: bool = True
    space: ParameterSpace = field(init=False, repr=False)
    rows: NDArray[np.intp] = field(init=False, repr=False)
    observed: NDArray[np.complex128] = field(init=False, repr=False)
    omega: NDArray[np.float64] = field(init=False, repr=False)
    _free_index: NDArray[np.intp] = field(init=False, repr=False, compare=False)
    _evaluator: ModalEvaluator | None = field(init=False, repr=False, compare=False)
    _gauss_const: float = field(init=False, repr=False, compare=False)  # -(n/2) log(2 pi g^2/2)
    _line_scale: NDArray[np.float64] | None = field(init=False, repr=False, compare=False)  # s_k, None: all 1
    _line_const: NDArray[np.float64] = field(init=False, repr=False, compare=False)  # -2 n_out log s_k per line
    _line_const_sum: float = field(init=False, repr=False, compare=False)  # its sum over the lines

    def __post_init__(self) -> None:
        if self.noise not in NOISE_MODELS:
            raise ParameterError(f"noise {self.noise!r} must be one of {NOISE_MODELS}")
        data = self.data if self.data.kind == "receptance" else self.data.as_kind("receptance")
        free = tuple(self.free)
        if not free:
            raise ParameterError("free: at least one parameter must be free")
        space = self.model.parameters.subset(free)
        fixed = self.model.parameters.nominal if self.fixed is None else self.model.parameters.check(self.fixed)
        if fixed.ndim != 1:
            raise ParameterError(f"fixed must be one full parameter vector, got shape {fixed.shape}")
        g = self.g if self.g is not None else data.noise_g
        if self.noise in ("gaussian", "eq8"):
            if g is None:
                raise DataError(
                    f"noise {self.noise!r} needs the noise amplitude g (the data carry none); use noise='jeffreys'"
                )
            if not (np.isfinite(g) and g > 0):
                raise ParameterError(f"noise amplitude g must be positive, got {g}")
        object.__setattr__(self, "free", free)
        object.__setattr__(self, "fixed", fixed.copy())
        object.__setattr__(self, "g", None if g is None else float(g))
        object.__setattr__(self, "space", space)
        object.__setattr__(self, "rows", match_outputs(self.model, data, self.require_all_outputs))
        object.__setattr__(self, "observed", data.H.copy())
        object.__setattr__(self, "omega", data.omega.copy())
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "_free_index", self.model.parameters.indices(free))
        # the hot path: the modal route precomputed on the data's grid and outputs (when frf would take it)
        route = auto_method(self.model, self.omega.size)
        ev = ModalEvaluator(self.model, self.omega, self.rows.tolist()) if route == "modal" else None
        object.__setattr__(self, "_evaluator", ev)
        var = 0.5 * self.g**2 if self.g is not None else np.nan
        object.__setattr__(self, "_gauss_const", float(-0.5 * self.n_real * np.log(2 * np.pi * var)))
        scale = noise_line_scale(self.model.spec.noise_kind, self.omega)
        object.__setattr__(self, "_line_scale", scale)
        n_out = self.observed.shape[0]
        const = np.zeros(self.omega.size) if scale is None else -2.0 * n_out * np.log(scale)
        object.__setattr__(self, "_line_const", const)
        object.__setattr__(self, "_line_const_sum", float(const.sum()))

    @property
    def n_real(self) -> int:
        """Number of real data components ``2 n_out n_freq``."""
        return int(2 * self.observed.size)

    @property
    def noise_amplitude(self) -> NDArray[np.float64] | None:
        """Eq. 8 amplitude of the noise in the receptances at each line, ``g s_k`` (n_freq,), m/N; None without g."""
        if self.g is None:
            return None
        return np.full(self.omega.size, self.g) if self._line_scale is None else self.g * self._line_scale

    def draw_noise(self, shape: tuple[int, ...], rng: np.random.Generator) -> NDArray[np.complex128]:
        """Eq. 8 noise on the receptances, ``shape[-1] = n_freq``, at :attr:`noise_amplitude` line by line.

        Raises
        ------
        DataError
            If the noise amplitude is not known.
        """
        amp = self.noise_amplitude
        if amp is None:
            raise DataError("drawing noise needs the noise amplitude g (the data carry none)")
        return eq8_noise(shape, 1.0, rng) * amp

    @property
    def line_scale(self) -> NDArray[np.float64] | None:
        """``s_k`` of the model's noise kind (n_freq,), s^p; None for receptance noise (all 1)."""
        return None if self._line_scale is None else self._line_scale.copy()

    def _per_line(self, r: NDArray[np.complex128]) -> NDArray[np.complex128]:
        """``r_k / s_k``: residuals in the units of the noise kind (``r`` itself for receptance noise)."""
        return r if self._line_scale is None else r / self._line_scale

    @property
    def n_lines(self) -> int:
        """Number of frequency lines (the observation unit of :meth:`pointwise`)."""
        return int(self.observed.shape[1])

    def full(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Full parameter vector(s) from the free values (..., n_free).

        Raises
        ------
        ParameterError
            If the last axis does not have one entry per free parameter or a value is not finite.
        """
        t = np.asarray(theta, dtype=float)
        if t.ndim not in (1, 2) or t.shape[-1] != self._free_index.size or not np.isfinite(t).all():
            self.space.check(t)  # raises, naming the shape or the parameter
        out = np.empty((*t.shape[:-1], self.fixed.size))  # type: ignore[union-attr]
        out[...] = self.fixed
        out[..., self._free_index] = t
        return out

    def predict(self, theta: ArrayLike) -> NDArray[np.complex128]:
        """Model FRFs at the data's lines and outputs, (n_out, n_freq) or (n_batch, n_out, n_freq)."""
        if self._evaluator is not None:
            return self._evaluator(self.full(theta))
        h = frf(self.model, self.full(theta), self.omega)
        return h[..., self.rows, :]

    def residuals(self, theta: ArrayLike) -> NDArray[np.complex128]:
        """``H(theta) - D``, same shape as :meth:`predict` (a fresh C-contiguous array)."""
        r = self.predict(theta)  # always a fresh array: the evaluator's result or a fancy-indexed copy
        r -= self.observed
        return r

    def _line_terms(self, r: NDArray[np.complex128]) -> NDArray[np.float64]:
        """Per-line sums of the noise model's squared (or log) terms, (..., n_freq)."""
        if self.noise == "eq6":
            return np.sum(r.real**2 + EQ6_IMAG_WEIGHT * r.imag**2, axis=-2)
        return np.sum(r.real**2 + r.imag**2, axis=-2)

    def _from_sums(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Log-likelihood of the Gaussian noise models from the (weighted) sum of squares ``S``, (...)."""
        n = self.n_real
        if self.noise == "gaussian":
            return -s / self.g**2 + self._gauss_const  # type: ignore[operator]  # var = g^2 / 2
        const = gammaln(0.5 * n) - 0.5 * n * np.log(np.pi) - np.log(2.0)
        if self.noise == "eq6":
            const += 0.25 * n * np.log(EQ6_IMAG_WEIGHT)  # n / 2 complex residuals
        with np.errstate(divide="ignore"):
            return np.asarray(const - 0.5 * n * np.log(s))

    def _from_residuals(self, r: NDArray[np.complex128]) -> NDArray[np.float64]:
        if self.noise == "gaussian":  # sum of squares on the float64 view
            flat = r.view(np.float64).reshape(*r.shape[:-2], -1)  # r from residuals(): C-contiguous
            return self._from_sums(flat @ flat if flat.ndim == 1 else np.einsum("ij,ij->i", flat, flat))
        if self.noise in ("jeffreys", "eq6"):
            return self._from_sums(np.sum(self._line_terms(r), axis=-1))
        g = self.g
        rho = np.abs(r)
        with np.errstate(divide="ignore"):
            terms = -np.log(np.pi * np.sqrt(2 * np.pi) * g * rho) - rho**2 / (2 * g**2)  # type: ignore[operator]
        return np.sum(terms, axis=(-2, -1))

    def __call__(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Log-likelihood, () for one vector (n_free,), (n_batch,) for a batch.

        The Gaussian noise models go through the compiled kernel's sum of squares when it runs
        (:meth:`~bayespelvis.frf.modal_route.ModalEvaluator.sum_of_squares`: no residual array).
        """
        if self._evaluator is not None and self.noise != "eq8" and self._line_scale is None:
            weights = (1.0, EQ6_IMAG_WEIGHT if self.noise == "eq6" else 1.0)
            s = self._evaluator.sum_of_squares(self.full(theta), self.observed, weights)
            if s is not None:
                return np.asarray(self._from_sums(s))
        ll = self._from_residuals(self._per_line(self.residuals(theta)))
        return np.asarray(ll if self._line_scale is None else ll + self._line_const_sum)

    def pointwise(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Log-likelihood per frequency line (all outputs of a line together), (..., n_freq).

        For the marginalised scales (``"jeffreys"``, ``"eq6"``) the plug-in
        variance ``S / n`` of each draw is used, so that the lines add up to the
        profile likelihood.
        """
        r = self._per_line(self.residuals(theta))
        n_out = r.shape[-2]
        if self.noise == "eq8":
            rho = np.abs(r)
            with np.errstate(divide="ignore"):
                terms = -np.log(np.pi * np.sqrt(2 * np.pi) * self.g * rho) - rho**2 / (2 * self.g**2)  # type: ignore[operator]
            return np.asarray(np.sum(terms, axis=-2) + self._line_const)
        line = self._line_terms(r)
        if self.noise == "gaussian":
            var = 0.5 * self.g**2  # type: ignore[operator]
            return np.asarray(-0.5 * line / var - n_out * np.log(2 * np.pi * var) + self._line_const)
        var_hat = np.sum(line, axis=-1, keepdims=True) / self.n_real
        out = -0.5 * line / var_hat - n_out * np.log(2 * np.pi * var_hat) + self._line_const
        if self.noise == "eq6":
            out += 0.5 * n_out * np.log(EQ6_IMAG_WEIGHT)
        return np.asarray(out)

    def whitened_residuals(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Real residual vector whose squared norm is ``-2 log L`` up to a constant (Gaussian models).

        For ``"gaussian"`` the components are divided by ``g / sqrt(2)``; for
        ``"eq6"`` the imaginary parts are weighted by ``sqrt(10)``; for
        ``"jeffreys"`` they are left in m/N (the units of the noise kind: ``r_k / s_k``).
        Used by the MAP search (least squares).
        """
        r = self._per_line(self.residuals(theta))
        if self.noise == "eq6":
            parts = [r.real, np.sqrt(EQ6_IMAG_WEIGHT) * r.imag]
        else:
            parts = [r.real, r.imag]
        out = np.concatenate([p.reshape(*p.shape[:-2], -1) for p in parts], axis=-1)
        if self.noise in ("gaussian", "eq8"):
            out = out / (self.g / np.sqrt(2.0))
        return np.asarray(out)
