"""Linearized least squares of a common-denominator rational fraction, by reduced normal equations.

For each output ``o`` (row ``H_o(omega)``, 1 x n_in) the model is the right
matrix fraction ``H_o = B_o(omega) A(omega)^-1`` with polynomial numerators
``B_o = sum_r phi_r beta_or`` (1 x n_in) and one denominator
``A = sum_r phi_r alpha_r`` (n_in x n_in) for all outputs. The linearized
equation error ``w_o (B_o - H_o A)`` is linear in the coefficients; the
numerators are eliminated output by output (the reduced normal equations of
PolyMAX [Peeters et al. 2004]): with ``R_o = Re(X_o^H X_o)``,
``S_o = Re(X_o^H Y_o)``, ``T_o = Re(Y_o^H Y_o)`` (``X_o = w_o phi``,
``Y_o = -w_o phi (x) H_o``), ``M = sum_o (T_o - S_o^T R_o^-1 S_o)`` and the
denominator solves ``M alpha = 0`` with the highest coefficient fixed to the
identity. The real parts make every coefficient real: a real system, poles in
conjugate pairs. ``beta_o = -R_o^-1 S_o alpha`` recovers the numerators.

Two bases:

- ``"z"`` (PolyMAX): ``phi_r = z^r``, ``z = exp(j omega dt)``, ``dt = pi / omega_top``;
  the blocks are Toeplitz in the lag ``s - r``, built from ``2 n + 1`` weighted
  sums ``sum_k w^2 (.) z_k^m`` (one matrix product for all orders).
- ``"chebyshev"`` (RFP, Eq. 4): ``phi_r(s) = j^r T_r(s / (j omega_top))``, a real-coefficient
  polynomial of degree r in ``s`` (``T_r`` has the parity of r), orthogonal in the
  Chebyshev sense on the band (well conditioned where monomials in ``s`` are not);
  ``T_r T_q = (T_{r+q} + T_{|r-q|}) / 2`` gives the blocks from moments up to degree ``2 n``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bayespelvis.errors import ParameterError

__all__ = ["RationalFit", "RationalLS"]


@dataclass(frozen=True)
class RationalFit:
    """Poles and numerator-based shapes of one model order.

    Attributes
    ----------
    order : int
    poles : (n_poles,) complex ndarray, rad/s
        All roots of ``det A``, mapped to the s-plane.
    shapes : (n_out, n_poles) complex ndarray
        ``B_o(lambda) v`` with ``A(lambda) v = 0``: proportional to the mode shape.
    participation : (n_in, n_poles) complex ndarray
        ``v``.
    """

    order: int
    poles: NDArray[np.complex128]
    shapes: NDArray[np.complex128]
    participation: NDArray[np.complex128]


class RationalLS:
    """Reduced normal equations for all orders up to ``order_max``.

    Parameters
    ----------
    omega : (n_freq,) ndarray, rad/s
    H : (n_out, n_in, n_freq) complex ndarray
    weights : (n_out, n_freq) ndarray
        ``w_o(omega)``.
    order_max : int
    basis : {"z", "chebyshev"}
    """

    def __init__(
        self,
        omega: NDArray[np.float64],
        H: NDArray[np.complex128],
        weights: NDArray[np.float64],
        order_max: int,
        basis: str,
    ) -> None:
        if basis not in ("z", "chebyshev"):
            raise ParameterError(f"basis {basis!r} must be 'z' or 'chebyshev'")
        self.basis = basis
        self.omega = omega
        self.n_out, self.n_in, _ = H.shape
        self.order_max = int(order_max)
        self.omega_top = float(omega[-1])
        self.dt = np.pi / self.omega_top
        scale = np.sqrt(np.mean(np.abs(H) ** 2)) or 1.0
        h = H / scale
        w2 = weights**2  # (n_out, F)
        n = self.order_max
        if basis == "z":
            lags = np.arange(-n, n + 1)
            kernel = np.exp(1j * np.outer(lags, omega * self.dt))  # (2n+1, F)
        else:
            x = np.clip(omega / self.omega_top, -1.0, 1.0)
            kernel = np.cos(np.outer(np.arange(2 * n + 1), np.arccos(x))).astype(complex)  # T_k(x)
        self._r = kernel @ w2.T  # (L, n_out)
        wh = w2[:, None, :] * h  # (n_out, n_in, F)
        self._s = (kernel @ wh.reshape(-1, wh.shape[-1]).T).reshape(-1, self.n_out, self.n_in)
        prod = w2[:, None, None, :] * h.conj()[:, :, None, :] * h[:, None, :, :]
        self._t = (kernel @ prod.reshape(-1, prod.shape[-1]).T).reshape(-1, self.n_out, self.n_in, self.n_in)
        self._t_sum = self._t.sum(axis=1)
        self.scale = scale

    def _blocks(self, n: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``R`` (n_out, n+1, n+1), ``S`` (n_out, n+1, (n+1) n_in), ``sum_o T_o`` ((n+1) n_in, (n+1) n_in)."""
        r = np.arange(n + 1)
        ni = self.n_in
        if self.basis == "z":
            lag = r[None, :] - r[:, None] + self.order_max
            rr = self._r[lag].real  # (n+1, n+1, n_out)
            ss = -self._s[lag].real  # (n+1, n+1, n_out, n_in)
            tt = self._t_sum[lag].real  # (n+1, n+1, n_in, n_in)
        else:
            hi = r[:, None] + r[None, :]
            lo = np.abs(r[:, None] - r[None, :])
            ph = (1j ** ((r[None, :] - r[:, None]) % 4))[:, :, None]
            rr = (ph * (self._r[hi] + self._r[lo]) / 2).real
            ss = -(ph[..., None] * (self._s[hi] + self._s[lo]) / 2).real
            tt = (ph[..., None] * (self._t_sum[hi] + self._t_sum[lo]) / 2).real
        R = np.moveaxis(rr, 2, 0)  # (n_out, n+1, n+1)
        S = np.moveaxis(ss, 2, 0).reshape(self.n_out, n + 1, (n + 1) * ni)  # columns (q, i)
        T = np.transpose(tt, (0, 2, 1, 3)).reshape((n + 1) * ni, (n + 1) * ni)  # rows (r, i), cols (q, j)
        return R, S, T

    def fit(self, n: int, noise_power: float = 0.0) -> RationalFit:
        """Denominator, poles and shapes of order ``n``.

        Parameters
        ----------
        n : int
        noise_power : float
            ``E|e|^2`` of the FRF noise (FRF units squared), white and equal on all
            FRFs. The noise adds ``E|e|^2 (1 - (n+1)/(2 n_freq)) sum_o R_o (x) I`` to
            ``M`` (errors in the variables ``H A``), which biases the poles
            (damping above all); this expectation is subtracted (bias-compensated
            least squares). 0: plain least squares.
        """
        ni = self.n_in
        R, S, T = self._blocks(n)
        X = np.linalg.solve(R, S)  # R^-1 S, (n_out, n+1, (n+1) n_in)
        M = T - np.einsum("oka,okb->ab", S, X)
        if noise_power > 0:
            c = 1.0 - (n + 1) / (2.0 * self.omega.size)
            M = M - c * noise_power / self.scale**2 * np.kron(R.sum(axis=0), np.eye(ni))
        m = n * ni
        alpha_low = -np.linalg.solve(M[:m, :m], M[:m, m:])
        alpha = np.vstack([alpha_low, np.eye(ni)])  # ((n+1) n_in, n_in)
        beta = -X @ alpha  # (n_out, n+1, n_in)
        blocks = alpha.reshape(n + 1, ni, ni)
        roots, vecs = self._roots(blocks)
        roots = roots.astype(complex)
        poles: NDArray[np.complex128]
        phi: NDArray[np.complex128]
        if self.basis == "z":
            with np.errstate(divide="ignore", invalid="ignore"):
                poles = np.asarray(np.log(roots) / self.dt, dtype=complex)
            phi = roots[None, :] ** np.arange(n + 1)[:, None]  # (n+1, n_poles)
        else:
            poles = 1j * self.omega_top * roots
            phi = np.cos(np.arange(n + 1)[:, None] * np.arccos(roots)[None, :])
            phi = phi * (1j ** (np.arange(n + 1) % 4))[:, None]
        # B_o(root) v: (n_out, n_poles)
        b_at = np.einsum("rp,ori->oip", phi, beta)
        shapes = np.einsum("oip,ip->op", b_at, vecs) * self.scale
        return RationalFit(order=n, poles=poles, shapes=shapes, participation=vecs)

    def _roots(self, blocks: NDArray[np.float64]) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """Eigenvalues and right null vectors ``v`` (n_in, n_poles) of the matrix polynomial."""
        n = blocks.shape[0] - 1
        ni = self.n_in
        big = np.zeros((n * ni, n * ni), dtype=complex)
        if self.basis == "z":
            for k in range(n - 1):
                big[k * ni : (k + 1) * ni, (k + 1) * ni : (k + 2) * ni] = np.eye(ni)
            big[(n - 1) * ni :, :] = -np.hstack(list(blocks[:n]))
        else:
            # colleague matrix of sum_k C_k T_k(x), C_k = j^k alpha_k
            c = blocks.astype(complex) * (1j ** (np.arange(n + 1) % 4))[:, None, None]
            cn_inv = np.linalg.inv(c[n])
            if n == 1:
                big[:, :] = -cn_inv @ c[0]
            else:
                big[0:ni, ni : 2 * ni] = np.eye(ni)
                for k in range(1, n - 1):
                    big[k * ni : (k + 1) * ni, (k - 1) * ni : k * ni] = 0.5 * np.eye(ni)
                    big[k * ni : (k + 1) * ni, (k + 1) * ni : (k + 2) * ni] = 0.5 * np.eye(ni)
                last = -0.5 * np.hstack([cn_inv @ c[k] for k in range(n)])
                last[:, (n - 2) * ni : (n - 1) * ni] += 0.5 * np.eye(ni)
                big[(n - 1) * ni :, :] = last
        vals, vecs = np.linalg.eig(big)
        v = vecs[:ni, :]
        return vals, v
