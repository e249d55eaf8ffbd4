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
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager

from threadpoolctl import threadpool_limits

from bayespelvis.errors import ParameterError

__all__ = ["BLAS_THREADS", "THREAD_VARIABLES", "apply_blas_policy", "blas_policy", "blas_threads"]

#: BLAS threads of the policy (small matrices: one).
BLAS_THREADS = 1

#: Environment variables through which a user chooses the thread count; any one set disables the policy.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")

_EXPORTED = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")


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
            os.environ[name] = str(applied)
        with threadpool_limits(limits=applied, user_api="blas"):
            yield applied
    finally:
        for name, value in saved.items():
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
        os.environ[name] = str(limit)
    return limit
