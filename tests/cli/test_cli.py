"""The command line: simulate, modes, demo; bad arguments exit 2 with a one-line message."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.cli.main import main
from bayespelvis.io.uff import read_uff
from tests.conftest import reference_case


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_modes_json_follows_the_conventions(capsys, reference):
    code, out, _ = run(capsys, "modes", "--case", "7", "--exact", "--json")
    assert code == 0
    obj = json.loads(out)
    assert obj["case"] == 7 and obj["f_k"] == 1.0 and obj["f_c"] == 1.0
    ref = reference_case(reference, 7)
    assert [m["mode"] for m in obj["modes"]] == list(range(1, 19))
    assert_allclose([m["frequency_hz"] for m in obj["modes"]], ref["fixed_point_frequency_hz"], rtol=1e-7)
    assert_allclose([m["damping_ratio"] for m in obj["modes"]], ref["fixed_point_damping_ratio"], atol=1e-9)
    assert_allclose([m["exact_frequency_hz"] for m in obj["modes"]], ref["exact_frequency_hz"], rtol=1e-9)
    assert [m["iterations"] for m in obj["modes"]] == ref["fixed_point_iterations"]
    assert all(m["converged"] is True for m in obj["modes"])


def test_modes_table(capsys):
    code, out, _ = run(capsys, "modes", "--case", "1")
    assert code == 0
    assert "case 1 (f_k = 0, f_c = 0)" in out
    assert out.splitlines()[2].split()[:3] == ["1", "2.9602", "0.0207"]


def test_simulate_writes_uff_that_reads_back(capsys, tmp_path):
    f = tmp_path / "d.uff"
    code, out, _ = run(
        capsys, "simulate", "--case", "7", "--grid", "updating", "--noise", "--seed", "5", "--out", str(f), "--json"
    )
    assert code == 0
    summary = json.loads(out)
    data = read_uff(f)
    assert data.H.shape == (28, 56) and summary["n_frf"] == 28
    assert data.noise_g == pytest.approx(summary["noise_g"])
    # same seed, same data
    f2 = tmp_path / "e.uff"
    run(capsys, "simulate", "--case", "7", "--grid", "updating", "--noise", "--seed", "5", "--out", str(f2))
    assert np.array_equal(read_uff(f2).H, data.H)


def test_model_option_replaces_the_default(capsys, tmp_path):
    from bayespelvis.model.spec import default_model_path

    text = default_model_path().read_text().replace("grounding_factor = 1.01", "grounding_factor = 1.05")
    f = tmp_path / "stiffer.toml"
    f.write_text(text)
    _, out_default, _ = run(capsys, "modes", "--case", "1", "--json")
    code, out_model, _ = run(capsys, "modes", "--case", "1", "--json", "--model", str(f))
    assert code == 0
    f_default = json.loads(out_default)["modes"][0]["frequency_hz"]
    f_model = json.loads(out_model)["modes"][0]["frequency_hz"]
    assert f_model > f_default * 1.01


BAD = [
    (["modes", "--case", "9"], r"argument --case: case '9' is not one of Table 2's cases 1-7"),
    (["modes", "--case", "x"], r"argument --case: case 'x' is not one of Table 2's cases 1-7"),
    (["modes", "--tol", "-1"], r"--tol -1: must lie in \(0, 0\.01\]"),
    (["modes", "--model", "/no/model.toml"], r"model file '/no/model\.toml' does not exist"),
    (["simulate", "--out", "x.uff", "--grid", "fine"], r"argument --grid: invalid choice: 'fine'"),
    (["simulate", "--noise", "--out", "x.uff"], r"--noise needs --seed N"),
    (["simulate", "--noise", "--seed", "-3", "--out", "x.uff"], r"--seed -3: must be >= 0"),
    (["simulate", "--out", "/no/such/dir/x.uff"], r"--out '/no/such/dir/x\.uff': folder '/no/such/dir' does not exist"),
    (["simulate"], r"the following arguments are required: --out"),
    (["frobnicate"], r"argument command: invalid choice: 'frobnicate'"),
]


@pytest.mark.parametrize(("argv", "message"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_arguments_exit_2_with_one_line(capsys, argv, message):
    try:
        code = main(argv)  # errors found while running return 2 ...
    except SystemExit as exc:  # ... argparse's own exit with 2
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    import re

    assert re.search(message, err), err


def test_bad_model_file_exits_2(capsys, tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text("[model]\nf_max_hz = -1\n")
    code, _, err = run(capsys, "modes", "--model", str(f))
    assert code == 2
    assert err.strip() == "bayespelvis modes: error: broken.toml: model.f_max_hz: must be positive, got -1"


@pytest.mark.parametrize("delay_s", [0.05, 0.4], ids=["while-it-loads", "later"])
def test_ctrl_c_at_any_time_gives_one_line_and_130(delay_s):
    """The console script takes Ctrl-C as the interrupt of a command even while its modules load (about a second
    after ``bayespelvis.cli`` is in)."""
    import signal
    import subprocess
    import sys
    import time

    # the child says when the console script's own module is in (the interpreter's start, before it, is Python's
    # own, ~30 ms), so that the signal lands in the command's imports or after them, however loaded the machine
    script = (
        "import sys; from bayespelvis.cli import entry; print('ready', flush=True); "
        "sys.argv[1:] = ['modes', '--case', '1']; sys.exit(entry())"
    )
    # a shell's background job (no job control) starts with SIGINT ignored, which Python then keeps: the child
    # gets SIGINT's default disposition, as under a terminal
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert proc.stdout is not None and proc.stdout.readline() == b"ready\n"
    time.sleep(delay_s)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=60)[1].decode()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1 and err.strip().endswith("interrupted")
