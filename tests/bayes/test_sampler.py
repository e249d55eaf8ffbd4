"""Posterior density, MAP, and the emcee sampler: checkpoints, resume, interruption, bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import emcee
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from bayespelvis._threads import KERNEL_THREADS_VARIABLE
from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import Posterior, find_map
from bayespelvis.bayes.sampler import SamplerSettings, ensure_checkpoint_free, sample_posterior
from bayespelvis.errors import ParameterError
from bayespelvis.model.terms import Term

FAST = SamplerSettings(n_walkers=40, n_ensembles=2, chunk=50, min_steps=100, max_steps=150, seed=3)


def test_log_prob_is_minus_inf_outside_the_prior(posterior7, case7_updating):
    _, theta = case7_updating
    x = posterior7.to_x(theta)
    out = x.copy()
    out[0] *= 1.5  # m_ili_L at +50 %, prior +-30 %
    lp = posterior7.log_prob(np.stack([x, out]))
    assert np.isfinite(lp[0]) and lp[1] == -np.inf


def test_map_recovers_the_truth_within_its_laplace_sd(map7, case7_updating):
    _, theta = case7_updating
    z = (map7.theta - theta) / (map7.sd * np.abs(np.where(theta == 0, 1.0, theta)))
    assert map7.success
    assert np.max(np.abs(z)) < 5


def test_map_from_a_perturbed_start_is_the_same_point(posterior7, map7, case7_updating):
    _, theta = case7_updating
    again = find_map(posterior7, theta * np.r_[np.full(18, 1.002), 1.0, 1.0])
    assert_allclose(again.x, map7.x, rtol=0, atol=1e-3 * map7.sd.min())


def test_start_outside_the_prior_is_a_clear_error(posterior7, case7_updating):
    _, theta = case7_updating
    bad = theta.copy()
    bad[2] *= 2.0
    with pytest.raises(
        ParameterError, match=rf"start point lies outside the prior: m_sac={bad[2]:.6g} not in \[0\.252, 0\.468\]"
    ):
        find_map(posterior7, bad)


class _NaNStiffness(Term):
    """A broken frequency law: NaN above 300 Hz (to test that NaN is never silently accepted)."""

    name = "broken"
    matrix = "K"
    parameters = ()

    def coefficient(self, omega, law):
        return np.where(omega > 2 * np.pi * 300, np.nan, 0.0).astype(complex)

    def coefficient_derivative(self, omega, law, name):
        raise KeyError(name)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_a_likelihood_returning_nan_is_a_clear_error(model, case7_updating):
    data, theta = case7_updating
    broken = model.with_terms(_NaNStiffness())
    post = Posterior(FRFLikelihood(broken, data, model.parameters.names))
    with pytest.raises(
        ParameterError, match=rf"log-likelihood is NaN at m_ili_L={theta[0]:.6g}, m_ili_R={theta[1]:.6g}"
    ):
        post.log_prob(post.to_x(theta))


def _chains(path, n):
    return [emcee.backends.HDFBackend(str(path), name=f"ensemble_{k}", read_only=True).get_chain() for k in range(n)]


def test_resume_after_interruption_gives_the_uninterrupted_chain(tmp_path, posterior7, map7):
    whole = sample_posterior(posterior7, map7, FAST, path=tmp_path / "whole.h5")
    assert whole.n_steps == 150 and not whole.interrupted

    def interrupt(record):  # Ctrl-C right after the first round
        if record["steps"] == 50:
            os.kill(os.getpid(), signal.SIGINT)

    first = sample_posterior(posterior7, map7, FAST, path=tmp_path / "split.h5", on_round=interrupt)
    assert first.interrupted and first.n_steps < 150
    second = sample_posterior(posterior7, map7, FAST, path=tmp_path / "split.h5")
    assert second.n_steps == 150
    for a, b in zip(_chains(tmp_path / "whole.h5", 2), _chains(tmp_path / "split.h5", 2), strict=True):
        assert_array_equal(a, b)
    assert_array_equal(whole.draws, second.draws)
    assert [r["steps"] for r in second.history] == [50, 100, 150]


def _hold_open(path, seconds):
    """Another process that keeps ``path`` open for reading (and so HDF5-locked) for ``seconds``."""
    code = (
        "import sys, time, h5py\n"
        "f = h5py.File(sys.argv[1], 'r')\n"
        "print('open', flush=True)\n"
        "time.sleep(float(sys.argv[2]))\n"
        "f.close()\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(path), str(seconds)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "open"
    return proc


def test_a_reader_holding_the_checkpoint_delays_the_sampler_instead_of_crashing_it(tmp_path, posterior7, map7):
    from dataclasses import replace

    path = tmp_path / "locked.h5"
    settings = replace(FAST, max_steps=100)
    whole = sample_posterior(posterior7, map7, settings, path=path)
    reader = _hold_open(path, 1.5)  # a user looks at the file with h5py while the run resumes
    again = sample_posterior(posterior7, map7, settings, path=path)
    reader.communicate(timeout=30)
    assert_array_equal(again.draws, whole.draws)


def test_a_checkpoint_that_stays_locked_is_a_clear_error(tmp_path, posterior7, map7, monkeypatch):
    from dataclasses import replace

    import bayespelvis.bayes.sampler as sampler

    path = tmp_path / "locked.h5"
    sample_posterior(posterior7, map7, replace(FAST, max_steps=100), path=path)
    monkeypatch.setattr(sampler, "_LOCK_WAIT_S", (0.05,))
    reader = _hold_open(path, 3.0)
    try:
        with pytest.raises(ParameterError, match=r"stays locked by another process .* run the same command again"):
            sample_posterior(posterior7, map7, replace(FAST, max_steps=100), path=path)
    finally:
        reader.communicate(timeout=30)


def test_resume_with_other_settings_is_refused(tmp_path, posterior7, map7):
    from dataclasses import replace

    sample_posterior(posterior7, map7, replace(FAST, max_steps=100), path=tmp_path / "r.h5")
    with pytest.raises(ParameterError, match=rf"holds a run with other settings \(seed {FAST.seed} there, 4 here\)"):
        sample_posterior(posterior7, map7, replace(FAST, max_steps=100, seed=4), path=tmp_path / "r.h5")


def test_a_run_stopped_at_its_step_budget_is_extended_by_a_larger_one(tmp_path, posterior7, map7):
    """Only the stopping rule may change on a resume: the chain continues where it stopped, as one run would."""
    from dataclasses import replace

    path = tmp_path / "ext.h5"
    first = sample_posterior(posterior7, map7, replace(FAST, max_steps=100), path=path)
    assert first.n_steps == 100 and not first.converged
    longer = sample_posterior(posterior7, map7, replace(FAST, max_steps=150), path=path)
    assert longer.resumed_at == 100 and longer.n_steps == 150
    straight = sample_posterior(posterior7, map7, replace(FAST, max_steps=150))
    np.testing.assert_array_equal(longer.log_prob, straight.log_prob)


def test_in_memory_run_reports_diagnostics(posterior7, map7):
    res = sample_posterior(posterior7, map7, FAST)
    assert res.draws.shape[0] == 80 and res.draws.shape[2] == 20
    assert res.diagnostics.rhat.shape == (20,) and np.all(res.diagnostics.ess_bulk > 0)
    assert 0.1 < res.acceptance < 0.9
    assert not res.converged  # 150 steps cannot be 50 autocorrelation times


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_ensembles": 1}, r"n_ensembles must be >= 2"),
        ({"chunk": 5}, r"chunk must be >= 10 steps, got 5"),
        ({"moves": "hmc"}, r"moves 'hmc' must be one of"),
        ({"max_steps": 10, "min_steps": 100}, r"max_steps 10 is below min_steps 100"),
        ({"rhat_max": -1.0}, r"rhat_max must be a positive number, got -1\.0"),
        ({"n_walkers": 2.5}, r"n_walkers must be a non-negative integer, got 2\.5"),
    ],
)
def test_bad_sampler_settings(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        SamplerSettings(**kwargs)


def test_too_few_walkers(posterior7, map7):
    with pytest.raises(ParameterError, match=r"n_walkers 30 must be at least twice the 20 parameters"):
        sample_posterior(posterior7, map7, SamplerSettings(n_walkers=30))


# A sampling run in a process of its own, on the same posterior as the fixtures (case 7 on specimen 7, updating
# grid, seed 11: tests/bayes/conftest.py):
# argv = checkpoint, max_steps. It prints "round N" after each round, so that a test can act on a run in progress,
# and "resumed_at N" at the end; the library's notices (logging) go to stderr.
_CHILD = """
import logging, sys
import numpy as np
from bayespelvis._threads import KERNEL_THREADS_VARIABLE
from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import Posterior, find_map
from bayespelvis.bayes.sampler import SamplerSettings, ensure_checkpoint_free, sample_posterior
from bayespelvis.frf.data import simulate
from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import CASES
from bayespelvis.model.specimens import draw_specimen

logging.basicConfig(stream=sys.stderr, level=logging.INFO, format="%(message)s")
model = default_model()
theta = CASES[7].theta(model, draw_specimen(model, np.random.default_rng(7)))
data = simulate(model, theta, "updating", noise=True, rng=np.random.default_rng(11))
post = Posterior(FRFLikelihood(model, data, model.parameters.names))
settings = SamplerSettings(n_walkers=40, n_ensembles=2, chunk=50, min_steps=100, max_steps=int(sys.argv[2]), seed=3)
res = sample_posterior(
    post, find_map(post, theta), settings, path=sys.argv[1], on_round=lambda r: print("round", r["steps"], flush=True)
)
print("resumed_at", res.resumed_at, flush=True)
"""


def _child(path, max_steps=150):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
    return subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path), str(max_steps)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _wait_for_line(proc, line):
    assert proc.stdout is not None
    for got in proc.stdout:
        if got.strip() == line:
            return
    raise AssertionError(f"the run ended before printing {line!r}: {proc.communicate()[1]}")


def test_resume_after_sigkill_gives_the_uninterrupted_chain(tmp_path, posterior7, map7):
    """SIGKILL (no handler, no clean-up) in the second round, then the same run again: the same chain."""
    import time

    sample_posterior(posterior7, map7, FAST, path=tmp_path / "whole.h5")
    path = tmp_path / "killed.h5"
    proc = _child(path)
    _wait_for_line(proc, "round 50")
    time.sleep(0.3)  # into the second round: a part of a round is on disk
    proc.kill()
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    killed_at = [emcee.backends.HDFBackend(str(path), name=f"ensemble_{k}", read_only=True).iteration for k in (0, 1)]
    assert 50 <= min(killed_at) < 150  # really cut inside the run
    again = _child(path)
    out, err = again.communicate(timeout=120)
    assert again.returncode == 0, err
    assert f"resumed_at {min(killed_at)}" in out
    assert f"resuming checkpoint {str(path)!r} at step {min(killed_at)}" in err
    for a, b in zip(_chains(tmp_path / "whole.h5", 2), _chains(path, 2), strict=True):
        assert_array_equal(a, b)
    assert not (tmp_path / "killed.h5.lock").exists()


def test_a_second_run_on_a_checkpoint_in_use_is_a_one_line_error_and_the_file_stays_intact(tmp_path, posterior7, map7):
    whole = sample_posterior(posterior7, map7, FAST, path=tmp_path / "whole.h5")
    path = tmp_path / "shared.h5"
    first = _child(path)
    try:
        _wait_for_line(first, "round 50")
        with pytest.raises(ParameterError, match=r"is in use by another run \(pid \d+ on .*\); wait for it") as info:
            sample_posterior(posterior7, map7, FAST, path=path)
        assert "\n" not in str(info.value)
        with pytest.raises(ParameterError, match=r"is in use by another run"):
            ensure_checkpoint_free(path)
    finally:
        out, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    assert "resumed_at None" in out  # the first run was not disturbed
    for a, b in zip(_chains(tmp_path / "whole.h5", 2), _chains(path, 2), strict=True):
        assert_array_equal(a, b)
    ensure_checkpoint_free(path)  # free again once the run ended
    again = sample_posterior(posterior7, map7, FAST, path=path)
    assert again.resumed_at == 150 and again.n_steps == 150
    assert_array_equal(again.draws, whole.draws)


def test_a_checkpoint_that_is_not_a_regular_file_is_refused(tmp_path, posterior7, map7):
    (tmp_path / "dir.h5").mkdir()
    with pytest.raises(ParameterError, match=r"checkpoint file '.*dir\.h5' exists and is not a regular file"):
        sample_posterior(posterior7, map7, FAST, path=tmp_path / "dir.h5")


def test_a_run_killed_while_setting_up_its_file_still_resumes(tmp_path, posterior7, map7):
    """A file that holds the settings but no ensemble yet (killed right after creating it) starts afresh."""
    from dataclasses import replace

    from bayespelvis.bayes.sampler import _data_fingerprint, _mark

    settings = replace(FAST, max_steps=100)
    path = tmp_path / "early.h5"
    _mark(path, settings, posterior7.names, _data_fingerprint(posterior7))
    res = sample_posterior(posterior7, map7, settings, path=path)
    fresh = sample_posterior(posterior7, map7, settings)
    assert res.n_steps == 100 and res.resumed_at == 0
    assert_array_equal(res.draws, fresh.draws)


def test_resume_on_other_data_is_refused(tmp_path, model, posterior7, map7, case7_updating):
    """The checkpoint's fingerprint: other lines of the same recording (or other data) never continue its chain."""
    from dataclasses import replace

    data, _ = case7_updating
    short = replace(FAST, chunk=10, min_steps=10, max_steps=10)
    sample_posterior(posterior7, map7, short, path=tmp_path / "r.h5")
    fewer = replace(data, frequency_hz=data.frequency_hz[::2], H=data.H[:, ::2])
    other = Posterior(FRFLikelihood(model, fewer, model.parameters.names))
    with pytest.raises(ParameterError, match=r"holds a run on other data \(another file, other lines"):
        sample_posterior(other, map7, short, path=tmp_path / "r.h5")
    again = sample_posterior(posterior7, map7, short, path=tmp_path / "r.h5")  # the same data: resumed
    assert again.resumed_at == 10


def _hook_log_prob(monkeypatch, hook):
    """``Posterior.log_prob`` patched to call ``hook(n)`` before its n-th call; the call count and the original."""
    calls = {"n": 0}
    log_prob = Posterior.log_prob

    def hooked(self, x):
        calls["n"] += 1
        hook(calls["n"])
        return log_prob(self, x)

    monkeypatch.setattr(Posterior, "log_prob", hooked)
    return calls, log_prob


def _sigint_at(n_call):
    """A hook sending SIGINT to this process at the ``n_call``-th log-posterior call."""
    return lambda n: os.kill(os.getpid(), signal.SIGINT) if n == n_call else None


def _count_opens(monkeypatch, sampler_module):
    """The modes of every opening of a checkpoint file from now on (a list that fills)."""
    opens = []
    real_open = sampler_module._open_h5
    monkeypatch.setattr(sampler_module, "_open_h5", lambda *a, **k: opens.append(a[1]) or real_open(*a, **k))
    return opens


def _iterations_on_disk(path):
    """Steps of each ensemble that another reader sees in the file."""
    return [emcee.backends.HDFBackend(str(path), name=f"ensemble_{k}", read_only=True).iteration for k in (0, 1)]


def test_the_checkpoint_writes_its_steps_in_batches_and_every_read_sees_them(tmp_path, monkeypatch):
    """emcee's backend opened the file three times a step (~2 ms, as much as 64 compiled likelihoods)."""
    from bayespelvis.bayes import sampler as sampler_module

    opens = _count_opens(monkeypatch, sampler_module)
    monkeypatch.setattr(sampler_module, "_FLUSH_S", 1e9)
    monkeypatch.setattr(sampler_module, "_FLUSH_STEPS", 40)
    path = tmp_path / "batched.h5"
    backend = sampler_module._backend(path, 0)
    backend.reset(6, 3)
    backend.grow(100, None)
    rng = np.random.default_rng(0)
    steps = [emcee.State(rng.normal(size=(6, 3)), log_prob=rng.normal(size=6), random_state=(i,)) for i in range(100)]
    opens.clear()
    for i, s in enumerate(steps):
        backend.save_step(s, np.arange(6) % 2 == i % 2)
    assert opens == ["a", "a"]  # steps 40 and 80, one open each
    on_disk = emcee.backends.HDFBackend(str(path), name="ensemble_0", read_only=True)
    assert on_disk.iteration == 80  # another process sees the written steps
    assert backend.iteration == 100  # a read through the backend writes the pending ones first
    assert on_disk.iteration == 100
    assert_array_equal(backend.get_chain(), np.stack([s.coords for s in steps]))
    assert_array_equal(backend.get_log_prob(), np.stack([s.log_prob for s in steps]))
    assert_array_equal(backend.accepted, np.full(6, 50))
    assert backend.random_state == [99]
    with pytest.raises(ValueError, match="does not fit"):
        backend.save_step(emcee.State(np.zeros((5, 3)), log_prob=np.zeros(5)), np.zeros(5, dtype=bool))


def test_an_interrupted_run_writes_its_pending_steps(tmp_path, posterior7, map7, monkeypatch):
    """SIGINT in the middle of a round, no write due by time or count: the steps taken are on disk."""
    from bayespelvis.bayes import sampler as sampler_module

    monkeypatch.setenv(KERNEL_THREADS_VARIABLE, "1")  # the ensembles one after the other
    monkeypatch.setattr(sampler_module, "_FLUSH_S", 1e9)
    monkeypatch.setattr(sampler_module, "_FLUSH_STEPS", 10**9)
    _, log_prob = _hook_log_prob(monkeypatch, _sigint_at(60))  # ~30 steps in (two half-ensemble moves a step)
    path = tmp_path / "int.h5"
    with pytest.raises(KeyboardInterrupt):  # the second ensemble has no step: no result (the CLI exits 130)
        sample_posterior(posterior7, map7, FAST, path=path)
    on_disk = _iterations_on_disk(path)
    assert 20 < on_disk[0] < 50 and on_disk[1] == 0  # no write was due: the stop wrote them
    monkeypatch.setattr(Posterior, "log_prob", log_prob)
    again = sample_posterior(posterior7, map7, FAST, path=path)
    assert again.resumed_at == 0 and again.n_steps == 150
    whole = sample_posterior(posterior7, map7, FAST)
    assert_array_equal(again.draws, whole.draws)


def _recording_log_prob(monkeypatch):
    """Posterior.log_prob patched to record the calling thread's name and kernel thread count."""
    import threading

    from bayespelvis._threads import kernel_threads

    seen = []
    _hook_log_prob(monkeypatch, lambda n: seen.append((threading.current_thread().name, kernel_threads())))
    return seen


@pytest.mark.parametrize(("threads", "budget"), [("2", 1), ("4", 2)])
def test_ensembles_in_parallel_threads_make_the_chains_of_one_after_the_other(
    tmp_path, posterior7, map7, monkeypatch, threads, budget
):
    monkeypatch.setenv(KERNEL_THREADS_VARIABLE, threads)
    seen = _recording_log_prob(monkeypatch)
    parallel = sample_posterior(posterior7, map7, FAST, path=tmp_path / "two.h5")
    in_threads = {name for name, _ in seen if name.startswith("bayespelvis-ensemble")}
    assert len(in_threads) == 2  # each ensemble in a thread of its own
    assert {n for name, n in seen if name in in_threads} == {budget}  # with its share of the kernel's threads
    monkeypatch.setenv(KERNEL_THREADS_VARIABLE, "1")
    seen.clear()
    serial = sample_posterior(posterior7, map7, FAST, path=tmp_path / "one.h5")
    assert {name for name, _ in seen} == {"MainThread"}
    assert_array_equal(parallel.draws, serial.draws)
    assert_array_equal(parallel.log_prob, serial.log_prob)
    for a, b in zip(_chains(tmp_path / "two.h5", 2), _chains(tmp_path / "one.h5", 2), strict=True):
        assert_array_equal(a, b)


def test_an_interrupt_stops_both_parallel_ensembles_and_the_run_resumes_to_the_same_chain(
    tmp_path, posterior7, map7, monkeypatch
):
    monkeypatch.setenv(KERNEL_THREADS_VARIABLE, "2")
    _, log_prob = _hook_log_prob(monkeypatch, _sigint_at(120))  # ~30 steps into both ensembles, in the first round
    path = tmp_path / "par.h5"
    first = sample_posterior(posterior7, map7, FAST, path=path)
    assert first.interrupted and 0 < first.n_steps < 50
    on_disk = _iterations_on_disk(path)
    assert min(on_disk) == first.n_steps and max(on_disk) < 50
    monkeypatch.setattr(Posterior, "log_prob", log_prob)
    again = sample_posterior(posterior7, map7, FAST, path=path)
    assert again.n_steps == 150
    assert_array_equal(again.draws, sample_posterior(posterior7, map7, FAST).draws)


def test_an_exception_in_one_parallel_ensemble_stops_the_other_and_their_steps_are_written(
    tmp_path, posterior7, map7, monkeypatch
):
    from bayespelvis.bayes import sampler as sampler_module

    monkeypatch.setenv(KERNEL_THREADS_VARIABLE, "2")
    monkeypatch.setattr(sampler_module, "_FLUSH_S", 1e9)
    monkeypatch.setattr(sampler_module, "_FLUSH_STEPS", 10**9)

    def failing(n):
        if n == 40:  # ~10 steps into both ensembles
            raise RuntimeError("a likelihood failed")

    calls, _ = _hook_log_prob(monkeypatch, failing)
    path = tmp_path / "fail.h5"
    with pytest.raises(RuntimeError, match="a likelihood failed"):
        sample_posterior(posterior7, map7, FAST, path=path)
    assert calls["n"] < 60  # the other ensemble stopped at its next step, not at the round's 50
    on_disk = _iterations_on_disk(path)
    # no write was due: the exit wrote each one's steps. 40 calls are 20 steps (two half-ensemble moves a step),
    # shared between the threads as the scheduler had it (12 and 6 on a loaded machine), the ones under way lost
    assert len(on_disk) == 2 and max(on_disk) < 20 and sum(on_disk) >= 16


@pytest.mark.parametrize(("flush_s", "opens"), [(1e9, 2), (0.0, 100)])
def test_the_checkpoint_is_written_when_its_time_is_due(tmp_path, monkeypatch, flush_s, opens):
    from bayespelvis.bayes import sampler as sampler_module

    counted = _count_opens(monkeypatch, sampler_module)
    monkeypatch.setattr(sampler_module, "_FLUSH_S", flush_s)
    monkeypatch.setattr(sampler_module, "_FLUSH_STEPS", 50)
    backend = sampler_module._backend(tmp_path / "timed.h5", 0)
    backend.reset(6, 3)
    backend.grow(100, None)
    counted.clear()
    for i in range(100):
        backend.save_step(emcee.State(np.full((6, 3), float(i)), log_prob=np.zeros(6), random_state=(i,)), np.ones(6))
    assert len(counted) == opens
