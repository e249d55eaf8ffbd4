"""``bayespelvis update``: synthetic study on specimens, data files, JSON conventions, exit status, one-line errors."""

from __future__ import annotations

import json
import re
from types import SimpleNamespace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.cli.main import main
from bayespelvis.frf.data import simulate
from bayespelvis.io.uff import read_uff
from bayespelvis.update.cost import UpdateCost
from tests.conftest import specimen
from tests.update.conftest import NOISE_FREE_RTOL, assert_consistent_with_the_noise


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_update_case_json(capsys, model, tmp_path):
    """A specimen with the recording's noise: the global minimum, every parameter within 5 posterior SDs of the truth.

    (The paper's 1 % is not asked for: the noise alone makes the SDs 0.4-3 % of the values on 56 lines.)
    """
    f = tmp_path / "fit.json"
    argv = ["update", "--case", "7", "--specimen", "7", "--version", "B", "--starts", "1", "--json", "--out", str(f)]
    code, out, _ = run(capsys, *argv)
    assert code == 0
    obj = json.loads(out)
    assert set(obj) == {"version", "parameters", "success", "cost", "trials", "modes"}
    assert obj["success"] and obj["version"] == "B" and len(obj["modes"]) == 18
    full = json.loads(f.read_text())
    truth = specimen(model, 7, 7)  # --specimen 7: the CLI draws what tests/conftest.py draws
    assert_allclose([full["truth"][n] for n in model.parameters.names], truth, rtol=1e-15)
    assert full["case"] == 7 and full["trial_log"][0]["origin"] == "equation-error"
    # the equation-error start, its refinements, one Latin-hypercube start
    assert full["trial_log"][-1]["origin"] == "latin-hypercube" and obj["trials"] == len(full["trial_log"]) <= 6
    data = simulate(model, truth, "updating", noise=True, rng=np.random.default_rng(0))  # --seed 0
    theta = np.array([obj["parameters"][n] for n in model.parameters.names])
    assert obj["cost"] == pytest.approx(UpdateCost(model, data, "B").cost_theta(theta), rel=1e-12)
    names = tuple(model.parameters.names)
    assert_consistent_with_the_noise(model, data, SimpleNamespace(cost=obj["cost"], names=names, theta=theta), truth)
    assert 0 < full["modes"][0]["damping_ratio"] < 0.1  # a fraction, not percent


def test_update_a_data_file(capsys, model, tmp_path):
    """A recorded specimen (its truth written beside it): version A on case 1 is the true model, within 5 SDs."""
    data = tmp_path / "d.uff"
    sim = ["simulate", "--case", "1", "--specimen", "4", "--record-truth", "--grid", "updating", "--noise"]
    assert run(capsys, *sim, "--seed", "3", "--out", str(data))[0] == 0
    code, out, err = run(capsys, "update", str(data), "--version", "A", "--starts", "0", "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert obj["version"] == "A" and obj["success"] and obj["parameters"]["f_k"] == 0.0
    recorded = json.loads((tmp_path / "d.uff.truth.json").read_text())
    truth = model.parameters.vector(recorded["truth"])
    assert_allclose(truth, specimen(model, 1, 4), rtol=1e-15)
    theta = np.array([obj["parameters"][n] for n in model.parameters.names])
    assert obj["parameters"]["k_ps_L"] != pytest.approx(2e5, rel=0.01)  # not the book value: the specimen's
    fit = SimpleNamespace(cost=obj["cost"], names=model.free_parameters("A"), theta=theta)
    assert_consistent_with_the_noise(model, read_uff(data), fit, truth)


def test_update_text_output_names_the_specimen(capsys):
    code, out, _ = run(capsys, "update", "--case", "2", "--specimen", "5", "--noise-free", "--starts", "0")
    assert code == 0
    head = out.splitlines()[0]
    assert head.startswith("version B, global search on case 2, specimen 5 (noise-free): cost ")
    assert head.endswith("success (converged)") or "; success (" in head
    assert "f_c" in out and "truth" in out.splitlines()[1]


@pytest.mark.filterwarnings("always::UserWarning")
def test_update_exits_1_when_the_search_does_not_succeed(capsys):
    """The paper's threshold (1e-13) is below the recording's noise floor: one start set is never accepted."""
    code, out, err = run(capsys, "update", "--case", "1", "--method", "paper", "--max-trials", "1")
    assert code == 1
    assert "case 1, nominal parameters (Eq. 8 noise, seed 0)" in out and "NOT successful (no full fit was made)" in out
    warning, failure = err.strip().splitlines()  # the screening's cost is beyond the noise: said, then the status
    assert re.fullmatch(r"bayespelvis update: warning: the fit's cost is [\d.]+ times the noise floor .*", warning)
    assert "did not succeed" in failure and "exit status 1" in failure
    code, out, _ = run(capsys, "update", "--case", "1", "--method", "paper", "--max-trials", "1", "--json")
    assert code == 1 and json.loads(out)["success"] is False


def test_update_fix_and_set_choose_the_free_parameters_and_the_truth(capsys, model):
    """--set puts f_c = 0.3 into the specimen, --fix holds the fit's f_k, f_c at the true values: 18 free, exact."""
    argv = ["update", "--case", "7", "--specimen", "2", "--set", "f_c=0.3", "--noise-free", "--starts", "0"]
    code, out, err = run(capsys, *argv, "--fix", "f_k=1,f_c=0.3", "--json")
    assert code == 0, err
    obj = json.loads(out)
    truth = specimen(model, 7, 2)
    truth[model.parameters.index("f_c")] = 0.3
    assert obj["version"] == "custom" and obj["success"]
    assert obj["parameters"]["f_k"] == 1.0 and obj["parameters"]["f_c"] == 0.3
    assert_allclose([obj["parameters"][n] for n in model.parameters.names], truth, rtol=NOISE_FREE_RTOL)
    code, out, _ = run(capsys, "update", "--case", "1", "--noise-free", "--starts", "0", "--free", "k_ps_L,k_ps_R")
    assert code == 0 and "version custom" in out
    assert "k_ps_L" in out and "m_sac" in out  # every parameter is printed, the two free ones fitted


def test_update_a_modal_grid_file_needs_the_updating_lines(capsys, tmp_path):
    data = tmp_path / "s.uff"
    run(capsys, "simulate", "--case", "1", "--grid", "screening", "--out", str(data))
    code, _, err = run(capsys, "update", str(data))
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "holds 12 of the updating grid's 56 lines (0-550 Hz every 10 Hz; none at 10, 20, 30 ... Hz)" in err
    assert err.strip().endswith("choose lines with --lines all")


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["update"], "give either a data file or --case"),
        (["update", "x.uff", "--case", "1"], "give either a data file or --case"),
        (["update", "--case", "1", "--starts", "-2"], "--starts -2"),
        (["update", "--case", "1", "--seed", "-1"], "--seed -1"),
        (["update", "--case", "1", "--max-trials", "0"], "--max-trials 0"),
        (["update", "missing.uff"], "does not exist"),
        (["update", "missing.uff", "--noise-free"], "--noise-free applies to --case only"),
        (["update", "--case", "1", "--out", "/no/such/dir/fit.json"], "does not exist"),
        (["update", "--case", "1", "--version", "C"], "version 'C' is not in the model file"),
        (["update", "--case", "1", "--version", "A", "--free", "k_ph"], "give --version or --free, not both"),
        (["update", "--case", "1", "--free", "k_xx"], "unknown parameter 'k_xx'"),
        (["update", "--case", "1", "--fix", "f_k"], "expected name=value pairs"),
        (["update", "--case", "1", "--fix", "f_k=1", "--method", "paper"], "--free and --fix need --method global"),
        (["update", "x.uff", "--specimen", "1"], "--specimen and --set apply to --case only"),
        (["update", "--case", "1", "--spread", "0.1"], "--spread needs --specimen SEED"),
        (["update", "--case", "1", "--specimen", "-1"], "--specimen -1"),
    ],
)
def test_update_errors_are_one_line(capsys, argv, match):
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert match in err and len(err.strip().splitlines()) == 1


def test_update_rejects_garbage_files(capsys, tmp_path):
    bad = tmp_path / "bad.uff"
    bad.write_text("not a uff file\n")
    code, _, err = run(capsys, "update", str(bad))
    assert code == 2 and err.startswith("bayespelvis update: error:")


def test_update_paper_method(capsys):
    code, out, _ = run(capsys, "update", "--case", "3", "--noise-free", "--method", "paper", "--max-trials", "20")
    assert code == 0 and "paper search on case 3, nominal parameters (noise-free)" in out and "; success (" in out
    assert np.isfinite(float(out.split("cost ")[1].split()[0]))


@pytest.mark.filterwarnings("always::UserWarning")
def test_a_fit_beyond_the_recordings_noise_is_said(capsys, tmp_path):
    """Conjugated FRFs (a sign convention the model does not have): the search "succeeds" at 1e4 x the noise floor;
    the command says that the model does not describe the recording. Its own recording: nothing said."""
    from dataclasses import replace

    from bayespelvis.io.uff import read_uff, write_uff

    assert (
        main(
            [
                "simulate",
                "--grid",
                "updating",
                "--specimen",
                "2",
                "--noise",
                "--seed",
                "1",
                "--out",
                str(tmp_path / "r.uff"),
            ]
        )
        == 0
    )
    data = read_uff(tmp_path / "r.uff")
    write_uff(tmp_path / "conj.uff", replace(data, H=np.conj(data.H)))
    capsys.readouterr()
    code, _, err = run(capsys, "update", str(tmp_path / "r.uff"), "--starts", "0")
    assert code == 0 and "noise floor of the recording" not in err
    code, _, err = run(capsys, "update", str(tmp_path / "conj.uff"), "--starts", "0")
    ratio = float(re.search(r"warning: the fit's cost is ([\d.e+]+) times the noise floor", err).group(1))
    assert ratio > 100
