"""emcee sampling of a :class:`~bayespelvis.bayes.posterior.Posterior` until it has converged.

Several independent ensembles (default 2 of 64 walkers) start from small
dispersed balls around the MAP (Laplace covariance) and run in rounds of
``chunk`` steps until every one of these holds on the kept draws:

* the largest integrated autocorrelation time ``tau`` over the parameters
  (emcee, averaged over the ensembles, from the second half of the chains)
  changed by less than ``tau_rtol`` (5 %) since the last round, and the chain
  after burn-in is longer than ``tau_factor * tau`` (50, emcee's advice for a
  reliable ``tau``);
* the independent ensembles agree: R-hat <= ``rhat_max`` (1.01) for every
  parameter, computed as the nested R-hat of Margossian et al. (ArviZ
  ``rhat_nested``) with one superchain per ensemble and its walkers as the
  chains. The classic rank-normalised split R-hat with every walker as its own
  chain is reported too; it falls below 1.01 only once each walker's chain is
  about 100 autocorrelation times long (8500 steps on case 7, against 1000 for
  the nested one), because it treats the 64 walkers of an ensemble as 64
  separately converging chains, which they are not;
* bulk and tail ESS >= ``ess_min`` (400) for every parameter (ArviZ).

Moves: differential evolution (80 %) and its snooker variant (20 %). DE
proposes along the difference of two other walkers, so its steps follow the
strong correlations and very different scales of the 20 parameters (posterior
SDs from 6e-6 to 3e-4 of nominal); the snooker move makes large jumps along
walker lines and can cross between separated modes. On case 7 this gives an
autocorrelation time of about 55 steps against about 95 for emcee's default
stretch move (measured). ``moves="stretch"`` selects emcee's default.

Checkpoints: each ensemble writes its steps to its group ``ensemble_<k>`` of
an HDF5 file (emcee's ``HDFBackend``, which stores the random state with each
step), in batches: at least every second, and before anything reads the file.
A run whose file exists resumes where it stopped and, with the same seed and
settings, continues exactly the chain an uninterrupted run would have made; only
its stopping rule (``max_steps``, ``min_steps``, ``chunk``) may change, so that a
run that stopped at ``max_steps`` unconverged is extended by a larger one.
SIGINT/SIGTERM stop the run between two steps and write every step taken, so
the file is always consistent; a run killed outright loses at most its last
second of steps. An interruption before every ensemble has a step leaves no
result to summarise: the run raises ``KeyboardInterrupt`` (the CLI exits 130)
and the same command resumes it. The checkpoint records a fingerprint of the
posterior's data (the FRFs and lines, the noise model and ``g``, the held
values, the prior): a run on other data (another file, other
``--band``/``--stride`` lines) refuses to continue it.

A checkpoint belongs to one run at a time: the run holds an exclusive lock
(``flock``) on a sidecar file ``<checkpoint>.lock`` from its first look at the
checkpoint to its last read, released by the kernel when the process ends in
any way (SIGKILL included). A second run on the same checkpoint stops at once
with a one-line :class:`~bayespelvis.errors.ParameterError` naming the holder,
before it touches the file. A resumed run logs (logger ``bayespelvis.bayes.sampler``,
shown by the CLI) the step it resumed from, and records it as
``SamplingResult.resumed_at``.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import emcee
import numpy as np
from numpy.typing import NDArray

from bayespelvis._threads import kernel_thread_budget, kernel_threads
from bayespelvis.bayes.diagnostics import Diagnostics, diagnose
from bayespelvis.bayes.posterior import MapResult, Posterior
from bayespelvis.errors import ParameterError
from bayespelvis.frf._kernel import backend as kernel_backend

__all__ = [
    "MOVES",
    "SamplerSettings",
    "SamplingResult",
    "ensure_checkpoint_free",
    "initial_walkers",
    "sample_posterior",
]

_log = logging.getLogger(__name__)

#: Move mixes by name.
MOVES = ("de", "stretch")


@dataclass(frozen=True)
class SamplerSettings:
    """Settings of :func:`sample_posterior` (stored with the run; a resume must use the same, but the stopping rule).

    Attributes
    ----------
    n_walkers : int
        Walkers per ensemble (>= 2 x number of parameters).
    n_ensembles : int
        Independent ensembles (>= 2, for R-hat between them).
    chunk : int
        Steps per round between convergence checks.
    max_steps : int
        Steps per ensemble at most; the run stops unconverged after them.
    min_steps : int
        Steps per ensemble at least.
    tau_factor, tau_rtol, rhat_max, ess_min : float
        Convergence criteria (see the module docstring).
    burn_factor : float
        Burn-in discarded: ``burn_factor * tau`` steps.
    thin_factor : float
        Kept draws are thinned by ``max(1, floor(tau / thin_factor))``.
    moves : {"de", "stretch"}
    seed : int
    init_scale : float
        Walkers start at ``MAP + init_scale * N(0, Sigma_Laplace)``.
    """

    n_walkers: int = 64
    n_ensembles: int = 2
    chunk: int = 500
    max_steps: int = 20_000
    min_steps: int = 1000
    tau_factor: float = 50.0
    tau_rtol: float = 0.05
    rhat_max: float = 1.01
    ess_min: float = 400.0
    burn_factor: float = 3.0
    thin_factor: float = 4.0
    moves: str = "de"
    seed: int = 0
    init_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("n_walkers", "n_ensembles", "chunk", "max_steps", "min_steps", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ParameterError(f"{name} must be a non-negative integer, got {v!r}")
        if self.n_ensembles < 2:
            raise ParameterError(f"n_ensembles must be >= 2 (R-hat between ensembles), got {self.n_ensembles}")
        if self.chunk < 10:
            raise ParameterError(f"chunk must be >= 10 steps, got {self.chunk}")
        if self.max_steps < self.min_steps:
            raise ParameterError(f"max_steps {self.max_steps} is below min_steps {self.min_steps}")
        if self.moves not in MOVES:
            raise ParameterError(f"moves {self.moves!r} must be one of {MOVES}")
        for name in ("tau_factor", "tau_rtol", "rhat_max", "ess_min", "burn_factor", "thin_factor", "init_scale"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be a positive number, got {v!r}")


@dataclass(frozen=True)
class SamplingResult:
    """Kept posterior draws and convergence diagnostics of a sampling run.

    Attributes
    ----------
    names : tuple of str
        Free parameters.
    draws : (n_chains, n_draws, n) ndarray
        Kept draws in physical units (SI), chains = walkers of all ensembles
        (ensemble-major), after burn-in and thinning.
    log_prob : (n_chains, n_draws) ndarray
    ensemble : (n_chains,) ndarray of int
        Ensemble of each chain.
    n_steps : int
        Steps per ensemble.
    burn, thin : int
    tau : (n,) ndarray
        Largest autocorrelation time over the ensembles, steps.
    diagnostics : Diagnostics
    converged : bool
    interrupted : bool
    acceptance : float
        Mean acceptance fraction.
    map : MapResult or None
    settings : SamplerSettings
    history : list of dict
        One record per round (steps, tau, max R-hat, min ESS).
    resumed_at : int or None
        Steps per ensemble (the fewest over the ensembles) found in the checkpoint
        when the run resumed from one; ``None`` for a fresh run.
    """

    names: tuple[str, ...]
    draws: NDArray[np.float64]
    log_prob: NDArray[np.float64]
    ensemble: NDArray[np.int_]
    n_steps: int
    burn: int
    thin: int
    tau: NDArray[np.float64]
    diagnostics: Diagnostics
    converged: bool
    interrupted: bool
    acceptance: float
    map: MapResult | None
    settings: SamplerSettings
    history: list[dict[str, Any]] = field(default_factory=list)
    resumed_at: int | None = None

    def flat(self) -> NDArray[np.float64]:
        """All kept draws (n_chains * n_draws, n)."""
        return self.draws.reshape(-1, self.draws.shape[-1])


def _moves(kind: str) -> list[tuple[emcee.moves.Move, float]] | None:
    if kind == "stretch":
        return None
    return [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]


def initial_walkers(
    posterior: Posterior,
    x_center: NDArray[np.float64],
    covariance: NDArray[np.float64],
    n_walkers: int,
    rng: np.random.Generator,
    scale: float = 1.0,
) -> NDArray[np.float64]:
    """Walkers drawn from ``N(x_center, scale^2 covariance)``, kept inside the prior support.

    Draws outside the support are reflected at the bounds (a parameter at a bound,
    like ``f_k = 0`` in case 1, starts on its inside) and clipped if still outside;
    draws where the log posterior is not finite are redrawn, from a ball shrunk
    tenfold after every 10 unsuccessful rounds.

    Raises
    ------
    ParameterError
        If the center lies outside the prior, or the log posterior is not finite
        at any of 100 redraws.
    """
    assert posterior.prior is not None
    lo = posterior.to_x(posterior.prior.lower)
    hi = posterior.to_x(posterior.prior.upper)
    if not np.all((x_center >= lo) & (x_center <= hi)):
        bad = [n for n, v, a, b in zip(posterior.names, x_center, lo, hi, strict=True) if not a <= v <= b]
        raise ParameterError(f"start point lies outside the prior for {', '.join(bad)}")
    cov = scale**2 * covariance + np.diag((1e-12 * np.maximum(np.abs(x_center), 1e-6)) ** 2)
    chol = np.linalg.cholesky(0.5 * (cov + cov.T))
    out = np.empty((n_walkers, x_center.size))
    filled = 0
    for attempt in range(100):
        need = n_walkers - filled
        x = x_center + rng.standard_normal((need, x_center.size)) @ chol.T
        x = np.where(x < lo, 2 * lo - x, x)
        x = np.where(x > hi, 2 * hi - x, x)
        x = np.clip(x, lo, hi)  # a draw more than the box width away (a flat direction of the Laplace covariance)
        ok = np.isfinite(posterior.log_prob(x))
        if attempt % 10 == 9:
            chol = 0.1 * chol  # the Laplace ball is too wide for the support: shrink it
        k = int(np.sum(ok))
        out[filled : filled + k] = x[ok]
        filled += k
        if filled == n_walkers:
            return out
    raise ParameterError("could not place the walkers: the log posterior is not finite around the start point")


class _Stop:
    """SIGINT/SIGTERM flag: the run stops between two steps."""

    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.requested = True


@contextmanager
def _deferred_signals() -> Iterator[_Stop]:
    stop = _Stop()
    old: dict[signal.Signals, Any] = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, stop)
    except ValueError:  # not in the main thread: signals cannot be handled here
        old = {}
    try:
        yield stop
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _settings_json(settings: SamplerSettings, names: tuple[str, ...]) -> str:
    return json.dumps({"settings": asdict(settings), "names": list(names)}, sort_keys=True)


#: Settings a resumed run may change: its stopping rule (a run stopped at max_steps is extended by a larger one).
_EXTENSIBLE = ("max_steps", "min_steps", "chunk")


def _settings_diff(stored: str, settings: SamplerSettings, names: tuple[str, ...]) -> str:
    """What differs between a checkpoint's settings and these, but the step budget; ``""`` when nothing does.

    E.g. ``"seed 1010 there, 15 here; n_walkers 40 there, 64 here"``.
    """
    try:
        there = json.loads(stored)
        there = {**there["settings"], "free parameters": there["names"]}
    except (ValueError, TypeError, KeyError):
        return "unreadable settings"
    here = {**asdict(settings), "free parameters": list(names)}
    if set(there) != set(here):
        return "settings of another version of bayespelvis"
    diff = [_differs(k, there[k], v) for k, v in here.items() if k not in _EXTENSIBLE and there[k] != v]
    return "; ".join(diff)


def _differs(key: str, there: Any, here: Any) -> str:
    """``"seed 1 there, 2 here"``; for the free parameters the names that differ (``"+ tau, - f_k"``)."""
    if isinstance(there, list) and isinstance(here, list):
        added = [n for n in here if n not in there]
        dropped = [n for n in there if n not in here]
        if added or dropped:
            return f"{key}: " + ", ".join([*(f"+ {n}" for n in added), *(f"- {n}" for n in dropped)]) + " here"
        return f"{key} in another order"
    return f"{key} {there!r} there, {here!r} here"


_LOCK_WAIT_S = (0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0)  # ~40 s in all


# One open checkpoint at a time in this process: the ensembles' threads write to the same file.
_H5_LOCK = threading.RLock()


def _new_h5_lock() -> None:
    global _H5_LOCK
    _H5_LOCK = threading.RLock()


os.register_at_fork(after_in_child=_new_h5_lock)  # a child forked while a thread held it


class _CheckpointLocked(ParameterError):
    """The checkpoint stays locked by another process."""


@contextmanager
def _open_h5(path: str | Path, mode: str, opener: Callable[[], Any] | None = None) -> Iterator[Any]:
    """``with h5py.File(path, mode)`` (or ``opener()``), waiting while another process holds the file's lock.

    HDF5 locks a file while it is open; a reader in another process (a user
    looking at the checkpoint with h5py) would otherwise crash a running
    sampler with ``BlockingIOError`` at its next checkpoint. Within this
    process the file is open in one thread at a time (``_H5_LOCK``, released
    while waiting).
    """
    import h5py

    for wait_s in (*_LOCK_WAIT_S, None):
        with _H5_LOCK:
            try:
                f = opener() if opener is not None else h5py.File(path, mode)
            except BlockingIOError:
                f = None
            if f is not None:
                with f:
                    yield f
                return
        if wait_s is None:
            raise _CheckpointLocked(
                f"checkpoint file {str(path)!r} stays locked by another process (an open reader?); "
                f"close it and run the same command again to resume"
            )
        time.sleep(wait_s)


# A checkpoint's pending steps are written at least this often (s), and at every read of the file.
_FLUSH_S = 1.0
_FLUSH_STEPS = 200


class _PatientHDFBackend(emcee.backends.HDFBackend):
    """emcee's HDF5 backend, opening its file through :func:`_open_h5`, writing its steps in batches.

    emcee's backend opens the file three times per step (its shape, its blobs flag, the row): ~2 ms a
    step, as much as the 64 walkers' likelihoods on the compiled kernel. Here a step is kept in memory
    and the pending steps are written in one open when ``_FLUSH_S`` seconds or ``_FLUSH_STEPS`` steps
    have passed, and before any read through the backend (every read goes through :meth:`open`), so it
    always sees every step taken (another process sees them at most a second late). A run stopped by
    SIGINT/SIGTERM or an exception writes them before it returns (:func:`_advance`); one killed outright
    loses at most the last second of steps and resumes from the last written one, its random state
    stored with it, so the continued chain is the same.
    """

    def __init__(self, filename: str, name: str) -> None:
        super().__init__(filename, name=name)
        self._pending: list[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], Any]] = []
        self._written = time.monotonic()
        self._shape: tuple[int, int] | None = None
        self._writing = False

    def open(self, mode: str = "r") -> Any:
        if self._pending and not self._writing:
            self.flush()
        return _open_h5(self.filename, mode, opener=lambda: super(_PatientHDFBackend, self).open(mode))

    def reset(self, nwalkers: int, ndim: int) -> None:
        self._pending = []
        self._shape = (int(nwalkers), int(ndim))
        super().reset(nwalkers, ndim)

    def save_step(self, state: emcee.State, accepted: NDArray[np.bool_]) -> None:
        if state.blobs is not None:  # not used by this package's posteriors: emcee's own path
            self.flush()
            super().save_step(state, accepted)
            return
        if self._shape is None:
            nwalkers, ndim = self.shape
            self._shape = (int(nwalkers), int(ndim))
        nw, nd = self._shape
        if state.coords.shape != (nw, nd) or state.log_prob.shape != (nw,) or accepted.shape != (nw,):
            raise ValueError(f"a step of shape {state.coords.shape} does not fit the checkpoint's {(nw, nd)}")
        self._pending.append((np.array(state.coords), np.array(state.log_prob), np.array(accepted), state.random_state))
        if len(self._pending) >= _FLUSH_STEPS or time.monotonic() - self._written >= _FLUSH_S:
            self.flush()

    def flush(self) -> None:
        """Write the pending steps (one open of the file)."""
        self._written = time.monotonic()
        if not self._pending:
            return
        pending, self._writing = self._pending, True
        try:
            with self.open("a") as f:
                g = f[self.name]
                it, n = int(g.attrs["iteration"]), len(pending)
                g["chain"][it : it + n] = np.stack([p[0] for p in pending])
                g["log_prob"][it : it + n] = np.stack([p[1] for p in pending])
                g["accepted"][:] += np.sum([p[2] for p in pending], axis=0)
                for i, v in enumerate(pending[-1][3]):
                    g.attrs[f"random_state_{i}"] = v
                g.attrs["iteration"] = it + n
            self._pending = []
        finally:
            self._writing = False


def _backend(path: Path | None, k: int) -> emcee.backends.Backend:
    if path is None:
        return emcee.backends.Backend()
    return _PatientHDFBackend(str(path), name=f"ensemble_{k}")


def _flush(sampler: emcee.EnsembleSampler) -> None:
    """Write the checkpoint's pending steps of an ensemble (nothing for an in-memory run)."""
    if isinstance(sampler.backend, _PatientHDFBackend):
        sampler.backend.flush()


def _lock_path(path: Path) -> Path:
    return path.with_name(path.name + ".lock")


def _try_lock(path: Path) -> int | None:
    """An open descriptor of the lock file holding the exclusive lock, or None when another process holds it."""
    import fcntl

    lock = _lock_path(path)
    for _ in range(100):
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:  # not a lock file that its previous holder removed after we had opened it
            os.ftruncate(fd, 0)
            os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode())
            return fd
        os.close(fd)
    raise AssertionError("the lock file keeps being replaced")


@contextmanager
def _checkpoint_lock(path: Path | None) -> Iterator[None]:
    """Hold the checkpoint's lock for a block; a checkpoint locked by another run is a one-line error.

    Raises
    ------
    ParameterError
        If another process holds the lock (its pid and host are named), or the lock file cannot be created.
    """
    if path is None:
        yield
        return
    try:
        fd = _try_lock(path)
    except OSError as exc:
        raise ParameterError(f"checkpoint file {str(path)!r}: cannot create its lock file: {exc.strerror}") from None
    if fd is None:
        try:
            holder = _lock_path(path).read_text().strip() or "another process"
        except OSError:
            holder = "another process"
        raise ParameterError(
            f"checkpoint file {str(path)!r} is in use by another run ({holder}); "
            f"wait for it to end, or give another checkpoint file"
        )
    try:
        yield
    finally:
        _lock_path(path).unlink(missing_ok=True)  # while still locked: a waiting opener sees another inode
        os.close(fd)


def ensure_checkpoint_free(path: str | Path) -> None:
    """Refuse at once a checkpoint that another run is writing (for a command, before its heavy work).

    A probe: the lock is taken and released. :func:`sample_posterior` takes it again
    for the whole run, so a run started between the probe and the sampling is still refused.

    Raises
    ------
    ParameterError
        If another run holds the checkpoint's lock, or the path exists and is not a regular file.
    """
    p = Path(path)
    if p.exists() and not p.is_file():
        raise ParameterError(f"checkpoint file {str(p)!r} exists and is not a regular file")
    with _checkpoint_lock(p):
        pass


def _check_resume(path: Path, settings: SamplerSettings, names: tuple[str, ...], data: str) -> bool:

    if not path.exists():
        return False
    try:
        with _open_h5(path, "r") as f:
            stored = f.attrs.get("bayespelvis_settings")
            stored_data = f.attrs.get("bayespelvis_data")
    except OSError as exc:
        raise ParameterError(f"checkpoint file {str(path)!r} cannot be read: {exc}") from None
    if stored is None:
        raise ParameterError(f"checkpoint file {str(path)!r} was not written by bayespelvis sample")
    diff = _settings_diff(stored, settings, names)
    if diff:
        raise ParameterError(
            f"checkpoint file {str(path)!r} holds a run with other settings ({diff}); use another --out or the same "
            "settings"
        )
    if stored_data is not None and stored_data != data:  # checkpoints before 2026-12-17 carry no fingerprint
        raise ParameterError(
            f"checkpoint file {str(path)!r} holds a run on other data (another file, other lines, noise model or "
            f"held values); use another --out, or the same data and options"
        )
    return True


def _mark(path: Path, settings: SamplerSettings, names: tuple[str, ...], data: str) -> None:

    with _open_h5(path, "a") as f:
        f.attrs["bayespelvis_settings"] = _settings_json(settings, names)
        f.attrs["bayespelvis_data"] = data


def _data_fingerprint(posterior: Posterior) -> str:
    """SHA-256 of what the log posterior depends on besides the free values: data, lines, noise, held values, prior."""
    import hashlib

    lik = posterior.likelihood
    h = hashlib.sha256()
    held = np.setdiff1d(np.arange(lik.fixed.size), lik.model.parameters.indices(lik.free))  # type: ignore[union-attr]
    for part in (lik.observed, lik.omega, lik.rows, lik.fixed[held]):  # type: ignore[index]
        h.update(np.ascontiguousarray(part).tobytes())
    assert posterior.prior is not None
    h.update(np.ascontiguousarray([posterior.prior.lower, posterior.prior.upper]).tobytes())
    kind = lik.model.spec.noise_kind
    h.update(f"{lik.noise} {lik.g!r} {lik.model.spec.name}{'' if kind == 'receptance' else ' ' + kind}".encode())
    return h.hexdigest()


def _save_history(path: Path | None, history: list[dict[str, Any]]) -> None:
    """The round records go with the checkpoint, so that a resumed run takes the same decisions."""
    if path is None:
        return

    with _open_h5(path, "a") as f:
        f.attrs["bayespelvis_history"] = json.dumps(history)


def _load_history(path: Path | None) -> list[dict[str, Any]]:
    if path is None or not path.exists():
        return []

    with _open_h5(path, "r") as f:
        text = f.attrs.get("bayespelvis_history")
    return list(json.loads(text)) if text else []


def sample_posterior(
    posterior: Posterior,
    start: MapResult,
    settings: SamplerSettings | None = None,
    path: str | Path | None = None,
    progress: bool = False,
    on_round: Callable[[dict[str, Any]], None] | None = None,
) -> SamplingResult:
    """Sample the posterior with emcee until converged (module docstring) or ``max_steps``.

    Parameters
    ----------
    posterior : Posterior
    start : MapResult
        Center and Laplace covariance of the initial walkers (:func:`~bayespelvis.bayes.posterior.find_map`).
    settings : SamplerSettings, optional
    path : str or Path, optional
        HDF5 checkpoint file; resumed when it exists.
    progress : bool
        tqdm progress bar per round.
    on_round : callable, optional
        Called with each round's record (steps, tau, rhat, ess).

    Returns
    -------
    SamplingResult
    """
    settings = SamplerSettings() if settings is None else settings
    if settings.n_walkers < 2 * posterior.ndim:
        raise ParameterError(f"n_walkers {settings.n_walkers} must be at least twice the {posterior.ndim} parameters")
    p = None if path is None else Path(path)
    if p is not None and p.exists() and not p.is_file():
        raise ParameterError(f"checkpoint file {str(p)!r} exists and is not a regular file")
    with _checkpoint_lock(p):
        return _sample(posterior, start, settings, p, progress, on_round)


def _sample(
    posterior: Posterior,
    start: MapResult,
    settings: SamplerSettings,
    p: Path | None,
    progress: bool,
    on_round: Callable[[dict[str, Any]], None] | None,
) -> SamplingResult:
    """:func:`sample_posterior` once the checkpoint is locked."""
    fingerprint = _data_fingerprint(posterior) if p is not None else ""
    resume = p is not None and _check_resume(p, settings, posterior.names, fingerprint)
    if p is not None:  # first, so that a file killed while it is being set up still resumes
        _mark(p, settings, posterior.names, fingerprint)
    seeds = np.random.SeedSequence(settings.seed).spawn(settings.n_ensembles)
    samplers: list[emcee.EnsembleSampler] = []
    starts: list[NDArray[np.float64] | None] = []
    for k, ss in enumerate(seeds):
        backend = _backend(p, k)
        fresh = not resume or not backend.initialized or backend.iteration == 0
        if fresh:
            backend.reset(settings.n_walkers, posterior.ndim)
        sampler = emcee.EnsembleSampler(
            settings.n_walkers,
            posterior.ndim,
            posterior.log_prob,
            vectorize=True,
            moves=_moves(settings.moves),
            backend=backend,
        )
        init_rng, emcee_seed = (np.random.default_rng(s) for s in ss.spawn(2))
        if fresh:
            sampler.random_state = np.random.RandomState(emcee_seed.integers(2**32)).get_state()
            starts.append(
                initial_walkers(posterior, start.x, start.covariance, settings.n_walkers, init_rng, settings.init_scale)
            )
        else:
            starts.append(None)  # continue from the stored last state and random state
        samplers.append(sampler)
    resumed_at = min(s.iteration for s in samplers) if resume else None
    if resume:
        steps = ", ".join(str(s.iteration) for s in samplers)
        _log.info(f"resuming checkpoint {str(p)!r} at step {resumed_at} (ensembles at steps {steps})")

    history = _load_history(p) if resume else []
    clock = time.perf_counter()
    elapsed0 = float(history[-1].get("elapsed_s", 0.0)) if history else 0.0
    tau_prev: NDArray[np.float64] | None = np.asarray(history[-1]["tau"]) if history else None
    interrupted = False
    diag: Diagnostics | None = None
    done = bool(
        history
        and history[-1]["steps"] == min(s.iteration for s in samplers)
        and (history[-1]["converged"] or history[-1]["steps"] >= settings.max_steps)
    )
    converged = done and bool(history[-1]["converged"])
    with _deferred_signals() as stop:
        while not done:
            it = min(s.iteration for s in samplers)
            recorded = history[-1]["steps"] if history else 0
            # the next round boundary; a boundary already reached but not yet checked (interrupted between
            # the last step and the check) is checked first, so that a resumed run decides as an uninterrupted one
            boundary = (
                it if (it % settings.chunk == 0 and it > recorded) else (it // settings.chunk + 1) * settings.chunk
            )
            _advance(samplers, starts, min(settings.max_steps, boundary), progress, stop)
            if stop.requested:
                interrupted = True
                break
            n_steps = min(s.iteration for s in samplers)
            diag, record = _round(samplers, settings, posterior.names, tau_prev)
            record["elapsed_s"] = elapsed0 + time.perf_counter() - clock
            tau_prev = diag.tau
            history.append(record)
            _save_history(p, history)
            if on_round is not None:
                on_round(record)
            if n_steps >= settings.min_steps and record["converged"]:
                converged = True
                break
            if n_steps >= settings.max_steps:
                break
    n_steps = min(s.iteration for s in samplers)
    if interrupted and n_steps == 0:  # an ensemble has no step yet: nothing to summarise; the checkpoint resumes
        raise KeyboardInterrupt
    if diag is None or interrupted:
        diag, _ = _round(samplers, settings, posterior.names, tau_prev)
    draws, lp, ens = _kept(samplers, diag.burn, diag.thin, n_steps)
    return SamplingResult(
        names=posterior.names,
        draws=posterior.to_theta(draws),
        log_prob=lp,
        ensemble=ens,
        n_steps=n_steps,
        burn=diag.burn,
        thin=diag.thin,
        tau=diag.tau,
        diagnostics=diag,
        converged=converged,
        interrupted=interrupted,
        acceptance=float(np.mean([np.mean(s.acceptance_fraction) for s in samplers])),
        map=start,
        settings=settings,
        history=history,
        resumed_at=resumed_at,
    )


def _advance(
    samplers: list[emcee.EnsembleSampler],
    starts: list[NDArray[np.float64] | None],
    target: int,
    progress: bool,
    stop: _Stop,
) -> None:
    """Every ensemble to step ``target`` (or to ``stop.requested``), the ensembles in parallel threads.

    The ensembles are independent chains (each its own random state), so running them side by side gives
    the chains of running them one after the other. On the compiled kernel (which releases the GIL) one
    thread per ensemble up to :func:`~bayespelvis._threads.kernel_threads`, each with its share of those
    threads for its kernel calls (:func:`~bayespelvis._threads.kernel_thread_budget`); else in this thread.
    An exception in one ensemble stops the others at their next step and is raised here.
    """
    todo = [k for k, s in enumerate(samplers) if target - s.iteration > 0]
    # the initial walkers, or the stored last state (read here: the checkpoint is read in one thread)
    states = {k: starts[k] if samplers[k].iteration == 0 else samplers[k].get_last_sample() for k in todo}
    threads = kernel_threads() if kernel_backend() == "numba" else 1
    workers = min(len(todo), threads)
    failed = threading.Event()

    def run(k: int) -> None:
        if stop.requested or failed.is_set():
            return
        sampler = samplers[k]
        bar = {"desc": f"ensemble {k}", "position": todo.index(k)} if workers > 1 else None
        try:
            with kernel_thread_budget(max(1, threads // workers)) if workers > 1 else nullcontext():
                steps = sampler.sample(
                    states[k], iterations=target - sampler.iteration, progress=progress, progress_kwargs=bar, store=True
                )
                for _ in steps:
                    if stop.requested or failed.is_set():
                        break
        except _CheckpointLocked:  # writing the pending steps would wait for the file again
            failed.set()
            raise
        except BaseException:
            failed.set()
            _flush(sampler)
            raise
        _flush(sampler)
        starts[k] = None

    if workers <= 1:
        for k in todo:
            run(k)
        return
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="bayespelvis-ensemble") as pool:
        jobs = [pool.submit(run, k) for k in todo]
        while not all(j.done() for j in jobs):  # polled: a signal can reach the main thread while it waits
            wait(jobs, timeout=0.25, return_when=FIRST_EXCEPTION)
        for job in jobs:
            job.result()


def _kept(
    samplers: list[emcee.EnsembleSampler], burn: int, thin: int, n_steps: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int_]]:
    chains, lps, ens = [], [], []
    for k, s in enumerate(samplers):
        c = s.get_chain()[burn:n_steps:thin]  # (draws, walkers, n)
        lp = s.get_log_prob()[burn:n_steps:thin]
        chains.append(np.swapaxes(c, 0, 1))
        lps.append(lp.T)
        ens.append(np.full(c.shape[1], k))
    return np.concatenate(chains), np.concatenate(lps), np.concatenate(ens)


def _integrated_time(chain: NDArray[np.float64], n_par: int) -> NDArray[np.float64]:
    """emcee's integrated autocorrelation time per parameter (n_par,); ``inf`` where it is undefined.

    A walker that accepted no move in the window has a constant chain, whose
    autocorrelation is 0/0: the run is then not converged (tau = inf), which the
    convergence rule reports, rather than an error.
    """
    if len(chain) <= 10:
        return np.full(n_par, np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = emcee.autocorr.integrated_time(chain, tol=0, quiet=True)
    return np.where(np.isfinite(tau), tau, np.inf)


def _round(
    samplers: list[emcee.EnsembleSampler],
    settings: SamplerSettings,
    names: tuple[str, ...],
    tau_prev: NDArray[np.float64] | None,
) -> tuple[Diagnostics, dict[str, Any]]:
    n_steps = min(s.iteration for s in samplers)
    taus = [_integrated_time(s.get_chain()[n_steps // 2 : n_steps], len(names)) for s in samplers]
    tau = np.mean(taus, axis=0)  # ensemble average per parameter
    tau_max = float(np.max(tau)) if np.all(np.isfinite(tau)) else float("inf")
    burn = int(min(np.ceil(settings.burn_factor * tau_max), n_steps // 2)) if np.isfinite(tau_max) else n_steps // 2
    thin = max(1, int(tau_max // settings.thin_factor)) if np.isfinite(tau_max) else 1
    draws, _, ens = _kept(samplers, burn, thin, n_steps)
    diag = diagnose(draws, ens, names, tau=tau, burn=burn, thin=thin)
    # the largest tau (which sets burn-in, thinning and the length criterion) changed little since the last round
    stable = tau_prev is not None and bool(abs(tau_max - float(np.max(tau_prev))) <= settings.tau_rtol * tau_max)
    long_enough = (n_steps - burn) > settings.tau_factor * tau_max
    ok = (
        stable
        and long_enough
        and diag.max_rhat_between <= settings.rhat_max
        and diag.min_ess_bulk >= settings.ess_min
        and diag.min_ess_tail >= settings.ess_min
    )
    record = {
        "steps": int(n_steps),
        "tau": [float(t) for t in tau],
        "tau_max": tau_max,
        "tau_stable": stable,
        "steps_over_tau": float((n_steps - burn) / tau_max) if tau_max > 0 else float("inf"),
        "max_rhat": diag.max_rhat_between,
        "max_rhat_walkers": diag.max_rhat,
        "min_ess_bulk": diag.min_ess_bulk,
        "min_ess_tail": diag.min_ess_tail,
        "converged": bool(ok),
    }
    return diag, record
