"""The compiled kernel of the modal route's fast path: which backend runs, and the batches in threads.

:class:`~bayespelvis.frf.modal_route.ModalEvaluator` hands its fast path (affine laws, real ``c_K``,
``c_M``, imaginary ``c_C``: every example model file but the beam's loss factor) to :class:`FastPlan`,
which runs the numba loops of :mod:`bayespelvis.frf._kernel_numba`; the NumPy code of the evaluator
stays the reference and serves everything else (docs/kernel.md lists what goes where).

Backend (:func:`backend`): ``BAYESPELVIS_KERNEL=numpy`` forces the NumPy path; otherwise numba is
imported on the first evaluation (never at the import of the package: a command that computes no
FRF pays nothing), and when it cannot be imported the NumPy path runs after one warning. The
compiled code is cached on disk (numba's ``cache=True``, in ``__pycache__`` beside the module), so
only the first run on a machine compiles (~20-25 s).

Threads: a batch of vectors (the sampler's walkers) is split into contiguous slices, one vector
with many lines into ranges of line blocks, and the slices run in a thread pool with the GIL
released (``nogil``); the thread count is :func:`bayespelvis._threads.kernel_threads`.
"""

from __future__ import annotations

import importlib
import itertools
import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from bayespelvis._threads import kernel_threads
from bayespelvis.errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    from bayespelvis.frf.modal_route import ModalEvaluator, ModalFactors

__all__ = ["BACKENDS", "KERNEL_VARIABLE", "FastPlan", "backend"]

#: Environment variable choosing the backend.
KERNEL_VARIABLE = "BAYESPELVIS_KERNEL"
#: Its accepted values (``numba`` is the default).
BACKENDS = ("numba", "numpy")
# Below this many lines x vectors a call runs in the calling thread (a thread hand-off costs ~20-50 us).
_THREAD_MIN_LINES = 512

_module: ModuleType | None = None
_import_failed = False
_pool: tuple[int, int, ThreadPoolExecutor] | None = None


def _load() -> ModuleType | None:
    """The numba module, imported once; None (after one warning) when numba cannot be imported."""
    global _module, _import_failed
    if _module is None and not _import_failed:
        try:
            _module = importlib.import_module("bayespelvis.frf._kernel_numba")
        except (ImportError, RuntimeError, OSError) as exc:  # no numba, or no writable place for its JIT cache
            _import_failed = True
            warnings.warn(
                f"bayespelvis: the compiled FRF kernel is unavailable ({exc}); using the NumPy path",
                RuntimeWarning,
                stacklevel=3,
            )
    return _module


def backend() -> str:
    """The backend that runs the fast path now: ``"numba"`` or ``"numpy"``.

    ``BAYESPELVIS_KERNEL=numpy`` forces NumPy; otherwise numba unless it cannot be imported.

    Raises
    ------
    ParameterError
        If ``BAYESPELVIS_KERNEL`` has another value.
    """
    choice = os.environ.get(KERNEL_VARIABLE, "").strip().lower() or "numba"
    if choice not in BACKENDS:
        raise ParameterError(f"{KERNEL_VARIABLE}={choice!r} must be one of {BACKENDS}")
    if choice == "numpy" or _load() is None:
        return "numpy"
    return "numba"


def _executor(threads: int) -> ThreadPoolExecutor:
    """A thread pool of this process with at least ``threads`` workers (a forked child makes its own).

    The pool only grows (a call asks for its share of the threads, :func:`~bayespelvis._threads.kernel_threads`,
    and splits its work into that many jobs), so threads that call the kernel side by side with equal shares
    never replace the pool another one is submitting to.
    """
    global _pool
    pid = os.getpid()
    if _pool is None or _pool[0] != pid or _pool[1] < threads:
        if _pool is not None and _pool[0] == pid:
            _pool[2].shutdown(wait=False)
        _pool = (pid, threads, ThreadPoolExecutor(max_workers=threads, thread_name_prefix="bayespelvis-kernel"))
    return _pool[2]


class FastPlan:
    """The constants of an evaluator's fast path in the layout of the compiled kernel.

    Parameters
    ----------
    evaluator : ModalEvaluator
        An evaluator on the fast path (``evaluator.fast``).
    """

    def __init__(self, evaluator: ModalEvaluator) -> None:
        kern = evaluator._kern
        n = evaluator.model.n_dof
        zeros = np.zeros((n, n))
        c = np.ascontiguousarray
        self.gather = evaluator._gather
        self.dims = np.array([s.stop - s.start for s in evaluator._slices], dtype=np.int64)
        self.consts: tuple[NDArray[Any], ...] = (
            self.dims,
            c(kern.k_flat, dtype=float),
            zeros if kern.k_const is None else c(kern.k_const, dtype=float),
            np.zeros((0, n)) if kern.m_diag_basis is None else c(kern.m_diag_basis, dtype=float),
            c(kern.m_flat, dtype=float),
            zeros if kern.m_const is None else c(kern.m_const, dtype=float),
            c(kern.c_weights, dtype=float),
            c(evaluator._stacked, dtype=float),
            c(evaluator._coef_base, dtype=float),
            c(evaluator._coef_slope, dtype=float),
        )
        self.n_out = int(evaluator.outputs.size)
        self.n_freq = int(evaluator.omega.size)
        self.margin = float(evaluator._margin)  # modal_route._unsafe
        self._frf_weights = np.array([1.0, 1.0, self.margin])
        self._none2 = np.zeros((0, 0), dtype=complex)
        self._none3 = np.zeros((0, 0, 0), dtype=complex)

    def frf(self, t: NDArray[np.float64]) -> tuple[NDArray[np.complex128], NDArray[np.int64]]:
        """Structural FRFs (B, n_sel, F) of validated full vectors (B, n_param) and each vector's status.

        Vectors with a status other than 0 (``_kernel_numba.STATUS_*``) hold no valid FRFs.
        """
        out = np.empty((t.shape[0], self.n_out, self.n_freq), dtype=complex)
        _ss, status = self._run(t, None, self._frf_weights, None, out)
        return out, status

    def factors(self, theta: NDArray[np.float64]) -> tuple[NDArray[Any], ...] | None:
        """The kernel's Woodbury factors of one validated full vector (n_param,); None if it declines it.

        ``(lam, Phi, stacked @ Phi, (c_K, c_M, c_C / j), D^-1, Wt A^-1, x')`` as
        :func:`~bayespelvis.frf._kernel_numba.fast_factors` (one thread: ~2 us per line).
        """
        mod = _load()
        assert mod is not None  # the evaluator asked backend() first
        tt = np.ascontiguousarray(theta[self.gather])
        *got, status = mod.fast_factors(tt, *self.consts, self.margin)
        return None if status != 0 else tuple(got)

    def jacobian(
        self,
        f: ModalFactors,
        mats: NDArray[np.float64],
        owner: NDArray[np.intp],
        n_par: int,
        coef: NDArray[np.complex128],
        dh: NDArray[np.complex128],
        work: NDArray[np.float64],
    ) -> None:
        """Structural derivatives into ``dh`` (n_sel, F, n_p) from the factors ``f`` (see ``fast_jacobian``).

        ``work`` is :meth:`jacobian_work` (one per calling thread).
        """
        mod = _load()
        assert mod is not None  # the evaluator asked backend() first
        rq = np.concatenate([f.u, f.tq, np.zeros((1, f.u.shape[1]))])
        mod.fast_jacobian(
            np.ascontiguousarray(f.phi),
            np.ascontiguousarray(mats, dtype=float),
            owner.astype(np.int64),
            int(n_par),
            np.ascontiguousarray(coef),
            np.ascontiguousarray(f.e),
            rq,
            int(f.u.shape[0]),
            np.ascontiguousarray(f.wainv),
            np.ascontiguousarray(f.xq),
            dh,
            work,
        )

    def jacobian_work(self, n_dof: int, n_rank: int, n_par: int) -> NDArray[np.float64]:
        """The work space of :meth:`jacobian` (allocate once per caller)."""
        mod = _load()
        assert mod is not None
        return np.empty((4 * n_dof + 4 * n_rank + 2 * self.n_out) * mod.JACOBIAN_BLOCK * n_par)

    def sums(
        self,
        t: NDArray[np.float64],
        observed: NDArray[np.complex128],
        weights: tuple[float, float],
        factor: NDArray[np.complex128] | None,
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Weighted sums of squares ``sum w_re Re(r)^2 + w_im Im(r)^2`` of ``r = F H - observed``, (B,), and statuses.

        Parameters
        ----------
        t : (B, n_param) ndarray
        observed : (n_sel, F) complex ndarray, m/N
        weights : (float, float)
        factor : (B or 1, n_sel or 1, F) complex ndarray, optional
            The output laws' factor ``F``.
        """
        w = np.array([weights[0], weights[1], self.margin])
        return self._run(t, np.ascontiguousarray(observed, dtype=complex), w, factor, None)

    def _run(
        self,
        t: NDArray[np.float64],
        observed: NDArray[np.complex128] | None,
        weights: NDArray[np.float64],
        factor: NDArray[np.complex128] | None,
        out: NDArray[np.complex128] | None,
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """One kernel call, or slices of the batch (or of the line blocks) in threads."""
        mod = _load()
        assert mod is not None  # the evaluator asked backend() first
        tt = np.ascontiguousarray(t[:, self.gather])
        nb = tt.shape[0]
        nblk = -(-self.n_freq // mod.LINE_BLOCK)
        obs = self._none2 if observed is None else observed
        fac = self._none3 if factor is None else np.ascontiguousarray(factor, dtype=complex)
        empty_out = self._none3

        def call(b0: int, b1: int, k0: int, k1: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
            f = fac if fac.shape[0] <= 1 else fac[b0:b1]
            o = empty_out if out is None else out[b0:b1]
            blocks = np.array([k0, k1], dtype=np.int64)
            result: tuple[NDArray[np.float64], NDArray[np.int64]] = mod.fast_batch(
                tt[b0:b1], *self.consts, f, obs, weights, o, blocks
            )
            return result

        if nb * self.n_freq < _THREAD_MIN_LINES or (nb == 1 and nblk == 1):
            return call(0, nb, 0, nblk)
        threads = kernel_threads()
        if threads == 1:
            return call(0, nb, 0, nblk)
        pool = _executor(threads)
        if nb >= threads:
            edges = np.linspace(0, nb, threads + 1).astype(int)
            jobs = [pool.submit(call, int(a), int(b), 0, nblk) for a, b in itertools.pairwise(edges)]
            parts = [j.result() for j in jobs]
            return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
        edges = np.linspace(0, nblk, min(threads, nblk) + 1).astype(int)
        jobs = [pool.submit(call, 0, nb, int(a), int(b)) for a, b in itertools.pairwise(edges)]
        parts = [j.result() for j in jobs]
        ss = np.sum([p[0] for p in parts], axis=0)
        status = np.max([p[1] for p in parts], axis=0)
        return ss, status
