"""``bayespelvis diagnose``: the JSON object of issue 10, the report files, and one-line errors (exit 2) on bad input.

The statistics (detection rates, named candidates, intervals) are tested in tests/diagnose/; here one small run
(120 lines of a recording with 2 g sensor masses the default model leaves out, 300 bootstrap draws, no
identification) checks the command's contract.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.cli.diagnose import TIME_BUDGET_S, check_recording
from bayespelvis.cli.main import main
from bayespelvis.errors import DataError
from bayespelvis.frf.data import FRFData, simulate
from bayespelvis.frf.grids import FrequencyGrid
from bayespelvis.io.uff import write_uff
from bayespelvis.model.assembly import build_model
from bayespelvis.model.cases import get_case
from bayespelvis.model.spec import load_model
from bayespelvis.model.specimens import DEFAULT_SPREAD, draw_specimen
from bayespelvis.workflows import diagnose_report
from bayespelvis.workflows.diagnose_report import write_diagnosis_report
from tests.identify.conftest import modal_system

ROOT = Path(__file__).resolve().parents[2]
SENSORS = ROOT / "models" / "pelvis-sensors.toml"
PELVIS = ROOT / "models" / "pelvis.toml"
REAL_BEAM = Path("/work/shared/realdata/pyuff-meas-point")
FAST = ("--max-lines", "120", "--bootstrap", "300", "--no-identify")
FAMILIES = {
    "sensor_mass",
    "support_stiffness",
    "stiffness_frequency_law",
    "structural_damping",
    "time_delay",
    "attached_resonator",
    "channel_gain",
}


def run(capsys, *argv):
    """Exit status, stdout and stderr of the command (argparse's own errors exit by SystemExit)."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def recording() -> FRFData:
    """120 lines (0-550 Hz) of a case-7 specimen carrying 2 g at each measurement point, Eq. 8 noise."""
    model = build_model(load_model(SENSORS))
    theta = get_case(7).theta(model, draw_specimen(model, np.random.default_rng(3), DEFAULT_SPREAD))
    theta[model.parameters.index("m_sensor")] = 0.002
    grid = FrequencyGrid("test-120", np.linspace(0.0, 550.0, 120))
    return simulate(model, theta, grid, noise=True, rng=np.random.default_rng(1))


@pytest.fixture(scope="module")
def uff(recording, tmp_path_factory) -> Path:
    return write_uff(tmp_path_factory.mktemp("rec") / "rec.uff", recording)


@pytest.fixture(scope="module")
def mobility_uff(recording, tmp_path_factory) -> Path:
    """The same recording as mobility (m/s/N): the command must convert it, not refuse it."""
    return write_uff(tmp_path_factory.mktemp("mob") / "mobility.uff", recording.as_kind("mobility"))


@pytest.fixture(scope="module")
def diagnosed(mobility_uff, tmp_path_factory):
    """One run of the command on the mobility file: --json on stdout, the report in a folder."""
    out = tmp_path_factory.mktemp("diag") / "report"
    stdout, stderr = io.StringIO(), io.StringIO()  # a module fixture cannot take capsys
    seen = []

    def keep(result, folder):  # the report writer, keeping the Diagnosis the command passed it
        seen.append(result)
        return write_diagnosis_report(result, folder)

    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        mp.setattr(diagnose_report, "write_diagnosis_report", keep)
        code = main(["diagnose", str(mobility_uff), *FAST, "--json", "--progress", "--out", str(out)])
    return code, stdout.getvalue(), stderr.getvalue(), out, seen[0] if seen else None


def test_diagnose_json_has_the_keys_and_types_of_the_issue(diagnosed, recording):
    code, out, err, _, _ = diagnosed
    assert code == 0, err
    obj = json.loads(out)  # stdout is exactly one JSON object: the progress went to stderr
    assert out.count("\n") == 1 and "bayespelvis diagnose:" in err
    m = obj["mismatch"]
    assert isinstance(m["detected"], bool) and 0.0 < m["p_value"] <= 1.0
    labels = {c.label for c in build_model(load_model(PELVIS)).outputs}
    assert isinstance(m["channels"], list) and set(m["channels"]) <= labels
    assert all(len(b) == 2 and 0.0 <= b[0] < b[1] <= 551.0 for b in m["bands_hz"])
    assert obj["missing_physics"] in FAMILIES | {"none", "unexplained"}
    assert {c["name"] for c in obj["candidates"]} <= FAMILIES and obj["candidates"]
    for c in obj["candidates"]:
        assert {"name", "log_bayes_factor", "score_p_value", "parameters"} <= set(c)
        assert 0.0 < c["score_p_value"] <= 1.0
        assert c["log_bayes_factor"] is None or isinstance(c["log_bayes_factor"], float)
        for v in c["parameters"].values():
            keys = {"mean", "sd", "at_prior_bound", "map", "laplace_sd", "interval_99_7", "interval_method"}
            assert set(v) == keys and v["sd"] >= 0.0 and v["interval_method"] in ("laplace", "profile")
            lo, hi = v["interval_99_7"]
            assert lo <= v["map"] <= hi and lo <= v["mean"] <= hi
    imp = obj["improvement"]
    assert imp["chi2_per_dof_before"] > 0.0 and imp["chi2_per_dof_after"] > 0.0
    assert imp["chi2_per_dof_after"] <= imp["chi2_per_dof_before"] * (1 + 1e-9)
    assert_allclose(obj["noise_g"], recording.noise_g, rtol=1e-12)  # the file's g (UFF ID line), unchanged
    tb = obj["time_budget"]  # the CLI's default, not reached
    assert tb["seconds"] == TIME_BUDGET_S == 480.0 and not tb["reached"] and tb["skipped"] == []
    assert 0 < tb["elapsed_s"] < TIME_BUDGET_S
    assert obj["noise_g_source"] == "file"
    assert isinstance(obj["baseline_at_prior_bound"], list) and set(obj["baseline_at_prior_bound"]) <= set(
        build_model(load_model(PELVIS)).parameters.names
    )
    assert obj["lines"] == 119  # 120 lines, the 0 Hz line dropped by the conversion from mobility


def test_diagnose_report_files_exist_and_name_the_verdict(diagnosed):
    code, out, _, folder, _ = diagnosed
    assert code == 0
    verdict = json.loads(out)["missing_physics"]
    assert json.loads((folder / "diagnosis.json").read_text())["missing_physics"] == verdict
    page = (folder / "index.html").read_text()
    assert f"Missing physics: <b>{verdict}</b>" in page
    for name in ("residual_map.png", "candidates.png"):
        assert (folder / name).stat().st_size > 10_000 and f"src='{name}'" in page
    assert "false-alarm rate 0.01" in page and "g = " in page and "lines" in page
    assert not list(folder.glob(".*.part"))  # atomic writes leave no temporary file
    if verdict in ("none", "unexplained"):  # nothing added: one map, the baseline's
        assert _png_width(folder / "residual_map.png") < 1400


def test_the_text_summary_states_the_verdict_the_fit_and_the_parameters_held_by_their_prior(diagnosed, capsys):
    from bayespelvis.cli.diagnose import _print_summary

    record = json.loads(diagnosed[1])
    capsys.readouterr()
    _print_summary(record, None)
    text = capsys.readouterr().out
    assert f"missing physics: {record['missing_physics']}" in text and "chi2/dof" in text
    assert "bound of the prior" not in text or record["baseline_at_prior_bound"]
    held = [*record["baseline_at_prior_bound"], build_model(load_model(PELVIS)).parameters.names[0]]  # one more
    _print_summary({**record, "baseline_at_prior_bound": held}, None)
    assert f"the baseline fit sits on a bound of the prior of: {', '.join(held)}" in capsys.readouterr().out


def _png_width(path: Path) -> int:
    return int.from_bytes(path.read_bytes()[16:20], "big")


def test_report_shows_the_maps_before_and_after_when_the_fit_changed(diagnosed, tmp_path):
    result = diagnosed[4]
    before = result.rounds[0].map
    after = replace(before, z=0.0 * before.z, significant=np.zeros_like(before.significant))
    page = write_diagnosis_report(replace(result, final_map=after), tmp_path).read_text()
    assert "residual_map.png" in page and _png_width(tmp_path / "residual_map.png") > 1500  # two maps side by side
    assert "Before: the baseline fit; after: the final fit" in page
    assert "Missing physics: <b>" in page and "chi^2 per degree of freedom" in page


def test_mobility_and_accelerance_are_converted_to_the_receptance(recording):
    model = build_model(load_model(PELVIS))
    for kind in ("mobility", "accelerance"):
        back = check_recording(model, recording.as_kind(kind), "rec")
        assert back.kind == "receptance" and back.frequency_hz[0] > 0.0
        assert_allclose(back.H, recording.H[:, 1:], rtol=1e-12)
        assert back.noise_g == recording.noise_g


def _other_model(tmp_path: Path) -> Path:
    """The pelvis with two sacrum points instead of three: outputs sacrum.p1-p2 only (25 channels)."""
    text = PELVIS.read_text()
    old = "sacrum = [[0.0, -0.13, 0.085], [0.0, -0.125, 0.02], [0.03, -0.12, 0.06]]"
    assert old in text
    f = tmp_path / "pelvis-two-sacrum-points.toml"
    f.write_text(text.replace(old, "sacrum = [[0.0, -0.13, 0.085], [0.0, -0.125, 0.02]]"))
    return f


def _missing_channels(rec: FRFData, tmp_path: Path) -> list[str]:
    keep = [i for i, lab in enumerate(rec.labels) if not lab.startswith("sacrum.p3")]
    return [str(write_uff(tmp_path / "missing.uff", rec.select(keep)))]


def _other_nodes(rec: FRFData, tmp_path: Path) -> list[str]:
    return [str(write_uff(tmp_path / "nodes.uff", replace(rec, response_nodes=rec.response_nodes + 100)))]


def _synthetic_beam(rec: FRFData, tmp_path: Path) -> list[str]:
    data, _, _ = modal_system(np.linspace(0.0, 500.0, 501), [40.0, 95.0, 180.0], [0.01, 0.02, 0.01], n_out=4)
    return [str(write_uff(tmp_path / "beam.uff", data))]


def _real_beam(rec: FRFData, tmp_path: Path) -> list[str]:
    """pyuff's roving-hammer FRFs of a free-free beam (accelerance, 0-1000 Hz), written as UFF 58."""
    if not REAL_BEAM.is_dir():
        pytest.skip("the real beam FRFs (/work/shared/realdata) are not on this machine")
    h = np.array([np.genfromtxt(REAL_BEAM / f"meas_point_{k}.txt", dtype=complex) for k in (1, 2, 3)])
    data = FRFData(
        np.arange(1001.0), h, kind="accelerance", labels=("beam.1.x", "beam.2.x", "beam.3.x"),
        response_nodes=np.array([1, 2, 3]), response_dirs=np.array([1, 1, 1]), reference_node=1, reference_dir=1,
    )  # fmt: skip
    return [str(write_uff(tmp_path / "real-beam.uff", data))]


def _other_labels_model(rec: FRFData, tmp_path: Path) -> list[str]:
    return [str(write_uff(tmp_path / "rec.uff", rec)), "--model", str(_other_model(tmp_path))]


def _too_short(rec: FRFData, tmp_path: Path) -> list[str]:
    return [str(write_uff(tmp_path / "short.uff", rec.band(0.0, 40.0)))]


def _plain(rec: FRFData, tmp_path: Path) -> list[str]:
    return [str(write_uff(tmp_path / "rec.uff", rec))]


BAD_INPUT = [
    (_missing_channels, (), r"holds 25 FRFs, model 'pelvis-reference' has 28 outputs; missing: sacrum\.p3\.x"),
    (_other_labels_model, (), r"3 of its 28 FRFs are not outputs of model .*sacrum\.p3\.x.*does not match"),
    (_other_nodes, (), r"FRF 'ilium_L\.p1\.x' is at node 101, model .* has it at node 1 .*another structure"),
    (_synthetic_beam, (), r"none of its 4 FRFs \(frf1, frf2.*\) is an output of model .*another structure"),
    (_real_beam, (), r"none of its 3 FRFs \(beam\.1\.x.*another structure"),
    (_too_short, (), r"short\.uff: 9 usable lines, a diagnosis needs at least 20"),
    (_plain, ("--max-lines", "5"), r"--max-lines 5: must lie in \[20, 20000\]"),
    (_plain, ("--max-lines", "1000000000"), r"--max-lines 1000000000: must lie in"),
    (_plain, ("--max-lines", "-3"), r"--max-lines -3: must lie in"),
    (_plain, ("--max-lines", "many"), r"argument --max-lines: invalid int value: 'many'"),
    (_plain, ("--bootstrap", "50"), r"--bootstrap 50: must lie in \[200, 100000\]"),
    (_plain, ("--seed", "-1"), r"--seed -1: must be >= 0"),
    (_plain, ("--time-budget", "-1"), r"--time-budget -1\.0: must be >= 0 seconds"),
    (_plain, ("--time-budget", "nan"), r"--time-budget nan: must be >= 0 seconds"),
    (_plain, ("--time-budget", "soon"), r"argument --time-budget: invalid float value: 'soon'"),
    (_plain, ("--out", "/nonexistent-folder/report"), r"--out '/nonexistent-folder/report': folder .* does not exist"),
]


@pytest.mark.parametrize(
    ("make", "extra", "message"), BAD_INPUT, ids=[f"{m.__name__}{''.join(e)}" for m, e, _ in BAD_INPUT]
)
def test_bad_input_is_a_one_line_error_with_exit_2(capsys, tmp_path, recording, make, extra, message):
    code, out, err = run(capsys, "diagnose", *make(recording, tmp_path), *extra, "--json")
    lines = err.strip().splitlines()
    assert code == 2 and out == ""
    assert len(lines) == 1 and "Traceback" not in err, err
    assert re.search(message, lines[0]), lines[0]


def test_missing_file_and_a_time_response_file_exit_2(capsys, tmp_path):
    code, _, err = run(capsys, "diagnose", tmp_path / "absent.uff")
    assert code == 2 and "does not exist" in err and len(err.strip().splitlines()) == 1
    sample = REAL_BEAM / "Sample_UFF58_ascii.uff"
    if sample.is_file():
        code, _, err = run(capsys, "diagnose", sample)
        assert code == 2 and "not 4 (frequency response function)" in err


def test_check_recording_raises_data_error_for_a_foreign_recording(recording):
    model = build_model(load_model(PELVIS))
    data, _, _ = modal_system(np.linspace(1.0, 500.0, 100), [40.0], [0.01], n_out=2)
    with pytest.raises(DataError, match="another structure"):
        check_recording(model, data, "beam.uff")


def test_help_states_the_exit_statuses(capsys):
    code, out, _ = run(capsys, "diagnose", "--help")
    assert code == 0
    assert "exit status: 0 when the diagnosis ran" in out and "2 for a bad argument" in out
    assert "--max-lines N" in out and "mobility" in out


@pytest.mark.parametrize(
    ("entry", "text"),
    [
        ({"interval_method": "laplace", "map": 0.004, "laplace_sd": 1e-4}, "0.004 +- 0.0001"),
        ({"interval_method": "laplace", "map": 0.004, "laplace_sd": None}, "0.004 +- n/a"),  # a NaN SD: null
        (
            {"interval_method": "profile", "map": 130.6, "laplace_sd": 2.25, "interval_99_7": [53.84, 138.4]},
            "130.6 (MAP), 99.7 % profile interval 53.84 to 138.4",
        ),
    ],
)
def test_the_summary_line_of_an_added_parameter(entry, text):
    """The text summary gives the MAP with its Laplace SD or its profile interval, and survives a null SD."""
    from bayespelvis.cli.diagnose import _parameter_text

    assert _parameter_text(entry) == text
