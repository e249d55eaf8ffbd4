"""Eigenpairs of ``K phi = lambda M phi`` (symmetric ``K``, symmetric positive definite ``M``), stacked.

Shared by the modal route (:mod:`bayespelvis.frf.modal_route`) and modal damping
(:mod:`bayespelvis.frf.modal_damping`): one implementation of the undamped modes.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from bayespelvis.errors import SpectrumError

__all__ = ["_cholesky_basis", "_eigh"]


@functools.cache
def _dsyev_lwork(n: int) -> int:
    return int(lapack.dsyev_lwork(n)[0])


def _eigh(k: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``numpy.linalg.eigh`` of a stack of symmetric matrices; one matrix straight through LAPACK.

    For a single 18 x 18 matrix the direct call to ``dsyev`` (implicit QL/QR,
    measured 23 us against 29 us for ``numpy.linalg.eigh``) saves the array
    handling of the gufunc; the transpose of the symmetric C-ordered matrix is
    the Fortran-ordered matrix, so nothing is copied.
    """
    if k.shape[0] != 1:
        return np.linalg.eigh(k)
    lam, q, info = lapack.dsyev(k[0].T, compute_v=1, lower=1, lwork=_dsyev_lwork(k.shape[1]), overwrite_a=1)
    if info != 0:  # pragma: no cover - dsyev fails only on NaN/inf, which numpy reports the same way
        return np.linalg.eigh(k)
    return lam[None], q[None]


def _cholesky_basis(k: NDArray[np.float64], m: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eigenpairs of ``K phi = lambda M phi`` for a general symmetric positive definite ``M`` (stacks).

    With ``M = L L^T`` (Cholesky), ``L^-1 K L^-T q = lambda q`` is a standard symmetric
    problem and ``Phi = L^-T Q`` is mass-normalised. One vector goes straight through
    LAPACK (``dpotrf``, ``dtrtri``: ~3.5 us for 18 x 18, then :func:`_eigh`); a batch
    through NumPy's stacked ``cholesky`` and ``inv``. Cost beyond the diagonal case:
    ``n^3 / 3`` (Cholesky) + ``n^3 / 3`` (triangular inverse) + ``3 n^3`` (two products
    and the back-transform) flops, ~20 kflop for ``n = 18``.
    """
    if k.shape[0] == 1:
        low, info = lapack.dpotrf(m[0], lower=1, clean=1)
        if info == 0:
            low, info = lapack.dtrtri(low, lower=1, overwrite_c=1)
        if info != 0:
            raise SpectrumError(f"the mass matrix is not positive definite (LAPACK info {info})")
        li = low[None]
    else:
        try:
            li = np.linalg.inv(np.linalg.cholesky(m))
        except np.linalg.LinAlgError:
            raise SpectrumError("the mass matrix is not positive definite") from None
    lit = np.swapaxes(li, -1, -2)
    lam, q = _eigh(li @ k @ lit)
    return lam, lit @ q
