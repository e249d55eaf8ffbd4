"""The compiled (numba) loops of the modal route's fast path; imported only by :mod:`bayespelvis.frf._kernel`.

The mathematics is that of :mod:`bayespelvis.frf.modal_route` (its module docstring derives it); this
module holds the same steps as loops that numba compiles once per machine (``cache=True``), so that
NumPy's per-call overhead and its GIL-holding small-matrix loops drop out. Per parameter vector:

* ``K`` (and ``M``) from their bases, the symmetric eigenproblem (``M^-1/2`` scaling for a diagonal
  ``M``, else the Cholesky factor ``M = L L^T``), ``U = F Phi``, ``T Phi``, ``Phi^T b``;

per block of lines (:data:`LINE_BLOCK`, the unit of parallel work with the vectors):

* ``D^-1``, the capacitance in the symmetric form ``B = I + j S G S`` with ``G = U D^-1 U^T`` and
  ``S = (c_C / j W)^(1/2)`` (``B (S z) = S y`` is the system ``(I + U D^-1 U^T Wt) z = y`` scaled by
  ``S`` on both sides; ``Wt z = j S (S z)`` needs no ``S^-1``, so zero dashpots stay allowed),
* ``B`` factored as ``L D L^T`` without pivoting: its Hermitian part is ``I``, so every leading minor
  is nonsingular and the growth is bounded (a complex symmetric matrix with positive definite real
  part), and ``||B^-1|| <= 1``,
* ``x' = D^-1 (Phi^T b - U^T Wt z)``, the outputs ``T Phi x'``, and optionally the weighted sum of
  squares of their residuals against data (the Gaussian likelihoods).

Loops over a block keep the lines innermost (structure of arrays), so that LLVM vectorises them.
Every function has one signature (``float64``/``complex128`` C arrays, ``int64`` scalars).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "JACOBIAN_BLOCK",
    "LINE_BLOCK",
    "STATUS_NEGATIVE",
    "STATUS_OK",
    "STATUS_PIVOT",
    "STATUS_UNSAFE",
    "fast_batch",
    "fast_factors",
    "fast_jacobian",
]

#: Lines per block: the work arrays of a block (~30 kB) stay in the L1/L2 cache.
LINE_BLOCK = 128
#: Lines per block of the Jacobian (its work arrays, ~100 kB for 20 parameters, stay in the cache).
JACOBIAN_BLOCK = 8
#: Per-vector status: the kernel's result is valid.
STATUS_OK = 0
#: Some line falls within the Woodbury margin of an undamped natural frequency (the caller solves directly).
STATUS_UNSAFE = 1
#: A dashpot weight times ``c_C / j`` is negative (no real ``S``), or ``M`` is not positive definite:
#: the caller takes the NumPy path (which reports a bad mass matrix).
STATUS_NEGATIVE = 2
#: A pivot of ``L D L^T`` vanished (cannot happen for ``B = I + j K``; kept as a guard).
STATUS_PIVOT = 3


@njit(cache=True, nogil=True, error_model="numpy")
def _basis(
    tt: np.ndarray,
    dims: np.ndarray,
    k_flat: np.ndarray,
    k_const: np.ndarray,
    m_diag: np.ndarray,
    m_flat: np.ndarray,
    m_const: np.ndarray,
    stacked: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """``lam`` (n,), ``Phi`` (n, n), ``stacked @ Phi`` of one gathered vector ``tt``; False if ``M`` is not SPD."""
    n = k_const.shape[0]
    nk, nm = dims[0], dims[1]
    k = k_const.copy()
    for p in range(nk):
        t = tt[p]
        for i in range(n):
            for j in range(n):
                k[i, j] += t * k_flat[p, i * n + j]
    ok = True
    if m_diag.shape[0] > 0:
        s = np.zeros(n)
        for p in range(nm):
            t = tt[nk + p]
            for i in range(n):
                s[i] += t * m_diag[p, i]
        for i in range(n):
            if not s[i] > 0.0:
                return np.zeros(n), np.zeros((n, n)), np.zeros((stacked.shape[0], n)), False
            s[i] = 1.0 / np.sqrt(s[i])
        for i in range(n):
            for j in range(n):
                k[i, j] *= s[i] * s[j]
        lam, q = np.linalg.eigh(k)
        phi = q.copy()
        for i in range(n):
            for j in range(n):
                phi[i, j] *= s[i]
    else:
        m = m_const.copy()
        for p in range(nm):
            t = tt[nk + p]
            for i in range(n):
                for j in range(n):
                    m[i, j] += t * m_flat[p, i * n + j]
        li, ok = _cholesky_inverse(m)
        if not ok:
            return np.zeros(n), np.zeros((n, n)), np.zeros((stacked.shape[0], n)), False
        a = li @ k @ li.T
        lam, q = np.linalg.eigh(a)
        phi = li.T @ q
    return lam, phi, stacked @ phi, ok


@njit(cache=True, nogil=True, error_model="numpy")
def _cholesky_inverse(m: np.ndarray) -> tuple[np.ndarray, bool]:
    """``L^-1`` of ``M = L L^T`` (lower triangular, (n, n)); False when ``M`` is not positive definite."""
    n = m.shape[0]
    low = np.zeros((n, n))
    for j in range(n):
        d = m[j, j]
        for k in range(j):
            d -= low[j, k] * low[j, k]
        if not d > 0.0:
            return low, False
        d = np.sqrt(d)
        low[j, j] = d
        for i in range(j + 1, n):
            v = m[i, j]
            for k in range(j):
                v -= low[i, k] * low[j, k]
            low[i, j] = v / d
    inv = np.zeros((n, n))
    for j in range(n):  # forward substitution, column j of L^-1
        inv[j, j] = 1.0 / low[j, j]
        for i in range(j + 1, n):
            v = 0.0
            for k in range(j, i):
                v -= low[i, k] * inv[k, j]
            inv[i, j] = v / low[i, i]
    return inv, True


@njit(cache=True, nogil=True, error_model="numpy")
def _capacitance(
    lam: np.ndarray,
    uu: np.ndarray,
    sw: np.ndarray,
    ck: np.ndarray,
    cm: np.ndarray,
    cci: np.ndarray,
    e: np.ndarray,
    sq: np.ndarray,
    br: np.ndarray,
    bi: np.ndarray,
    cr: np.ndarray,
    ci: np.ndarray,
) -> tuple[float, int]:
    """``D^-1`` into ``e`` (n, nf), ``S`` into ``sq`` (r, nf), ``B = L D L^T`` factored into ``br + j bi``
    (packed lower triangle), ``S z = B^-1 S y`` into ``cr + j ci`` (r, nf), on one block of lines.

    ``uu`` (r (r + 1) / 2 + r, n): rows ``U_i U_j`` (i >= j, packed) then ``U_i Phi^T b``; ``sw`` (r,):
    ``sqrt(w)``. Returns ``max |D^-1|`` on the block and a status.
    """
    n, nf = e.shape
    r = sw.shape[0]
    npair = r * (r + 1) // 2
    emax = 0.0
    for i in range(n):
        li = lam[i]
        for f in range(nf):
            v = 1.0 / (li * ck[f] + cm[f])
            e[i, f] = v
            a = abs(v)
            if a > emax:
                emax = a
    for f in range(nf):
        if cci[f] < 0.0:
            return emax, STATUS_NEGATIVE
    g = np.dot(uu, e)  # U D^-1 U^T (packed) and y = U D^-1 Phi^T b, (r (r + 1) / 2 + r, nf), BLAS
    for i in range(r):
        for f in range(nf):
            sq[i, f] = sw[i] * np.sqrt(cci[f])
    # B = I + j S G S, rhs c = S y (real)
    for i in range(r):
        for j in range(i + 1):
            p = i * (i + 1) // 2 + j
            for f in range(nf):
                br[p, f] = 0.0
                bi[p, f] = sq[i, f] * sq[j, f] * g[p, f]
        pd = i * (i + 1) // 2 + i
        for f in range(nf):
            br[pd, f] = 1.0
            cr[i, f] = sq[i, f] * g[npair + i, f]
            ci[i, f] = 0.0
    status = _ldlt(br, bi, r)
    if status == STATUS_OK:
        _ldlt_solve(br, bi, cr, ci, r)
    return emax, status


@njit(cache=True, nogil=True, error_model="numpy")
def _response(
    u: np.ndarray,
    bq: np.ndarray,
    e: np.ndarray,
    sq: np.ndarray,
    cr: np.ndarray,
    ci: np.ndarray,
    xr: np.ndarray,
    xi: np.ndarray,
) -> None:
    """``x' = D^-1 (Phi^T b - U^T Wt z)`` into ``xr + j xi`` (n, nf) from ``S z = cr + j ci``.

    ``-Wt z = -j S (S z)``: real part ``S ci``, imaginary part ``-S cr``.
    """
    n, nf = xr.shape
    r = u.shape[0]
    vr = np.empty((r, nf))
    vi = np.empty((r, nf))
    for i in range(r):
        for f in range(nf):
            vr[i, f] = sq[i, f] * ci[i, f]
            vi[i, f] = -sq[i, f] * cr[i, f]
    for k in range(n):
        b0 = bq[k]
        for f in range(nf):
            xr[k, f] = b0
            xi[k, f] = 0.0
        for i in range(r):
            a = u[i, k]
            for f in range(nf):
                xr[k, f] += a * vr[i, f]
                xi[k, f] += a * vi[i, f]
        for f in range(nf):
            xr[k, f] *= e[k, f]
            xi[k, f] *= e[k, f]


@njit(cache=True, nogil=True, error_model="numpy")
def _ldlt(br: np.ndarray, bi: np.ndarray, r: int) -> int:
    """``B = L D L^T`` in place on every line (complex symmetric, packed lower triangle (r (r+1)/2, nf)).

    Right-looking, without pivoting; the strict lower triangle becomes ``L``, the diagonal ``D``.
    """
    nf = br.shape[1]
    lr_ = np.empty((r, nf))
    li_ = np.empty((r, nf))
    for k in range(r):
        pk = k * (k + 1) // 2 + k
        for f in range(nf):
            if br[pk, f] == 0.0 and bi[pk, f] == 0.0:
                return STATUS_PIVOT
        for i in range(k + 1, r):  # column k of L: l_ik = B_ik / d_k (B_ik kept until the update is done)
            pik = i * (i + 1) // 2 + k
            for f in range(nf):
                dr = br[pk, f]
                di = bi[pk, f]
                den = dr * dr + di * di
                ar = br[pik, f]
                ai = bi[pik, f]
                lr_[i, f] = (ar * dr + ai * di) / den
                li_[i, f] = (ai * dr - ar * di) / den
        for i in range(k + 1, r):
            for j in range(k + 1, i + 1):  # B_ij -= l_ik B_jk
                pij = i * (i + 1) // 2 + j
                pjk = j * (j + 1) // 2 + k
                for f in range(nf):
                    ar = br[pjk, f]
                    ai = bi[pjk, f]
                    br[pij, f] -= lr_[i, f] * ar - li_[i, f] * ai
                    bi[pij, f] -= lr_[i, f] * ai + li_[i, f] * ar
        for i in range(k + 1, r):
            pik = i * (i + 1) // 2 + k
            for f in range(nf):
                br[pik, f] = lr_[i, f]
                bi[pik, f] = li_[i, f]
    return STATUS_OK


@njit(cache=True, nogil=True, error_model="numpy")
def _ldlt_solve(br: np.ndarray, bi: np.ndarray, cr: np.ndarray, ci: np.ndarray, r: int) -> None:
    """Solve ``L D L^T x = c`` in place on every line (factors of :func:`_ldlt`); ``c`` (r, nf) becomes ``x``."""
    nf = br.shape[1]
    for k in range(r):  # L y = c
        for i in range(k + 1, r):
            pik = i * (i + 1) // 2 + k
            for f in range(nf):
                lr = br[pik, f]
                li = bi[pik, f]
                cr[i, f] -= lr * cr[k, f] - li * ci[k, f]
                ci[i, f] -= lr * ci[k, f] + li * cr[k, f]
    for k in range(r):  # D w = y
        pk = k * (k + 1) // 2 + k
        for f in range(nf):
            dr = br[pk, f]
            di = bi[pk, f]
            den = dr * dr + di * di
            ar = cr[k, f]
            ai = ci[k, f]
            cr[k, f] = (ar * dr + ai * di) / den
            ci[k, f] = (ai * dr - ar * di) / den
    for k in range(r - 1, -1, -1):  # L^T x = w
        for i in range(k + 1, r):
            pik = i * (i + 1) // 2 + k
            for f in range(nf):
                lr = br[pik, f]
                li = bi[pik, f]
                cr[k, f] -= lr * cr[i, f] - li * ci[i, f]
                ci[k, f] -= lr * ci[i, f] + li * cr[i, f]


@njit(cache=True, nogil=True, error_model="numpy")
def _emit(
    h: np.ndarray, m: int, f0: int, factor: np.ndarray, observed: np.ndarray, weights: np.ndarray, out: np.ndarray
) -> float:
    """Outputs of a block, ``h`` (n_sel, 2 m) real | imaginary: through the output laws' ``factor`` (n_sel or 1,
    F; empty: none), then the weighted squares against ``observed`` (n_sel, F) or, when it is empty, into
    ``out`` (n_sel, F) at lines ``f0 ...``. Returns the sum of squares (0 in FRF mode)."""
    ss = 0.0
    for o in range(h.shape[0]):
        hr = h[o, :m]
        hi = h[o, m:]
        if factor.shape[0] > 0:
            fo = min(o, factor.shape[0] - 1)
            for f in range(m):
                z = factor[fo, f0 + f]
                t = hr[f] * z.real - hi[f] * z.imag
                hi[f] = hr[f] * z.imag + hi[f] * z.real
                hr[f] = t
        if observed.shape[0] > 0:
            for f in range(m):
                d = observed[o, f0 + f]
                dr = hr[f] - d.real
                di = hi[f] - d.imag
                ss += weights[0] * dr * dr + weights[1] * di * di
        else:
            for f in range(m):
                out[o, f0 + f] = complex(hr[f], hi[f])
    return ss


@njit(cache=True, nogil=True, error_model="numpy")
def _coefficients(tt: np.ndarray, off: int, base: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """``c_K, c_M, c_C / j`` (3, F) of one vector: ``base + tl @ slope`` (``tl = tt[off:]``)."""
    c = base.copy()
    nl = slope.shape[0]
    nf = base.shape[1]
    for p in range(nl):
        t = tt[off + p]
        for row in range(3):
            for f in range(nf):
                c[row, f] += t * slope[p, row * nf + f]
    return c


@njit(cache=True, nogil=True, error_model="numpy")
def _vector(
    tt: np.ndarray,
    dims: np.ndarray,
    k_flat: np.ndarray,
    k_const: np.ndarray,
    m_diag: np.ndarray,
    m_flat: np.ndarray,
    m_const: np.ndarray,
    c_weights: np.ndarray,
    stacked: np.ndarray,
    coef_base: np.ndarray,
    coef_slope: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, int]:
    """Everything of one gathered vector ``tt`` that does not depend on the line.

    Returns ``lam`` (n,), ``Phi`` (n, n), ``stacked @ Phi`` (r + n_sel + 1, n), the rows ``uu`` of
    :func:`_capacitance`, ``sqrt(w)`` (r,), ``c_K, c_M, c_C / j`` (3, F), the guard's scale
    ``max|c_K| max|lam| + max|c_M|`` and a status.
    """
    n = k_const.shape[0]
    r = c_weights.shape[1]
    nsel = stacked.shape[0] - r - 1
    npair = r * (r + 1) // 2
    nf = coef_base.shape[1]
    lam, phi, rq, ok = _basis(tt, dims, k_flat, k_const, m_diag, m_flat, m_const, stacked)
    status = STATUS_OK if ok else STATUS_NEGATIVE
    off_c = dims[0] + dims[1]
    sw = np.empty(r)
    for i in range(r):
        w = 0.0
        for p in range(dims[2]):
            w += tt[off_c + p] * c_weights[p, i]
        if w < 0.0:
            status = STATUS_NEGATIVE
            w = 0.0
        sw[i] = np.sqrt(w)
    uu = np.empty((npair + r, n))
    for i in range(r):
        for j in range(i + 1):
            p = i * (i + 1) // 2 + j
            for k in range(n):
                uu[p, k] = rq[i, k] * rq[j, k]
        for k in range(n):
            uu[npair + i, k] = rq[i, k] * rq[r + nsel, k]
    c = _coefficients(tt, off_c + dims[2], coef_base, coef_slope)
    lmax = 0.0
    for i in range(n):
        lmax = max(lmax, abs(lam[i]))
    ckmax = 0.0
    cmmax = 0.0
    for f in range(nf):
        ckmax = max(ckmax, abs(c[0, f]))
        cmmax = max(cmmax, abs(c[1, f]))
    return lam, phi, rq, uu, sw, c, ckmax * lmax + cmmax, status


@njit(cache=True, nogil=True, error_model="numpy")
def fast_factors(
    tt: np.ndarray,
    dims: np.ndarray,
    k_flat: np.ndarray,
    k_const: np.ndarray,
    m_diag: np.ndarray,
    m_flat: np.ndarray,
    m_const: np.ndarray,
    c_weights: np.ndarray,
    stacked: np.ndarray,
    coef_base: np.ndarray,
    coef_slope: np.ndarray,
    margin: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """The Woodbury factors of one gathered vector ``tt`` (n_gather,) for the analytic derivatives.

    Constants as :func:`fast_batch`. Returns ``lam`` (n,), ``Phi`` (n, n), ``stacked @ Phi``,
    ``c_K, c_M, c_C / j`` (3, F), ``D^-1`` (n, F), ``Wt (I + U D^-1 U^T Wt)^-1 = j S B^-1 S``
    (F, r, r) complex, ``x'`` (n, F) complex and a status (``STATUS_UNSAFE`` by the margin's test).
    """
    n = k_const.shape[0]
    r = c_weights.shape[1]
    nsel = stacked.shape[0] - r - 1
    npair = r * (r + 1) // 2
    nf = coef_base.shape[1]
    lam, phi, rq, uu, sw, c, scale, status = _vector(
        tt, dims, k_flat, k_const, m_diag, m_flat, m_const, c_weights, stacked, coef_base, coef_slope
    )
    e = np.empty((n, nf))
    wainv = np.zeros((nf, r, r), dtype=np.complex128)
    xq = np.empty((n, nf), dtype=np.complex128)
    if status != STATUS_OK:
        return lam, phi, rq, c, e, wainv, xq, status
    sq = np.empty((r, nf))
    br = np.empty((npair, nf))
    bi = np.empty((npair, nf))
    cr = np.empty((r, nf))
    ci = np.empty((r, nf))
    emax, status = _capacitance(lam, uu, sw, c[0], c[1], c[2], e, sq, br, bi, cr, ci)
    if status != STATUS_OK:
        return lam, phi, rq, c, e, wainv, xq, status
    if emax * margin * scale >= 1.0:
        return lam, phi, rq, c, e, wainv, xq, STATUS_UNSAFE
    for j in range(r):  # column j of B^-1, then Wt A^-1 = j S B^-1 S
        for i in range(r):
            for f in range(nf):
                cr[i, f] = 1.0 if i == j else 0.0
                ci[i, f] = 0.0
        _ldlt_solve(br, bi, cr, ci, r)
        for i in range(r):
            for f in range(nf):
                s2 = sq[i, f] * sq[j, f]
                wainv[f, i, j] = complex(-s2 * ci[i, f], s2 * cr[i, f])
    # x' = D^-1 Phi^T b - D^-1 U^T (Wt A^-1) U D^-1 Phi^T b through the factors the derivatives use (as NumPy's
    # factorize does; the FRFs of fast_batch solve B once instead, so the two differ in rounding only)
    eb = np.empty((n, nf))
    for k in range(n):
        for f in range(nf):
            eb[k, f] = e[k, f] * rq[r + nsel, k]
    y = np.dot(np.ascontiguousarray(rq[:r]), eb)  # U D^-1 Phi^T b, (r, nf)
    wy = np.zeros((r, nf), dtype=np.complex128)  # Wt A^-1 U D^-1 Phi^T b
    for f in range(nf):
        for i in range(r):
            for j in range(r):
                wy[i, f] += wainv[f, i, j] * y[j, f]
    for k in range(n):
        for f in range(nf):
            acc = 0j
            for i in range(r):
                acc += rq[i, k] * wy[i, f]
            xq[k, f] = eb[k, f] - e[k, f] * acc
    return lam, phi, rq, c, e, wainv, xq, STATUS_OK


@njit(cache=True, nogil=True, error_model="numpy")
def fast_batch(
    tt: np.ndarray,
    dims: np.ndarray,
    k_flat: np.ndarray,
    k_const: np.ndarray,
    m_diag: np.ndarray,
    m_flat: np.ndarray,
    m_const: np.ndarray,
    c_weights: np.ndarray,
    stacked: np.ndarray,
    coef_base: np.ndarray,
    coef_slope: np.ndarray,
    factor: np.ndarray,
    observed: np.ndarray,
    weights: np.ndarray,
    out: np.ndarray,
    blocks: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Structural FRFs or weighted sums of squares of the residuals for a batch of vectors (the fast path).

    Parameters
    ----------
    tt : (B, n_gather) float64
        Gathered parameters ``[stiffness | mass | dashpot | law]`` of each vector.
    dims : (4,) int64
        Sizes of those four groups.
    k_flat, m_flat : (n_k, n*n), (n_m, n*n) float64
        Bases of ``K`` and ``M``; ``k_const``, ``m_const`` (n, n) their constant parts (zeros if none).
    m_diag : (n_m, n) or (0, n) float64
        Diagonals of the bases of a diagonal ``M`` (empty: the Cholesky route).
    c_weights : (n_c, r) float64
        ``w = t_c @ c_weights``.
    stacked : (r + n_sel + 1, n) float64
        ``[F; T_sel; b^T]``.
    coef_base : (3, F), coef_slope : (n_law, 3 F) float64
        ``c_K, c_M, c_C / j = base + t_law @ slope``.
    factor : (B or 1, n_sel or 1, F) or (0, 0, 0) complex128
        Output-law factor applied before the residuals (empty: none).
    observed : (n_sel, F) complex128 or (0, 0)
        Data; empty: the FRFs are written to ``out``.
    weights : (3,) float64
        Weights of the squared real and imaginary residuals, then the Woodbury margin
        (``modal_route.WOODBURY_MARGIN``).
    out : (B, n_sel, F) complex128 or (0, 0, 0)
        Where the FRFs go (FRF mode).
    blocks : (2,) int64
        The range ``[first, last)`` of blocks of :data:`LINE_BLOCK` lines to compute (threads share
        the lines of one vector this way); the guard's scale comes from all lines.

    Returns
    -------
    ss : (B,) float64
        Weighted sums of squares over the blocks (likelihood mode; zeros in FRF mode).
    status : (B,) int64
        ``STATUS_*`` per vector (``STATUS_UNSAFE`` when a line of the blocks is within the margin).
    """
    nb = tt.shape[0]
    n = k_const.shape[0]
    r = c_weights.shape[1]
    nsel = stacked.shape[0] - r - 1
    nf = coef_base.shape[1]
    npair = r * (r + 1) // 2
    blk0 = blocks[0]
    nblk = blocks[1] - blocks[0]
    lams = np.empty((nb, n))
    rqs = np.empty((nb, stacked.shape[0], n))
    uus = np.empty((nb, npair + r, n))
    sws = np.empty((nb, r))
    coefs = np.empty((nb, 3, nf))
    status = np.zeros(nb, dtype=np.int64)
    scales = np.empty(nb)
    for b in range(nb):
        lam, _phi, rq, uu, sw, c, scale, st = _vector(
            tt[b], dims, k_flat, k_const, m_diag, m_flat, m_const, c_weights, stacked, coef_base, coef_slope
        )
        lams[b] = lam
        rqs[b] = rq
        uus[b] = uu
        sws[b] = sw
        coefs[b] = c
        scales[b] = scale
        status[b] = st
    part_ss = np.zeros((nb, nblk))
    part_e = np.zeros((nb, nblk))
    part_s = np.zeros((nb, nblk), dtype=np.int64)
    likelihood = observed.shape[0] > 0
    laws = factor.shape[0] > 0
    for job in range(nb * nblk):
        b = job // nblk
        blk = job % nblk
        if status[b] != STATUS_OK:
            continue
        f0 = (blk0 + blk) * LINE_BLOCK
        f1 = min(nf, f0 + LINE_BLOCK)
        m = f1 - f0
        x = np.empty((n, 2 * m))  # x' = [real | imaginary parts]
        e = np.empty((n, m))
        sq = np.empty((r, m))
        br = np.empty((npair, m))
        bi = np.empty((npair, m))
        cr = np.empty((r, m))
        ci = np.empty((r, m))
        rq = rqs[b]
        c = coefs[b]
        emax, st = _capacitance(lams[b], uus[b], sws[b], c[0, f0:f1], c[1, f0:f1], c[2, f0:f1], e, sq, br, bi, cr, ci)
        part_e[b, blk] = emax
        part_s[b, blk] = st
        if st != STATUS_OK:
            continue
        _response(rq[:r], rq[r + nsel], e, sq, cr, ci, x[:, :m], x[:, m:])
        h = np.dot(np.ascontiguousarray(rq[r : r + nsel]), x)  # T Phi x', (n_sel, 2 m), BLAS
        fb = min(b, factor.shape[0] - 1)
        ss = _emit(
            h,
            m,
            f0,
            factor[fb] if laws else factor[0:0, 0],
            observed,
            weights,
            out[b] if not likelihood else out[0:0, 0],
        )
        part_ss[b, blk] = ss
    ss_out = np.zeros(nb)
    for b in range(nb):
        emax = 0.0
        for blk in range(nblk):
            ss_out[b] += part_ss[b, blk]
            emax = max(emax, part_e[b, blk])
            if status[b] == STATUS_OK and part_s[b, blk] != STATUS_OK:
                status[b] = part_s[b, blk]
        if status[b] == STATUS_OK and emax * weights[2] * scales[b] >= 1.0:
            status[b] = STATUS_UNSAFE
    return ss_out, status


@njit(cache=True, nogil=True, error_model="numpy")
def _carve(work: np.ndarray, n: int, r: int, nsel: int, fp: int) -> tuple[np.ndarray, ...]:
    """Ten (rows, fp) views of ``work``: V (re, im, n rows), U V, Q (r rows each), R (n), H (n_sel)."""
    rows = (n, n, r, r, r, r, n, n, nsel, nsel)
    views = []
    at = 0
    for k in rows:
        views.append(work[at : at + k * fp].reshape(k, fp))
        at += k * fp
    return views[0], views[1], views[2], views[3], views[4], views[5], views[6], views[7], views[8], views[9]


@njit(cache=True, nogil=True, error_model="numpy")
def fast_jacobian(
    phi: np.ndarray,
    mats: np.ndarray,
    owner: np.ndarray,
    n_par: int,
    coef: np.ndarray,
    e: np.ndarray,
    rq: np.ndarray,
    r: int,
    wainv: np.ndarray,
    xq: np.ndarray,
    dh: np.ndarray,
    work: np.ndarray,
) -> None:
    """Structural derivatives ``dH/dp = T Phi Z'^-1 (-c_p G_p x')`` into ``dh`` (n_sel, F, n_p) (the fast path).

    Parameters
    ----------
    phi : (n, n) float64
        Mass-normalised modes.
    mats : (n_col, n, n) float64
        ``dZ/dp`` per column without its coefficient (basis matrices, law matrices filled).
    owner : (n_col,) int64
        The parameter of each column (columns of one parameter are summed).
    n_par : int
    coef : (F, n_col) complex128
        ``-c`` of every column.
    e : (n, F) float64
        ``D^-1``.
    rq : (r + n_sel + 1, n) float64
        ``[U; T Phi; b^T Phi]``.
    r : int
    wainv : (F, r, r) complex128
        ``Wt (I + U D^-1 U^T Wt)^-1``.
    xq : (n, F) complex128
        Modal response ``x'``.
    dh : (n_sel, F, n_p) complex128
        Output.
    work : ((4 n + 4 r + 2 n_sel) JACOBIAN_BLOCK n_p,) float64
        Work space (arrays of this size allocated at every call cost more in page faults than in flops).

    The products with ``Phi``, ``U``, ``U^T`` and ``T Phi`` go to BLAS (``np.dot``); the complex
    element-wise steps NumPy makes in separate passes are fused into the loops.
    """
    n, nf = e.shape
    ncol = mats.shape[0]
    nsel = rq.shape[0] - r - 1
    a = np.dot(mats.reshape(ncol * n, n), phi)  # (dZ/dp) Phi, stacked
    pt = np.ascontiguousarray(phi.T)
    gt = np.empty((n, n * ncol))  # G_c^T = Phi^T (dZ/dp)_c^T Phi, columns (i, c): gt[m, i ncol + c] = G_c[i, m]
    for c in range(ncol):
        g = np.dot(pt, a[c * n : (c + 1) * n])
        for i in range(n):
            for m in range(n):
                gt[m, i * ncol + c] = g[i, m]
    u = np.ascontiguousarray(rq[:r])
    ut = np.ascontiguousarray(u.T)
    tq = np.ascontiguousarray(rq[r : r + nsel])
    xt = np.empty((2 * JACOBIAN_BLOCK, n))
    for f0 in range(0, nf, JACOBIAN_BLOCK):  # blocks of lines: the work arrays stay in the L1/L2 cache
        m = min(JACOBIAN_BLOCK, nf - f0)
        fp = m * n_par
        vr, vi, ur, ui, qr, qi, rr, ri, hr, hi = _carve(work, n, r, nsel, fp)
        for k in range(n):  # x'^T of the block, real parts then imaginary parts
            for f in range(m):
                xt[f, k] = xq[k, f0 + f].real
                xt[m + f, k] = xq[k, f0 + f].imag
        w = np.dot(xt[: 2 * m], gt)  # (G_c x')_i on line f at [f (+ m), i ncol + c]
        vr[:] = 0.0
        vi[:] = 0.0
        for f in range(m):  # V = D^-1 (-c_p G_p x'), the columns of one parameter summed
            for i in range(n):
                d = e[i, f0 + f]
                base = i * ncol
                for c in range(ncol):
                    z = coef[f0 + f, c]
                    wr = w[f, base + c]
                    wi = w[m + f, base + c]
                    col = f * n_par + owner[c]
                    vr[i, col] += d * (z.real * wr - z.imag * wi)
                    vi[i, col] += d * (z.real * wi + z.imag * wr)
        np.dot(u, vr, ur)  # U D^-1 V, (r, m n_p)
        np.dot(u, vi, ui)
        qr[:] = 0.0
        qi[:] = 0.0
        for f in range(m):  # Wt A^-1 U D^-1 V, per line (row slices: the inner loops vectorise)
            lo = f * n_par
            hi_ = lo + n_par
            for i in range(r):
                qri = qr[i, lo:hi_]
                qii = qi[i, lo:hi_]
                for j in range(r):
                    z = wainv[f0 + f, i, j]
                    zr = z.real
                    zi = z.imag
                    urj = ur[j, lo:hi_]
                    uij = ui[j, lo:hi_]
                    for p in range(n_par):
                        qri[p] += zr * urj[p] - zi * uij[p]
                        qii[p] += zr * uij[p] + zi * urj[p]
        np.dot(ut, qr, rr)  # U^T Wt A^-1 U D^-1 V, (n, m n_p)
        np.dot(ut, qi, ri)
        for i in range(n):  # Z'^-1 V = V - D^-1 U^T Wt A^-1 U D^-1 V
            vri = vr[i]
            vii = vi[i]
            rri = rr[i]
            rii = ri[i]
            for f in range(m):
                d = e[i, f0 + f]
                for col in range(f * n_par, (f + 1) * n_par):
                    rri[col] = vri[col] - d * rri[col]
            for f in range(m):
                d = e[i, f0 + f]
                for col in range(f * n_par, (f + 1) * n_par):
                    rii[col] = vii[col] - d * rii[col]
        np.dot(tq, rr, hr)  # T Phi Z'^-1 V, (n_sel, m n_p)
        np.dot(tq, ri, hi)
        for o in range(nsel):
            hro = hr[o]
            hio = hi[o]
            dho = dh[o, f0 : f0 + m].reshape(fp)
            for col in range(fp):
                dho[col] = complex(hro[col], hio[col])
