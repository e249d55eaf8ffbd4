"""The package's BLAS thread policy (issue 11): its hot calls at the machine's default threads and under the policy.

``make bench`` exports ``OPENBLAS_NUM_THREADS=1``, so the "default" arm sets the thread count back to what
OpenBLAS takes without it (one per core) for its block. Same group, same calls: compare the medians and minima.
The FRF and likelihood calls hardly reach BLAS's threaded paths; the updating residual + Jacobian (3136 x 20,
what ``bayespelvis update`` and the start search of ``sample`` spend their time in) does, and on a shared, busy
2-core VM it measured 30-34x slower at two threads than at one (see the note of issue 11). The tests at the end
check that a command runs under the policy and that a user's explicit thread count wins; they run in the default
suite too.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from bayespelvis._threads import BLAS_THREADS, THREAD_VARIABLES, blas_policy, blas_threads
from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.frf.data import simulate
from bayespelvis.frf.grids import UPDATING_GRID
from bayespelvis.frf.synthesis import frf
from bayespelvis.model.cases import CASES

MACHINE_DEFAULT = os.cpu_count() or 1


@pytest.fixture(scope="module")
def thetas(model):
    return CASES[7].theta(model) * np.random.default_rng(0).uniform(0.95, 1.05, (64, 20))


@pytest.fixture(scope="module")
def likelihood(model):
    data = simulate(model, CASES[7].theta(model), "updating", noise=True, rng=np.random.default_rng(7))
    return FRFLikelihood(model, data, model.parameters.names)


def _cycle(thetas):
    state = {"i": 0}

    def next_theta():
        state["i"] = (state["i"] + 1) % len(thetas)
        return thetas[state["i"]]

    return next_theta


@pytest.mark.parametrize("threads", ["machine-default", "policy"])
@pytest.mark.benchmark(group="threads: 28 FRFs, 56 lines")
def test_frf_updating_grid_threads(benchmark, model, thetas, threads):
    limit = MACHINE_DEFAULT if threads == "machine-default" else BLAS_THREADS
    nxt = _cycle(thetas)
    with threadpool_limits(limits=limit, user_api="blas"):
        h = benchmark(lambda: frf(model, nxt(), UPDATING_GRID.omega))
    assert h.shape == (28, 56)


@pytest.mark.parametrize("threads", ["machine-default", "policy"])
@pytest.mark.benchmark(group="threads: log-likelihood, batch of 64, 56 lines")
def test_likelihood_batch_threads(benchmark, likelihood, thetas, threads):
    limit = MACHINE_DEFAULT if threads == "machine-default" else BLAS_THREADS
    with threadpool_limits(limits=limit, user_api="blas"):
        lp = benchmark(lambda: likelihood(thetas))
    assert lp.shape == (64,) and np.all(np.isfinite(lp))


@pytest.mark.parametrize("threads", ["machine-default", "policy"])
@pytest.mark.benchmark(group="threads: updating residual + Jacobian, 56 lines, 20 parameters")
def test_update_residuals_jacobian_threads(benchmark, model, threads):
    """The call that dominates ``bayespelvis update`` (and the start search of ``sample``): 3136 x 20 Jacobians."""
    from bayespelvis.update.cost import UpdateCost

    data = simulate(model, CASES[7].theta(model), "updating", noise=True, rng=np.random.default_rng(7))
    cost = UpdateCost(model, data, "B")
    points = np.random.default_rng(0).uniform(0.95, 1.05, (256, 20))
    nxt = _cycle(points)
    limit = MACHINE_DEFAULT if threads == "machine-default" else BLAS_THREADS
    with threadpool_limits(limits=limit, user_api="blas"):
        r, jac = benchmark(lambda: cost.residuals_jacobian(nxt()))
    assert jac.shape == (3136, 20) and r.shape == (3136,)


def _blas_threads_now():
    return sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})


def test_a_command_runs_under_the_policy_and_restores_the_threads_after_it(monkeypatch, capsys):
    from bayespelvis.cli import main as cli_main
    from bayespelvis.cli import modes

    seen = {}

    def spy(args):
        seen["threads"] = _blas_threads_now()
        seen["env"] = os.environ.get("OPENBLAS_NUM_THREADS")
        return 0

    monkeypatch.setattr(modes, "run", spy)
    for name in THREAD_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    with threadpool_limits(limits=2, user_api="blas"):
        assert cli_main.main(["modes"]) == 0
        assert seen == {"threads": [BLAS_THREADS], "env": str(BLAS_THREADS)}  # worker processes inherit it
        assert _blas_threads_now() == [2] and "OPENBLAS_NUM_THREADS" not in os.environ


_PROBE = """
import json, os, sys
from threadpoolctl import threadpool_info
from bayespelvis.cli import main, modes
seen = {}
def spy(args):
    seen["threads"] = sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
    return 0
modes.run = spy
code = main.main(["modes"])
print(json.dumps({"code": code, **seen}))
"""


@pytest.mark.parametrize(("env", "expected"), [({}, [BLAS_THREADS]), ({"OPENBLAS_NUM_THREADS": "2"}, [2])])
def test_the_command_in_a_shell_gets_the_policy_unless_the_user_chose(env, expected):
    """A fresh process as a shell starts it: no thread variable -> the policy; the user's OPENBLAS_NUM_THREADS wins."""
    base = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], env={**base, **env}, capture_output=True, text=True, timeout=120, check=True
    )
    assert json.loads(out.stdout) == {"code": 0, "threads": expected}


def test_the_policy_respects_the_users_variables():
    assert blas_policy({}) == BLAS_THREADS
    assert blas_policy({"OMP_NUM_THREADS": "4"}) is None
    assert blas_policy({"OPENBLAS_NUM_THREADS": " "}) == BLAS_THREADS  # empty: not a choice


def test_blas_threads_limits_a_block_and_refuses_a_bad_limit():
    with threadpool_limits(limits=2, user_api="blas"):
        with blas_threads(1) as applied:
            assert applied == 1 and _blas_threads_now() == [1]
        assert _blas_threads_now() == [2]
    from bayespelvis.errors import ParameterError

    with pytest.raises(ParameterError, match=r"BLAS thread limit must be a positive integer, got 0"):
        with blas_threads(0):
            pass
