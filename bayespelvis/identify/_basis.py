"""Pole-residue model of Eq. 5 as a linear least-squares basis, with pole derivatives.

``H(s) = sum_k [R_k/(s - lambda_k) + R_k^*/(s - lambda_k^*)] + E s^p + F s^(p-2)``
(``symmetric``: a real system, real ``E``, ``F``), or ``sum_k R_k/(s - lambda_k) + E s^p + F s^(p-2)``
with independent complex ``R_k``, ``E``, ``F`` (the caller lists every pole, e.g. both
half-planes). ``p`` is the power of the FRF type (0 receptance, 1 mobility, 2
accelerance): the upper residual ``E s^p`` stands for modes above the band, the
lower one ``F s^(p-2)`` for modes below it (Eq. 5 for receptance: ``E + F/s^2``).

Each pole owns two real coefficients ``(u, v)``, ``R = u + j v``; complex unknowns
are fitted as two real columns ``phi`` and ``j phi`` on the stacked real and
imaginary parts. The same design serves LSFD (linear), the output-error fit
(variable projection, Kaufman's Jacobian) and the linearized covariance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import qr, solve_triangular

__all__ = ["Design", "PoleResidueBasis", "stack"]


@dataclass(frozen=True)
class Design:
    """The stacked real design matrix of one pole set and its QR factors.

    Attributes
    ----------
    columns : (n_freq, n_col) complex ndarray
        Basis functions at ``s = j omega``.
    q : (2 n_freq, n_col) ndarray
        Orthonormal factor of the column-normalised real design.
    r : (n_col, n_col) ndarray
        Triangular factor.
    scale : (n_col,) ndarray
        Column norms removed before the QR.
    rank_ok : bool
        False when the design is numerically rank deficient (coincident poles).
    """

    columns: NDArray[np.complex128]
    q: NDArray[np.float64]
    r: NDArray[np.float64]
    scale: NDArray[np.float64]
    rank_ok: bool

    def coefficients(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Least-squares coefficients (n_col, n_rhs) for stacked data ``y`` (2 n_freq, n_rhs)."""
        return solve_triangular(self.r, self.q.T @ y) / self.scale[:, None]

    def project_out(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(I - Q Q^T) x``: the part of ``x`` (2 n_freq, k) the basis cannot fit."""
        return x - self.q @ (self.q.T @ x)


class PoleResidueBasis:
    """Basis functions of Eq. 5 on a frequency axis.

    Parameters
    ----------
    omega : (n_freq,) ndarray, rad/s
    power : int
        ``p`` of the FRF type.
    symmetric : bool
        Real system (conjugate partner poles and residues, real residual terms).
    lower, upper : bool
        Fit the lower ``F s^(p-2)`` / upper ``E s^p`` residual term.
    """

    def __init__(self, omega: NDArray[np.float64], power: int, symmetric: bool, lower: bool, upper: bool) -> None:
        self.omega = np.asarray(omega, dtype=float)
        self.s = 1j * self.omega
        self.power = int(power)
        self.symmetric = bool(symmetric)
        self.lower = bool(lower)
        self.upper = bool(upper)
        terms = []
        if upper:
            terms.append(self.s**self.power)
        if lower:
            with np.errstate(divide="ignore", invalid="ignore"):
                terms.append(self.s ** (self.power - 2) if self.power >= 2 else 1.0 / self.s ** (2 - self.power))
        extra = []
        for t in terms:
            extra.append(t)
            if not self.symmetric:
                extra.append(1j * t)
        self._extra = np.array(extra, dtype=complex).reshape(len(extra), self.omega.size).T

    @property
    def n_residual_columns(self) -> int:
        return int(self._extra.shape[1])

    def columns(self, poles: NDArray[np.complex128]) -> NDArray[np.complex128]:
        """Basis functions (n_freq, 2 n_poles + n_residual_columns), two per pole."""
        lam = np.asarray(poles, dtype=complex)
        d1 = 1.0 / (self.s[:, None] - lam[None, :])
        cols = np.empty((self.s.size, 2 * lam.size), dtype=complex)
        if self.symmetric:
            d2 = 1.0 / (self.s[:, None] - lam.conj()[None, :])
            cols[:, 0::2] = d1 + d2
            cols[:, 1::2] = 1j * (d1 - d2)
        else:
            cols[:, 0::2] = d1
            cols[:, 1::2] = 1j * d1
        return np.concatenate([cols, self._extra], axis=1)

    def derivatives(self, poles: NDArray[np.complex128]) -> NDArray[np.complex128]:
        """d(columns of pole k)/d(Re lambda_k, Im lambda_k): (n_poles, 2, n_freq, 2)."""
        lam = np.asarray(poles, dtype=complex)
        g1 = (1.0 / (self.s[:, None] - lam[None, :]) ** 2).T  # (n_poles, n_freq)
        out = np.empty((lam.size, 2, self.s.size, 2), dtype=complex)
        if self.symmetric:
            g2 = (1.0 / (self.s[:, None] - lam.conj()[None, :]) ** 2).T
            out[:, 0, :, 0] = g1 + g2
            out[:, 0, :, 1] = 1j * (g1 - g2)
            out[:, 1, :, 0] = 1j * (g1 - g2)
            out[:, 1, :, 1] = -(g1 + g2)
        else:
            out[:, 0, :, 0] = g1
            out[:, 0, :, 1] = 1j * g1
            out[:, 1, :, 0] = 1j * g1
            out[:, 1, :, 1] = -g1
        return out

    def design(self, poles: NDArray[np.complex128]) -> Design:
        """Stacked real design and its QR factors."""
        cols = self.columns(poles)
        a = np.concatenate([cols.real, cols.imag], axis=0)
        scale = np.sqrt(np.sum(a**2, axis=0))
        scale[scale == 0] = 1.0
        q, r = qr(a / scale, mode="economic")
        diag = np.abs(np.diag(r))
        rank_ok = bool(diag.min() > 1e-12 * diag.max()) if diag.size else True
        return Design(columns=cols, q=q, r=r, scale=scale, rank_ok=rank_ok)

    def unpack(
        self, coef: NDArray[np.float64], n_poles: int
    ) -> tuple[NDArray[np.complex128], NDArray[np.complex128], NDArray[np.complex128]]:
        """Residues (n_poles, n_rhs), upper and lower residuals (n_rhs,) from real coefficients."""
        res = coef[0 : 2 * n_poles : 2] + 1j * coef[1 : 2 * n_poles : 2]
        rest = coef[2 * n_poles :]
        zero = np.zeros(coef.shape[1], dtype=complex)
        step = 1 if self.symmetric else 2
        values = []
        for i in range(0, rest.shape[0], step):
            values.append(rest[i] + (1j * rest[i + 1] if step == 2 else 0.0))
        upper = values.pop(0) if self.upper else zero
        lower = values.pop(0) if self.lower else zero
        return res, np.asarray(upper, dtype=complex), np.asarray(lower, dtype=complex)


def stack(h: NDArray[np.complex128]) -> NDArray[np.float64]:
    """(n_rhs, n_freq) complex -> (2 n_freq, n_rhs) real, real parts first."""
    return np.concatenate([h.real.T, h.imag.T], axis=0)
