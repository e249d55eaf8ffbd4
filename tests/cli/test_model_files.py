"""Model files with added physics go through every command with no code of their own.

Each example file is simulated on a specimen (the truth is not the nominal), updated from the file alone,
sampled and reported through the command line, exactly as a user would.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.cli.main import main
from bayespelvis.io.uff import read_uff
from bayespelvis.model.assembly import build_model
from bayespelvis.model.spec import load_model

ROOT = Path(__file__).parents[2]
SENSORS = ROOT / "models" / "pelvis-sensors.toml"
DELAY = ROOT / "models" / "pelvis-delay.toml"
NOISE_FREE_RTOL = 1e-6  # a noise-free specimen is recovered to the optimiser's tolerance


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def combined(tmp_path_factory) -> Path:
    """The pelvis with an accelerometer mass at every point and a delay on every channel."""
    d = tmp_path_factory.mktemp("models")
    f = d / "pelvis-sensors-delay.toml"
    f.write_text(
        f'[model]\nextends = "{SENSORS}"\nname = "sensors-and-delay"\nf_max_hz = 550.0\n'
        '[parameters.tau]\nvalue = 0.0\nunit = "s"\nprior = {distribution = "uniform", lower = 0.0, upper = 0.001}\n'
        '[[output_laws]]\nlaw = "time_delay"\nparameter = "tau"\n'
    )
    return f


@pytest.mark.parametrize(("path", "added", "value"), [(SENSORS, "m_sensor", 0.004), (DELAY, "tau", 2.5e-4)])
def test_example_file_is_simulated_and_updated_to_the_truth(tmp_path, capsys, path, added, value):
    uff = tmp_path / "rec.uff"
    code, out, err = run(
        capsys, "simulate", "--model", path, "--case", "7", "--grid", "updating", "--specimen", "3",
        "--set", f"{added}={value}", "--record-truth", "--out", uff, "--json",
    )  # fmt: skip
    assert code == 0, err
    truth = json.loads(Path(f"{uff}.truth.json").read_text())["truth"]
    assert "truth" not in read_uff(uff).meta  # the recording itself does not carry its truth
    assert truth[added] == value and truth["k_il_L"] != 120000.0  # a specimen, not the book value
    code, out, err = run(capsys, "update", uff, "--model", path, "--json", "--lines", "all")
    assert code == 0, err
    fit = json.loads(out)
    assert fit["version"] == "B" and added in fit["parameters"]
    for name, v in truth.items():
        assert_allclose(fit["parameters"][name], v, rtol=NOISE_FREE_RTOL, atol=1e-12, err_msg=name)


def _sample(capsys, model_file: Path, out_h5: Path, steps: int) -> dict:
    code, out, err = run(
        capsys, "sample", "--model", model_file, "--case", "7", "--specimen", "5",
        "--set", "m_sensor=0.006,tau=3e-4", "--walkers", "48", "--max-steps", steps, "--chunk", min(500, steps),
        "--modal-draws", "20", "--seed", "4", "--out", out_h5, "--json",
    )  # fmt: skip
    assert code == 0, err
    return dict(json.loads(out))


def _truth(model) -> np.ndarray:
    from tests.conftest import specimen  # the same truth the command drew

    truth = specimen(model, 7, seed=5)
    truth[model.parameters.index("m_sensor")] = 0.006
    truth[model.parameters.index("tau")] = 3e-4
    return truth


def test_file_with_a_term_and_an_output_law_is_sampled_and_reported(tmp_path, capsys, combined):
    model = build_model(load_model(combined))
    assert model.parameters.names[-2:] == ("m_sensor", "tau")
    out_h5 = tmp_path / "run.h5"
    summary = _sample(capsys, combined, out_h5, 200)  # a short run: the pipeline, not the posterior
    assert set(summary["parameters"]) == set(model.parameters.names)
    truth = _truth(model)
    means = np.array([summary["parameters"][n]["mean"] for n in model.parameters.names])
    # started from the updating optimum of the data: the added physics is found within a few % already
    assert_allclose(means[-2:], truth[-2:], rtol=0.05)
    code, _, err = run(capsys, "report", out_h5.with_suffix(".nc"), "--out", tmp_path / "report")
    assert code == 0, err
    page = (tmp_path / "report" / "index.html").read_text()
    assert "m_sensor" in page and "tau" in page


@pytest.mark.slow
def test_file_with_a_term_and_an_output_law_posterior_covers_the_truth(tmp_path, capsys, combined):
    model = build_model(load_model(combined))
    summary = _sample(capsys, combined, tmp_path / "run.h5", 6000)
    params = summary["parameters"]
    truth = _truth(model)
    outside = [
        n for i, n in enumerate(model.parameters.names) if not params[n]["q0.0015"] <= truth[i] <= params[n]["q0.9985"]
    ]
    assert summary["converged"]
    assert len(outside) <= 1, outside  # 99.7 % intervals: P(2 or more of 22 outside) ~ 0.2 %


def test_model_file_errors_are_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[model]\nextends = "pelvis.toml"\nf_max_hz = 550.0\n[parameters.g]\nvalue = 1.0\nunit = "1"\n'
        '[[output_laws]]\nlaw = "channel_gain"\nparameter = "g"\nchannels = ["sacrum.p4.z"]\n'
    )
    code, _, err = run(capsys, "modes", "--model", bad)
    assert code == 2
    assert err.count("\n") == 1 and "output_laws[0].channels[0]: no output is labelled 'sacrum.p4.z'" in err
    code, _, err = run(capsys, "update", "--case", "7", "--version", "C", "--noise-free")
    assert code == 2 and "version 'C' is not in the model file" in err
    code, _, err = run(capsys, "update", "--case", "7", "--fix", "k_zz=1", "--noise-free")
    assert code == 2 and "--fix: 'k_zz' is not a parameter of the model" in err


def test_sensor_masses_of_4_g_are_found_from_the_recording(tmp_path):
    """models/pelvis-sensors.toml on a noisy recording of a specimen with 4 g sensors (1 Hz lines of it)."""
    from bayespelvis.frf.data import simulate
    from bayespelvis.frf.grids import FrequencyGrid
    from bayespelvis.update.search import global_search
    from tests.conftest import specimen

    model = build_model(load_model(SENSORS))
    truth = specimen(model, 7, seed=13)
    truth[model.parameters.index("m_sensor")] = 0.004
    lines = FrequencyGrid.from_array(np.arange(0.0, 551.0), "1 Hz")  # 551 lines of the 0.05 Hz recording
    data = simulate(model, truth, lines, noise=True, rng=np.random.default_rng(8))
    fit = global_search(model, data, "B", n_starts=4, rng=np.random.default_rng(0))
    err = fit.theta / np.where(truth == 0, 1.0, truth) - 1
    i = model.parameters.index("m_sensor")
    print(f"m_sensor {fit.theta[i] * 1e3:.4f} g (error {100 * err[i]:+.3f} %); worst of the 20: "
          f"{100 * np.abs(np.delete(err, i)).max():.3f} %")  # fmt: skip
    assert abs(err[i]) < 0.02
    assert np.abs(np.delete(err, i)).max() < 0.01
