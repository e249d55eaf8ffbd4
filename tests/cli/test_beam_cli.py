"""The shipped beam model through the command line: ``update`` and ``sample`` on a beam recording.

The fixed-point solver of Eqs. 9-15 has no solution for a beam with structural damping (its high
finite-element modes are overdamped at the low modes' frequencies): the commands must still report
the fit and write the run, with a warning that the modes are left out, not fail after the work.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from bayespelvis.cli.main import main
from bayespelvis.frf.data import simulate
from bayespelvis.frf.grids import FrequencyGrid
from bayespelvis.io.uff import write_uff
from bayespelvis.modal.fixed_point import fixed_point_modes
from bayespelvis.model.assembly import build_model
from bayespelvis.model.spec import load_model

BEAM = "beam-freefree.toml"


@pytest.fixture(scope="module")
def beam_file(tmp_path_factory):
    model = build_model(load_model(BEAM))
    theta = model.parameters.nominal
    grid = FrequencyGrid("beam-1hz", np.arange(1.0, 1001.0))
    g = 1e-4 * float(np.abs(simulate(model, theta, grid).H).max())
    data = simulate(model, theta, grid, noise=True, rng=np.random.default_rng(1), noise_g=g)
    return write_uff(tmp_path_factory.mktemp("beam") / "beam.uff", data)


def test_the_fixed_point_has_no_solution_for_the_shipped_beam():
    """The premise of the tests below (if the solver learns the beam, they test less, not wrongly)."""
    from bayespelvis.errors import ModelError

    model = build_model(load_model(BEAM))
    with pytest.raises(ModelError, match="underdamped modes"):
        fixed_point_modes(model, model.parameters.nominal)


@pytest.mark.filterwarnings("always::UserWarning")  # shown by the command as one line on stderr
def test_update_reports_the_fit_of_a_beam_without_its_modes(beam_file, tmp_path, capsys):
    out = tmp_path / "fit.json"
    code = main(["update", str(beam_file), "--model", BEAM, "--starts", "1", "--json", "--out", str(out)])
    captured = capsys.readouterr()
    assert code in (0, 1), captured.err  # 1: the search did not succeed (55 lines a beam's peaks fall between)
    assert "update: warning: modes of the updated model left out: expected 82 underdamped" in captured.err
    record = json.loads(captured.out)
    assert record["modes"] == [] and set(record["parameters"]) == {"EI", "rho_A", "eta", "k_suspension"}
    assert json.loads(out.read_text())["modes"] == []


@pytest.mark.filterwarnings("always::UserWarning")  # ours, and ArviZ's about the ESS of a 20-step run
def test_sample_writes_the_run_of_a_beam_without_its_modal_posterior(beam_file, tmp_path, capsys):
    from bayespelvis.bayes.runs import load_run

    out = tmp_path / "run.h5"
    argv = ["sample", str(beam_file), "--model", BEAM, "--max-steps", "20", "--walkers", "8", "--out", str(out)]
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "sample: warning: modal posterior left out: the fixed-point solver fails on model 'beam-freefree'" in (
        captured.err
    )
    run = load_run(tmp_path / "run.nc")
    assert run.modal is None and "underdamped" in str(run.attrs["modal_posterior_skipped"])
    # the report of that run: its default output is the beam's first (the pelvis's 'drive' is not one of its)
    code = main(["report", str(tmp_path / "run.nc"), "--out", str(tmp_path / "report")])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert (tmp_path / "report" / "fine_grid.png").stat().st_size > 0
    from bayespelvis.bayes.fine_grid import fine_grid_bands

    bands = fine_grid_bands(build_model(load_model(BEAM)), run, ["p2.z"], n_draws=2)
    # the fine grid reaches the model's 1000 Hz (modes 5 and 6 of the beam lie above the pelvis's 550 Hz)
    assert bands.frequency_hz[-1] == 1000.0 and np.allclose(np.diff(bands.frequency_hz), 0.05)


def test_diagnose_refuses_a_model_band_with_too_few_lines(beam_file):
    """Review finding: the band of [model] lines was applied after diagnose's line count (it ran on 11 lines)."""
    from bayespelvis.cli.diagnose import check_recording
    from bayespelvis.errors import DataError
    from bayespelvis.io.uff import read_uff
    from bayespelvis.model.spec import parse_model

    raw = load_model(BEAM).raw
    raw["model"]["lines"] = {"band": [990.0, 1000.0]}
    model = build_model(parse_model(raw))
    with pytest.raises(DataError, match=r"11 of its lines lie in the model file's band 990-1000 Hz \(\[model\] lines"):
        check_recording(model, read_uff(beam_file), "beam.uff")
