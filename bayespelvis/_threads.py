"""The package's BLAS thread policy: one thread for its small-matrix hot loops.

The numerical core calls LAPACK/BLAS on small matrices, many times: one 18 x 18
``dsyev`` and 56 batched 8 x 8 complex solves per parameter vector, 64 vectors
per sampler step. Such calls are far too small to gain from threads, while
OpenBLAS's default (one thread per core) wakes and synchronises a worker pool at
every call; on a busy machine those threads spin against the other processes
and a command becomes many times slower. The Makefile exports
``OPENBLAS_NUM_THREADS=1``; this module gives the same policy to a command typed
in a shell (the CLI applies :func:`apply_blas_policy` at its entry) and to
library users (:func:`blas_threads`).

A user's explicit choice wins: when ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``,
``MKL_NUM_THREADS`` or ``BLIS_NUM_THREADS`` is set in the environment, the policy
leaves the thread count alone.

The compiled FRF kernel (:mod:`bayespelvis.frf._kernel`) runs a batch of parameter
vectors in threads of its own, each single-threaded in BLAS: :func:`kernel_threads`
gives their number, the usable cores unless ``BAYESPELVIS_KERNEL_THREADS`` or a
user's ``OMP_NUM_THREADS`` / ``NUMBA_NUM_THREADS`` says otherwise (the BLAS-only
variables, such as the Makefile's ``OPENBLAS_NUM_THREADS=1``, do not bind it; nor does
the ``OMP_NUM_THREADS`` this policy exports itself, so the CLI keeps its cores, while
the processes it starts with :func:`blas_threads` ``(children=True)``, such as the
workers of ``bayespelvis study``, run one kernel thread each).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager

from threadpoolctl import threadpool_limits

from bayespelvis.errors import ParameterError

__all__ = [
    "BLAS_THREADS",
    "KERNEL_THREADS_VARIABLE",
    "THREAD_VARIABLES",
    "apply_blas_policy",
    "blas_policy",
    "blas_threads",
    "kernel_thread_budget",
    "kernel_threads",
]

#: BLAS threads of the policy (small matrices: one).
BLAS_THREADS = 1

#: Environment variables through which a user chooses the thread count; any one set disables the policy.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")

#: Environment variable giving the thread count of the compiled kernel's batches.
KERNEL_THREADS_VARIABLE = "BAYESPELVIS_KERNEL_THREADS"
#: A user's variables that also bind the kernel's threads (the BLAS-only ones do not).
_KERNEL_BINDING = ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")

_EXPORTED = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
# Values this process's policy exported (not a user's choice), by variable.
_POLICY_EXPORTS: dict[str, str] = {}
# a forked child inherits the parent's exports as its environment: there they are the limits it was started with
os.register_at_fork(after_in_child=_POLICY_EXPORTS.clear)
# threads that already run in parallel with others (kernel_thread_budget): their kernel calls' share of the threads
_BUDGET = threading.local()


def blas_policy(environ: Mapping[str, str] | None = None) -> int | None:
    """The BLAS thread limit to apply: :data:`BLAS_THREADS`, or ``None`` when the user set one.

    Parameters
    ----------
    environ : mapping, optional
        The environment (default ``os.environ``).

    Returns
    -------
    int or None
        ``None`` when any of :data:`THREAD_VARIABLES` is set (to a non-empty value).
    """
    env = os.environ if environ is None else environ
    if any(env.get(name, "").strip() for name in THREAD_VARIABLES):
        return None
    return BLAS_THREADS


@contextmanager
def blas_threads(limit: int | None = None, children: bool = False) -> Iterator[int | None]:
    """Run a block with the BLAS thread policy, restoring the previous thread counts after it.

    Parameters
    ----------
    limit : int, optional
        Threads to use; default the policy (:func:`blas_policy`: one thread, unless the user
        set a thread variable, in which case nothing is changed).
    children : bool
        Also export the limit as ``OPENBLAS_NUM_THREADS`` and ``OMP_NUM_THREADS`` for the
        block, so that processes started in it (e.g. the dask workers of ``bayespelvis
        study``) begin with it; the variables are restored after the block.

    Yields
    ------
    int or None
        The limit applied (``None``: unchanged).

    Raises
    ------
    ParameterError
        If ``limit`` is not a positive integer.

    Examples
    --------
    >>> from bayespelvis._threads import blas_threads
    >>> with blas_threads():
    ...     pass  # e.g. run_study(...)
    """
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise ParameterError(f"BLAS thread limit must be a positive integer, got {limit!r}")
    applied = blas_policy() if limit is None else limit
    if applied is None:
        yield None
        return
    saved = {name: os.environ.get(name) for name in _EXPORTED} if children else {}
    try:
        for name in saved:
            os.environ[name] = _POLICY_EXPORTS[name] = str(applied)
        with threadpool_limits(limits=applied, user_api="blas"):
            yield applied
    finally:
        for name, value in saved.items():
            _POLICY_EXPORTS.pop(name, None)
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def apply_blas_policy() -> int | None:
    """Apply the policy to this process for good, and to the processes it starts later.

    For a script or a notebook that wants the policy everywhere without a ``with``
    block. The limit is set in the loaded BLAS libraries (threadpoolctl) and
    exported as ``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS``.

    Returns
    -------
    int or None
        The limit applied, ``None`` when the user set a thread variable.
    """
    limit = blas_policy()
    if limit is None:
        return None
    threadpool_limits(limits=limit, user_api="blas")
    for name in _EXPORTED:
        os.environ[name] = _POLICY_EXPORTS[name] = str(limit)
    return limit


def _positive(name: str, value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1:
        raise ParameterError(f"{name} must be a positive integer, got {value!r}")
    return n


def kernel_threads(environ: Mapping[str, str] | None = None) -> int:
    """Threads of the compiled kernel's batches (each thread single-threaded in BLAS).

    Parameters
    ----------
    environ : mapping, optional
        The environment (default ``os.environ``).

    Returns
    -------
    int
        ``BAYESPELVIS_KERNEL_THREADS`` when set; else the smallest of the user's
        ``OMP_NUM_THREADS`` and ``NUMBA_NUM_THREADS`` (a value this policy exported
        excepted); else the cores this process may run on. In a thread inside
        :func:`kernel_thread_budget`, that thread's budget.

    Raises
    ------
    ParameterError
        If one of those variables is not a positive integer.
    """
    budget = getattr(_BUDGET, "threads", None) if environ is None else None
    if budget is not None:
        return int(budget)
    env = os.environ if environ is None else environ
    value = env.get(KERNEL_THREADS_VARIABLE, "").strip()
    if value:
        return _positive(KERNEL_THREADS_VARIABLE, value)
    chosen = [
        _positive(name, v)
        for name in _KERNEL_BINDING
        if (v := env.get(name, "").strip()) and not (environ is None and _POLICY_EXPORTS.get(name) == v)
    ]
    if chosen:
        return min(chosen)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


@contextmanager
def kernel_thread_budget(threads: int) -> Iterator[None]:
    """Within the block, this thread's kernel calls split their work over at most ``threads`` threads.

    For work that is already split over threads (the sampler's ensembles): each of ``w`` such threads
    gets ``max(1, kernel_threads() // w)``, so that together they do not start more threads than cores.
    """
    before = getattr(_BUDGET, "threads", None)
    _BUDGET.threads = max(1, int(threads))
    try:
        yield
    finally:
        _BUDGET.threads = before
