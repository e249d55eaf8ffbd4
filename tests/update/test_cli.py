"""``bayespelvis update``: synthetic study, data files, JSON conventions, one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.cli.main import main
from bayespelvis.model.cases import get_case


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_update_case_json(capsys, model, tmp_path):
    f = tmp_path / "fit.json"
    code, out, _ = run(capsys, "update", "--case", "7", "--version", "B", "--starts", "1", "--json", "--out", str(f))
    assert code == 0
    obj = json.loads(out)
    assert set(obj) == {"version", "parameters", "cost", "trials", "modes"}
    assert obj["version"] == "B" and obj["trials"] == 3 and len(obj["modes"]) == 18  # start, refinement, 1 LHS
    truth = get_case(7).theta(model)
    assert_allclose([obj["parameters"][n] for n in model.parameters.names], truth, rtol=0.01, atol=0.01)
    full = json.loads(f.read_text())
    assert full["case"] == 7 and len(full["trial_log"]) == 3 and full["trial_log"][0]["origin"] == "equation-error"
    assert max(abs(v) for v in full["parameter_error"].values()) < 0.01
    assert 0 < full["modes"][0]["damping_ratio"] < 0.1  # a fraction, not percent


def test_update_a_data_file(capsys, tmp_path):
    data = tmp_path / "d.uff"
    assert (
        run(capsys, "simulate", "--case", "1", "--grid", "updating", "--noise", "--seed", "3", "--out", str(data))[0]
        == 0
    )
    code, out, err = run(capsys, "update", str(data), "--version", "A", "--starts", "0", "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert obj["version"] == "A" and obj["parameters"]["f_k"] == 0.0
    assert obj["parameters"]["k_ps_L"] == pytest.approx(2e5, rel=0.01)


def test_update_text_output(capsys):
    code, out, _ = run(capsys, "update", "--case", "2", "--noise-free", "--starts", "0")
    assert code == 0
    assert "version B, global search on case 2 (noise-free)" in out and "f_c" in out


def test_update_a_modal_grid_file_needs_the_updating_lines(capsys, tmp_path):
    data = tmp_path / "s.uff"
    run(capsys, "simulate", "--case", "1", "--grid", "screening", "--out", str(data))
    code, _, err = run(capsys, "update", str(data))
    assert code == 2 and "no line at 10.0 Hz" in err and len(err.strip().splitlines()) == 1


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


def test_update_version_choice_is_checked(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["update", "--case", "1", "--version", "C"])
    assert exc.value.code == 2
    assert "invalid choice: 'C'" in capsys.readouterr().err


def test_update_paper_method(capsys):
    code, out, _ = run(capsys, "update", "--case", "3", "--noise-free", "--method", "paper", "--max-trials", "20")
    assert code == 0 and "paper search" in out and "success" in out
    assert np.isfinite(float(out.split("cost ")[1].split()[0]))
