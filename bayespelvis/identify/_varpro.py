"""Variable projection for the output-error fit of Eq. 5 (poles nonlinear, residues linear).

For poles ``lambda`` the residues follow by linear least squares (LSFD) and the
fit error is ``r(lambda) = (I - Q Q^T) y`` (``Q``: orthonormal basis of the
stacked design). Kaufman's Jacobian ``dr/dtheta = -(I - Q Q^T) (dPhi/dtheta) c``
is exact for the Gauss-Newton step and for the linearized covariance: it is the
Schur complement of the full (poles + residues) Jacobian, i.e. the residues are
marginalised, not held fixed. Because ``dPhi/dtheta`` touches only the two columns
of one pole, the projected derivatives ``G`` are ``(n_poles, 2, 2 n_freq, 2)``
and every product with the Jacobian costs one matrix product with ``G`` -- the
Jacobian (n_rhs 2 n_freq x 2 n_poles) is never formed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.sparse.linalg import LinearOperator

from bayespelvis.identify._basis import Design, PoleResidueBasis, stack
from bayespelvis.identify._input import BandData

__all__ = ["VarPro"]


class VarPro:
    """Output-error fit error of all FRFs of a band as a function of the poles.

    Parameters
    ----------
    band : BandData
    residuals : tuple of {"lower", "upper"}
    symmetric : bool
        Real system (conjugate partners).
    """

    def __init__(self, band: BandData, residuals: tuple[str, ...], symmetric: bool) -> None:
        keep = np.ones(band.frequency_hz.size, dtype=bool)
        if "lower" in residuals and band.power < 2:
            keep &= band.frequency_hz > 0
        self.keep = keep
        lower, upper = "lower" in residuals, "upper" in residuals
        self.basis = PoleResidueBasis(band.omega[keep], band.power, symmetric, lower, upper)
        h = band.H[:, :, keep].reshape(band.n_out * band.n_in, -1)
        self.y = stack(h)  # (2N, n_rhs)
        self.n_rhs = self.y.shape[1]
        self.n_rows = self.y.shape[0]
        self.basis_poles = 0

    def solve(self, poles: NDArray[np.complex128]) -> tuple[Design, NDArray[np.float64], NDArray[np.float64]]:
        """Design, coefficients (n_col, n_rhs) and fit error (2N, n_rhs) at ``poles``."""
        self.basis_poles = int(np.size(poles))
        design = self.basis.design(poles)
        coef = design.coefficients(self.y)
        resid = design.project_out(self.y)
        return design, coef, resid

    def projected_derivatives(
        self, poles: NDArray[np.complex128], design: Design, index: NDArray[np.intp] | None = None
    ) -> NDArray[np.float64]:
        """``G = (I - Q Q^T) dPhi/d(Re, Im lambda_k)``: (n_poles, 2, 2N, 2), for the poles ``index`` (default all)."""
        lam = np.asarray(poles)
        d = self.basis.derivatives(lam if index is None else lam[index])  # (n_p, 2, N, 2) complex
        n_p = d.shape[0]
        stacked = np.concatenate([d.real, d.imag], axis=2)  # (n_p, 2, 2N, 2)
        flat = np.moveaxis(stacked, 2, 0).reshape(self.n_rows, n_p * 4)
        proj = design.project_out(flat)
        return np.moveaxis(proj.reshape(self.n_rows, n_p, 2, 2), 0, 2)

    @staticmethod
    def normal_matrix(g: NDArray[np.float64], coef: NDArray[np.float64]) -> NDArray[np.float64]:
        """``J^T J`` (2 n_poles, 2 n_poles), parameters ordered (Re lambda_1, Im lambda_1, ...)."""
        n_p = g.shape[0]
        gf = np.moveaxis(g, 2, 0).reshape(g.shape[2], n_p * 4)
        gram = (gf.T @ gf).reshape(n_p, 2, 2, n_p, 2, 2)
        cc = coef[: 2 * n_p].reshape(n_p, 2, -1)
        jtj = np.einsum("kco,ktclud,ldo->ktlu", cc, gram, cc, optimize=True)
        return np.asarray(jtj.reshape(2 * n_p, 2 * n_p))

    def jacobian_operator(
        self,
        g: NDArray[np.float64],
        coef: NDArray[np.float64],
        scale: NDArray[np.float64],
        index: NDArray[np.intp] | None = None,
    ) -> LinearOperator:
        """Kaufman's Jacobian of the flattened fit error (rows (rhs, line)) w.r.t. scaled pole parameters.

        ``scale`` (2 n_free,) multiplies each parameter's column (chain rule of the scaling);
        ``index`` lists the free poles (default all), ``g`` is theirs.
        """
        n_p = g.shape[0]
        gf = np.moveaxis(g, 2, 0).reshape(g.shape[2], n_p * 4)  # (2N, n_p*2*2) index (k, t, c)
        n_total = self.basis_poles if index is not None else n_p
        cc = coef[: 2 * n_total].reshape(n_total, 2, -1)  # (k, c, o)
        if index is not None:
            cc = cc[index]
        n_rows, n_rhs = self.n_rows, self.n_rhs

        def matvec(x: NDArray[np.float64]) -> NDArray[np.float64]:
            xs = (np.ravel(x) * scale).reshape(n_p, 2)
            w = (xs[:, :, None, None] * cc[:, None, :, :]).reshape(n_p * 4, n_rhs)
            return np.asarray(-(gf @ w).T.ravel())

        def rmatvec(yv: NDArray[np.float64]) -> NDArray[np.float64]:
            y = np.reshape(yv, (n_rhs, n_rows)).T
            gy = (gf.T @ y).reshape(n_p, 2, 2, n_rhs)
            out = -np.einsum("ktco,kco->kt", gy, cc)
            return np.asarray(out.ravel() * scale)

        return LinearOperator((n_rhs * n_rows, 2 * n_p), matvec=matvec, rmatvec=rmatvec, dtype=float)
