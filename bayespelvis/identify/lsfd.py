"""Least-squares frequency-domain (LSFD) estimation of residues for given poles.

With the poles fixed, Eq. 5 is linear in the residues ``R_k`` and the residual
terms; every FRF (output x reference) is fitted on its own by linear least
squares (one QR of the shared basis). Mode shapes come from the residues: for
one reference ``psi_k = R_k`` (the column of the residue matrix); for several,
the residue matrix ``R_k`` (n_out x n_in) is reduced to its best rank-one
approximation ``psi_k L_k^T`` (SVD), ``L_k`` being the participation factors.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.identify._basis import PoleResidueBasis, stack
from bayespelvis.identify._input import BandData

__all__ = ["LSFDResult", "lsfd", "modal_synthesis", "rank_one"]


class LSFDResult:
    """Residues of a fixed pole set.

    Attributes
    ----------
    poles : (n_modes,) complex ndarray, rad/s
    residues : (n_out, n_in, n_modes) complex ndarray
    upper_residual, lower_residual : (n_out, n_in) complex ndarray
    shapes : (n_out, n_modes) complex ndarray
    participation : (n_in, n_modes) complex ndarray
    rms_error : float
        RMS of the complex fit error over all FRFs and lines, FRF units.
    rank_ok : bool
        False when poles coincide (the basis is rank deficient).
    """

    def __init__(
        self,
        poles: NDArray[np.complex128],
        residues: NDArray[np.complex128],
        upper: NDArray[np.complex128],
        lower: NDArray[np.complex128],
        rms_error: float,
        rank_ok: bool,
    ) -> None:
        self.poles = poles
        self.residues = residues
        self.upper_residual = upper
        self.lower_residual = lower
        self.shapes, self.participation = rank_one(residues)
        self.rms_error = rms_error
        self.rank_ok = rank_ok


def rank_one(residues: NDArray[np.complex128]) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """Mode shapes (n_out, n_modes) and participation (n_in, n_modes) from residues (n_out, n_in, n_modes)."""
    n_out, n_in, n_modes = residues.shape
    if n_in == 1:
        return residues[:, 0, :].copy(), np.ones((1, n_modes), dtype=complex)
    shapes = np.empty((n_out, n_modes), dtype=complex)
    part = np.empty((n_in, n_modes), dtype=complex)
    for k in range(n_modes):
        u, sv, vh = np.linalg.svd(residues[:, :, k], full_matrices=False)
        shapes[:, k] = u[:, 0] * sv[0]
        part[:, k] = vh[0]
    return shapes, part


def _lines(band: BandData, lower: bool) -> NDArray[np.bool_]:
    """Lines usable by the basis (0 Hz is dropped when the lower residual is singular there)."""
    keep = np.ones(band.frequency_hz.size, dtype=bool)
    if lower and band.power < 2:
        keep &= band.frequency_hz > 0
    return keep


def lsfd(
    band: BandData,
    poles: NDArray[np.complex128],
    residuals: tuple[str, ...] = ("lower", "upper"),
    symmetric: bool = True,
) -> LSFDResult:
    """Residues and residual terms of fixed poles (Eq. 5), all FRFs at once.

    Parameters
    ----------
    band : BandData
        FRFs on the band (see :func:`~bayespelvis.identify._input.prepare`).
    poles : (n_modes,) complex array_like, rad/s
        Upper-half-plane poles.
    residuals : tuple of {"lower", "upper"}
        Residual terms to fit.
    symmetric : bool
        Real system: each pole with its conjugate partner and conjugate residue
        (default). False: each pole has an independent complex residue and the
        residual terms are complex (pass the partners as poles to fit them).

    Returns
    -------
    LSFDResult
    """
    lam = np.atleast_1d(np.asarray(poles, dtype=complex))
    bad = set(residuals) - {"lower", "upper"}
    if bad:
        raise ParameterError(f"residual terms {sorted(bad)} must be 'lower' or 'upper'")
    if lam.size == 0:
        raise DataError(f"no poles to fit in band {band.band_hz[0]:g}-{band.band_hz[1]:g} Hz")
    keep = _lines(band, "lower" in residuals)
    basis = PoleResidueBasis(band.omega[keep], band.power, symmetric, "lower" in residuals, "upper" in residuals)
    design = basis.design(lam)
    h = band.H[:, :, keep].reshape(band.n_out * band.n_in, -1)
    y = stack(h)
    coef = design.coefficients(y)
    res, up, lo = basis.unpack(coef, lam.size)
    model = (design.columns @ coef).T
    rms = float(np.sqrt(np.mean(np.abs(h - model) ** 2)))
    shape = (band.n_out, band.n_in)
    return LSFDResult(
        poles=lam,
        residues=res.T.reshape(*shape, lam.size),
        upper=up.reshape(shape),
        lower=lo.reshape(shape),
        rms_error=rms,
        rank_ok=design.rank_ok,
    )


def modal_synthesis(
    omega: NDArray[np.float64],
    poles: NDArray[np.complex128],
    residues: NDArray[np.complex128],
    power: int = 0,
    upper: NDArray[np.complex128] | None = None,
    lower: NDArray[np.complex128] | None = None,
    symmetric: bool = True,
) -> NDArray[np.complex128]:
    """FRFs of a pole-residue model (Eq. 5) on ``omega`` (rad/s).

    Parameters
    ----------
    omega : (n_freq,) ndarray, rad/s
    poles : (n_modes,) complex ndarray, rad/s
    residues : (n_out, n_modes) complex ndarray
    power : int
        FRF type power ``p``.
    upper, lower : (n_out,) complex ndarray, optional
        Residual terms ``E s^p`` and ``F s^(p-2)``.
    symmetric : bool
        Add the conjugate partners (a real system).

    Returns
    -------
    (n_out, n_freq) complex ndarray
    """
    s = 1j * np.asarray(omega, dtype=float)
    lam = np.asarray(poles, dtype=complex)
    r = np.asarray(residues, dtype=complex)
    h = r @ (1.0 / (s[None, :] - lam[:, None]))
    if symmetric:
        h = h + r.conj() @ (1.0 / (s[None, :] - lam.conj()[:, None]))
    if upper is not None:
        h = h + np.asarray(upper)[:, None] * s[None, :] ** power
    if lower is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            h = h + np.asarray(lower)[:, None] * s[None, :] ** float(power - 2)
    return np.asarray(h, dtype=complex)
