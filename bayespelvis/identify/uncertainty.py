"""Linearized (Cramer-Rao-type) standard deviations of identified poles.

The output-error fit of Eq. 5 over all FRFs, with residues and residual terms
marginalised (variable projection), has the Fisher information
``J^T J / sigma^2`` for the pole parameters ``(Re lambda_k, Im lambda_k)``, where
``sigma^2`` is the variance of each real and imaginary part of the noise and
``J`` is the projected Jacobian (see :mod:`bayespelvis.identify._varpro`). Its
inverse is the Cramer-Rao bound for Gaussian noise and the linearized covariance
of the least-squares estimator for any noise with that variance. The frequency
``f = Im lambda / 2 pi`` and damping ratio ``zeta = -Re lambda / |lambda|`` (Eq. 15)
follow by the delta method, ``d zeta / d Re = -Im^2 / |lambda|^3``,
``d zeta / d Im = Re Im / |lambda|^3``.

For Eq. 8 noise ``g n_n exp(j 2 pi n_u)`` each part has variance ``g^2 / 2``.
When the noise level is not known it is estimated from the fit error,
``sigma^2 = RSS / (n_data - n_parameters)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bayespelvis.errors import ParameterError
from bayespelvis.identify._input import BandData
from bayespelvis.identify._varpro import VarPro

__all__ = ["PoleCovariance", "delta_method", "expected_mac_loss", "pole_covariance"]


@dataclass(frozen=True)
class PoleCovariance:
    """Linearized covariance of poles.

    Attributes
    ----------
    poles : (n_modes,) complex ndarray, rad/s
    covariance : (2 n_modes, 2 n_modes) ndarray, (rad/s)^2
        Of ``(Re lambda_1, Im lambda_1, Re lambda_2, ...)``.
    std_frequency_hz, std_damping_ratio : (n_modes,) ndarray
    sigma : float
        Noise standard deviation per real part used (FRF units).
    sigma_source : str
        ``"given"``, ``"data"`` (the data's declared Eq. 8 ``g``) or ``"residual"``.
    """

    poles: NDArray[np.complex128]
    covariance: NDArray[np.float64]
    std_frequency_hz: NDArray[np.float64]
    std_damping_ratio: NDArray[np.float64]
    sigma: float
    sigma_source: str


def delta_method(
    poles: NDArray[np.complex128], cov: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Standard deviations of ``f`` (Hz) and ``zeta`` from the covariance of ``(Re, Im)`` of each pole."""
    lam = np.asarray(poles, dtype=complex)
    n = lam.size
    c = cov.reshape(n, 2, n, 2)[np.arange(n), :, np.arange(n), :]  # (n, 2, 2)
    std_f = np.sqrt(np.maximum(c[:, 1, 1], 0.0)) / (2 * np.pi)
    a = np.abs(lam) ** 3
    grad = np.stack([-(lam.imag**2) / a, lam.real * lam.imag / a], axis=1)  # (n, 2)
    var_z = np.einsum("ni,nij,nj->n", grad, c, grad)
    return std_f, np.sqrt(np.maximum(var_z, 0.0))


def pole_covariance(
    band: BandData,
    poles: NDArray[np.complex128],
    residuals: tuple[str, ...] = ("lower", "upper"),
    symmetric: bool = True,
    sigma: float | None = None,
) -> PoleCovariance:
    """Linearized covariance of poles fitted by output error to the band's FRFs.

    Parameters
    ----------
    band : BandData
    poles : (n_modes,) complex array_like, rad/s
        Where to linearize (the estimate).
    residuals : tuple of {"lower", "upper"}
    symmetric : bool
        Real system (conjugate partners).
    sigma : float, optional
        Noise standard deviation of each real and imaginary part (FRF units).
        Default: ``g / sqrt 2`` of the data's declared Eq. 8 noise, else from the fit error.
    """
    lam = np.atleast_1d(np.asarray(poles, dtype=complex))
    if sigma is not None and not sigma > 0:
        raise ParameterError(f"sigma {sigma}: must be positive")
    vp = VarPro(band, residuals, symmetric)
    design, coef, resid = vp.solve(lam)
    if sigma is not None:
        s, source = float(sigma), "given"
    elif band.noise_g is not None and band.noise_g > 0:
        s, source = float(band.noise_g) / np.sqrt(2.0), "data"
    else:
        dof = max(resid.size - coef.size - 2 * lam.size, 1)
        s, source = float(np.sqrt(np.sum(resid**2) / dof)), "residual"
    g = vp.projected_derivatives(lam, design)
    jtj = vp.normal_matrix(g, coef)
    cov = np.linalg.pinv(jtj, rcond=1e-15, hermitian=True) * s**2
    std_f, std_z = delta_method(lam, cov)
    return PoleCovariance(
        poles=lam, covariance=cov, std_frequency_hz=std_f, std_damping_ratio=std_z, sigma=s, sigma_source=source
    )


def expected_mac_loss(
    band: BandData,
    poles: NDArray[np.complex128],
    residuals: tuple[str, ...] = ("lower", "upper"),
    symmetric: bool = True,
    sigma: float | None = None,
) -> NDArray[np.float64]:
    """Expected ``1 - MAC`` between the LSFD shape of each pole and the true one, from noise alone.

    With the poles fixed, each FRF's coefficients ``(u, v)`` of pole ``k`` have the covariance
    ``C_k = sigma^2 [(A^T A)^-1]_kk`` (2 x 2, the same for every FRF); the part of the error
    orthogonal to the shape lowers the MAC by ``E[1 - MAC] ~ (n_rhs - 1) tr C_k / |psi_k|^2``.
    Use it to read a MAC below 1 in units of what the noise allows.

    Returns
    -------
    (n_poles,) ndarray
    """
    lam = np.atleast_1d(np.asarray(poles, dtype=complex))
    vp = VarPro(band, residuals, symmetric)
    design, coef, resid = vp.solve(lam)
    if sigma is None:
        sigma = float(band.noise_g) / np.sqrt(2.0) if band.noise_g else float(np.sqrt(np.mean(resid**2)))
    r_inv = np.linalg.inv(design.r) / design.scale[:, None]
    cov = sigma**2 * (r_inv @ r_inv.T)
    n = lam.size
    tr = np.array([cov[2 * k, 2 * k] + cov[2 * k + 1, 2 * k + 1] for k in range(n)])
    psi2 = np.array([np.sum(coef[2 * k] ** 2 + coef[2 * k + 1] ** 2) for k in range(n)])
    return np.asarray((vp.n_rhs - 1) * tr / psi2, dtype=float)
