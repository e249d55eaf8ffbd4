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
    from bayespelvis.model.specimens import draw_specimen

    model = build_model(load_model(BEAM))
    theta = draw_specimen(model, np.random.default_rng(3), 0.05)  # a specimen away from the file's values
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
def test_update_reports_the_fit_of_a_beam_with_its_exact_poles(beam_file, tmp_path, capsys):
    from bayespelvis.modal.exact import exact_poles

    out = tmp_path / "fit.json"
    code = main(["update", str(beam_file), "--model", BEAM, "--starts", "1", "--json", "--out", str(out)])
    captured = capsys.readouterr()
    assert code in (0, 1), captured.err  # 1: the search did not succeed (55 lines a beam's peaks fall between)
    assert "fixed point unavailable (expected 82 underdamped" in captured.err
    record = json.loads(captured.out)
    assert set(record["parameters"]) == {"EI", "rho_A", "eta", "k_suspension"}
    model = build_model(load_model(BEAM))
    theta = model.parameters.nominal.copy()
    for name, value in record["parameters"].items():
        theta[model.parameters.index(name)] = value["value"] if isinstance(value, dict) else value
    exact = exact_poles(model, theta)
    assert [m["method"] for m in record["modes"]] == ["exact poles"] * exact.n_modes
    assert np.allclose([m["frequency_hz"] for m in record["modes"]], exact.frequency_hz, rtol=1e-9)
    assert json.loads(out.read_text())["modes"] == record["modes"]


@pytest.mark.filterwarnings("always::UserWarning")  # ArviZ's about the ESS of a 20-step run
def test_sample_writes_the_run_of_a_beam_with_its_modal_posterior_from_the_exact_poles(beam_file, tmp_path, capsys):
    from bayespelvis.bayes.runs import load_run
    from bayespelvis.modal.exact import exact_poles

    out = tmp_path / "run.h5"
    argv = ["sample", str(beam_file), "--model", BEAM, "--max-steps", "20", "--walkers", "8", "--modal-draws", "16"]
    # the plumbing, not the fit: 250 of the 1000 lines, started from a one-start updating fit (16 starts take ~25 s)
    fit = tmp_path / "fit.json"
    assert main(["update", str(beam_file), "--model", BEAM, "--starts", "1", "--out", str(fit)]) in (
        0,
        1,
    )  # 1: no success
    argv += ["--stride", "4", "--start", str(fit), "--out", str(out)]
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "modal posterior left out" not in captured.err
    run = load_run(tmp_path / "run.nc")
    assert run.modal is not None and run.modal.method == "exact poles"
    model = build_model(load_model(BEAM))
    draw = run.modal.theta[0]
    exact = exact_poles(model, draw)
    assert np.allclose(run.modal.frequency_hz[0], exact.frequency_hz, rtol=1e-10)  # the draw's own poles
    assert np.allclose(run.modal.damping_ratio[0], exact.damping_ratio, rtol=1e-8)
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


@pytest.mark.filterwarnings("always::UserWarning")  # the command's one-line warning
def test_modes_of_a_beam_takes_its_own_values_and_the_exact_poles(capsys):
    """No --case for a model without f_k, f_c (its own values), and the exact poles where the fixed point fails."""
    code = main(["modes", "--model", BEAM, "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "fixed point unavailable" in captured.err
    record = json.loads(captured.out)
    model = build_model(load_model(BEAM))
    from bayespelvis.modal.exact import exact_poles

    exact = exact_poles(model, model.parameters.nominal)
    assert record["case"] is None and len(record["modes"]) == exact.n_modes
    assert np.allclose([m["frequency_hz"] for m in record["modes"]], exact.frequency_hz)
    assert main(["modes", "--model", BEAM, "--case", "3"]) == 2
    assert "--case 3 sets ['f_c', 'f_k']" in capsys.readouterr().err
