"""Long statistical runs (``make test-slow``): MCMC coverage of the 7 cases, SBC, version A's misfit, resume."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from bayespelvis.bayes.coverage import coverage_study, format_coverage
from bayespelvis.bayes.sbc import sbc
from bayespelvis.bayes.workflow import run_study
from bayespelvis.frf.data import simulate
from tests.conftest import specimen

pytestmark = pytest.mark.slow


def test_mcmc_posterior_covers_the_truth_in_all_seven_cases(model, capsys):
    study = coverage_study(model)
    with capsys.disabled():
        print("\nMCMC coverage, version B, Eq. 8 data, 56 lines:\n" + format_coverage(study))
    assert all(r.converged for r in study.cases)
    assert study.all_within
    assert study.correlated_p > 0.001


def test_simulation_based_calibration_of_version_b(capsys):
    result = sbc(n_replications=100, seed=20261214, n_workers=2)
    with capsys.disabled():
        print(f"\nSBC (100 replications, updating grid, {result.converged.sum()} converged): p-values per parameter")
        for n, p in zip(result.names, result.p_values, strict=True):
            print(f"{n:>8}: {p:.3f}")
        print(
            f"min p x 20 = {result.p_values.min() * 20:.3f}; max R-hat {result.max_rhat.max():.4f}; "
            f"min ESS {result.min_ess.min():.0f}"
        )
    assert result.converged.all()  # every replication met the run's own convergence rule
    assert result.passes(alpha=0.01)


def test_version_a_posterior_is_flagged_and_its_bias_reported(model, capsys):
    theta = specimen(model, 7, seed=1007)
    data = simulate(model, theta, "updating", noise=True, rng=np.random.default_rng(1007))
    res = run_study(model, data, "A", truth=theta, modal_draws=0)  # from the updating optimum, as the study
    check = res.check
    assert check is not None
    assert "c_s_" in res.datatree.attrs["meta_start_outside_prior"]  # A's least-squares optimum lies outside the prior
    flat = res.sampling.flat()
    bias = (flat.mean(axis=0) - theta[:18]) / flat.std(axis=0, ddof=1)
    with capsys.disabled():
        print(
            f"\nversion A on case 7: PPC p = {check.p_value}, chi2/dof = {check.chi2_per_dof:.3g}; "
            "bias in posterior SDs:"
        )
        for n, b, rel in zip(res.sampling.names, bias, flat.mean(axis=0) / theta[:18] - 1, strict=True):
            print(f"{n:>8}: {b:12.1f} SD ({100 * rel:+.2f} %)")
    assert check.flagged and np.max(np.abs(bias)) > 10


def _checkpoint_steps(path) -> int:
    """Steps of the first ensemble in an emcee HDF5 checkpoint (0 while it does not exist); reads without locking."""
    import h5py

    try:
        with h5py.File(path, "r", locking=False) as f:
            return int(f["ensemble_0"].attrs["iteration"])
    except (OSError, KeyError):
        return 0


def test_sample_command_interrupted_by_sigint_resumes_to_the_same_chain(tmp_path):
    import emcee

    args = [
        sys.executable,
        "-m",
        "bayespelvis.cli.main",
        "sample",
        "--case",
        "7",
        "--grid",
        "screening",
        "--walkers",
        "40",
        "--chunk",
        "100",
        "--max-steps",
        "600",
        "--modal-draws",
        "0",
    ]
    subprocess.run([*args, "--out", str(tmp_path / "whole.h5")], check=True, capture_output=True)
    n_whole = _checkpoint_steps(tmp_path / "whole.h5")
    cut = tmp_path / "cut.h5"
    with subprocess.Popen([*args, "--out", str(cut)], stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        # interrupt once the first chunk is on disk (a fixed sleep would miss a run that has become faster)
        deadline = time.monotonic() + 300
        while _checkpoint_steps(cut) < 100 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert proc.poll() is None, "the run ended before it could be interrupted"
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=120)
    n_cut = _checkpoint_steps(cut)
    assert 100 <= n_cut < n_whole  # really cut half-way
    subprocess.run([*args, "--out", str(cut)], check=True, capture_output=True)
    for k in range(2):
        a = emcee.backends.HDFBackend(str(tmp_path / "whole.h5"), name=f"ensemble_{k}", read_only=True).get_chain()
        b = emcee.backends.HDFBackend(str(tmp_path / "cut.h5"), name=f"ensemble_{k}", read_only=True).get_chain()
        np.testing.assert_array_equal(a, b)
