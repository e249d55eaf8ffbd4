"""Eq. 8 measurement noise: ``alpha + g n_n exp(j 2 pi n_u)``.

``n_n ~ N(0, 1)`` and ``n_u ~ U(0, 1)`` independently at every line and FRF,
``g = 5e-6 max|alpha|`` over all 28 FRFs (the paper's factor).

The paper calls it Gaussian white noise, but it is **not** circular complex
Gaussian: its modulus ``g |n_n|`` is half-normal (a complex Gaussian's would be
Rayleigh) and its phase uniform. Its real and imaginary parts are uncorrelated
with mean 0 and variance ``g^2 / 2`` each (``E[n_n^2] E[cos^2(2 pi n_u)]``), so
a Gaussian likelihood with per-component variance ``g^2/2`` matches its first
two moments; its kurtosis differs (``E|e|^4 = 3 g^4`` against ``2 g^4`` for a
complex Gaussian of the same variance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import DataError, ParameterError

__all__ = ["PAPER_NOISE_FACTOR", "NoisyFRF", "add_eq8_noise", "component_variance", "eq8_noise", "noise_scale"]

#: The paper's factor: g = 5e-6 times the largest FRF magnitude.
PAPER_NOISE_FACTOR = 5e-6


@dataclass(frozen=True)
class NoisyFRF:
    """FRFs with Eq. 8 noise.

    Attributes
    ----------
    H : (..., n_out, n_freq) complex ndarray, m/N
        Noisy FRFs.
    g : float, m/N
        Noise amplitude of Eq. 8.
    """

    H: NDArray[np.complex128]
    g: float

    @property
    def variance(self) -> float:
        """Variance of the real (and of the imaginary) part of the noise, ``g^2/2``, (m/N)^2."""
        return component_variance(self.g)


def noise_scale(h: ArrayLike, factor: float = PAPER_NOISE_FACTOR) -> float:
    """``g = factor * max|alpha|`` over all FRFs and lines (Eq. 8), m/N."""
    a = np.asarray(h)
    if a.size == 0 or not np.all(np.isfinite(a)):
        raise DataError("FRFs for the noise scale must be non-empty and finite")
    if not factor >= 0:
        raise ParameterError(f"noise factor must be >= 0, got {factor}")
    return float(factor * np.abs(a).max())


def component_variance(g: float) -> float:
    """Per-component (real or imaginary) variance ``g^2 / 2`` of Eq. 8 noise."""
    return 0.5 * g * g


def eq8_noise(shape: tuple[int, ...], g: float, rng: np.random.Generator) -> NDArray[np.complex128]:
    """Draws of the Eq. 8 noise term ``g n_n exp(j 2 pi n_u)``.

    Parameters
    ----------
    shape : tuple of int
    g : float, m/N
    rng : numpy.random.Generator
    """
    if not isinstance(rng, np.random.Generator):
        raise ParameterError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if not (np.isfinite(g) and g >= 0):
        raise ParameterError(f"noise amplitude g must be finite and >= 0, got {g}")
    n_n = rng.standard_normal(shape)
    n_u = rng.random(shape)
    return np.asarray(g * n_n * np.exp(2j * np.pi * n_u), dtype=np.complex128)


def add_eq8_noise(
    h: ArrayLike,
    rng: np.random.Generator,
    factor: float = PAPER_NOISE_FACTOR,
    g: float | None = None,
) -> NoisyFRF:
    """Pollute FRFs with Eq. 8 noise.

    Parameters
    ----------
    h : (..., n_out, n_freq) array_like, complex, m/N
        Noise-free FRFs.
    rng : numpy.random.Generator
    factor : float
        ``g = factor * max|h|`` when ``g`` is not given (paper: 5e-6).
    g : float, optional, m/N
        Noise amplitude; give it to use the same ``g`` on several grids (e.g.
        the value of the 0.05 Hz grid, whose maximum sits on a resonance peak).

    Returns
    -------
    NoisyFRF
    """
    a = np.asarray(h, dtype=complex)
    scale = noise_scale(a, factor) if g is None else float(g)
    return NoisyFRF(H=a + eq8_noise(a.shape, scale, rng), g=scale)
