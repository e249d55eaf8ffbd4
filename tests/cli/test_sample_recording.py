"""A user's own recording: checked against the model before any work, its lines chosen and stated, a run kept small.

The recording is the 0.05 Hz modal grid (28 x 11001 lines) of a case-7 specimen with Eq. 8 noise, as
``simulate --specimen 3 --case 7 --noise --record-truth`` writes it; variants of it are written as a user might
bring them (accelerance, other labels, fewer channels, shuffled channels, another line spacing).
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.cli.main import main
from bayespelvis.cli.recording import GRID_RULE, MIN_LINES, check_recording, choose_lines
from bayespelvis.errors import DataError, ModelError, ParameterError
from bayespelvis.frf.data import simulate
from bayespelvis.frf.grids import UPDATING_GRID, FrequencyGrid
from bayespelvis.io.uff import read_uff, write_uff
from bayespelvis.model.spec import LineRule
from tests.conftest import specimen

ROOT = Path(__file__).resolve().parents[2]

ERROR = re.compile(r"^bayespelvis [a-z]+: error: \S.*$")


@pytest.fixture(scope="module")
def recording(model):
    theta = specimen(model, 7, seed=3)
    return simulate(model, theta, "modal", noise=True, rng=np.random.default_rng(1), meta={"case": 7, "seed": 1})


@pytest.fixture(scope="module")
def files(tmp_path_factory, recording, model):
    from dataclasses import replace

    d = tmp_path_factory.mktemp("recording")
    out = {"dir": d, "receptance": write_uff(d / "rec.uff", recording)}
    out["accelerance"] = write_uff(d / "acc.uff", recording.as_kind("accelerance"))
    relabel = tuple(f"beam.n{i}" for i in range(recording.n_out))
    out["foreign"] = write_uff(d / "foreign.uff", replace(recording, labels=relabel))
    out["27"] = write_uff(d / "27.uff", recording.select(np.arange(27)))
    coarse = FrequencyGrid.from_array(np.arange(0.15, 550, 0.3))
    out["coarse"] = write_uff(d / "coarse.uff", simulate_on(recording, coarse))
    # a start at the model file's nominal values (the tests of the sample's start search are in tests/bayes)
    params = dict(zip(model.parameters.names, model.parameters.nominal.tolist(), strict=True))
    (d / "start.json").write_text(json.dumps({"parameters": params}))
    out["start"] = d / "start.json"
    return out


def simulate_on(recording, grid):
    """The recording's FRFs interpolated onto another axis (a recording with other lines)."""
    from dataclasses import replace

    h = np.array([np.interp(grid.frequency_hz, recording.frequency_hz, row) for row in recording.H])
    return replace(recording, frequency_hz=grid.frequency_hz.copy(), H=h)


def cli(capsys, *argv):
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_the_default_lines_are_the_updating_grid_taken_from_the_recording(model, recording):
    rec = check_recording(model, recording, "rec.uff")
    choice = choose_lines(rec.data)
    assert_allclose(choice.data.frequency_hz, UPDATING_GRID.frequency_hz, atol=0)
    idx = np.round(UPDATING_GRID.frequency_hz / 0.05).astype(int)
    assert np.array_equal(choice.data.H, recording.H[:, idx])  # the recording's own values, not a re-simulation
    assert choice.data.noise_g == recording.noise_g and choice.missing_hz.size == 0 and not rec.notes
    assert choice.describe() == f"56 of the recording's 11001 lines ({GRID_RULE})"


def test_band_and_stride_take_the_recordings_own_lines(model, recording):
    data = check_recording(model, recording, "r").data
    band = choose_lines(data, band=(250.0, 300.0))
    assert band.n_lines == 1001 and band.data.frequency_hz[[0, -1]].tolist() == [250.0, 300.0]
    every = choose_lines(data, stride=100)
    assert every.n_lines == 111 and every.rule == "every 100th of all lines"
    both = choose_lines(data, band=(100.0, 200.0), stride=20)
    assert_allclose(np.diff(both.data.frequency_hz), 1.0) and both.describe().startswith("101 of the recording's")


def test_a_band_rule_of_the_model_file_takes_every_kth_line_of_its_band(model, recording):
    """``[model] lines = {band, max_lines}``: the smallest stride that keeps at most max_lines of the band."""
    data = check_recording(model, recording, "r").data
    rule = LineRule(updating=False, band=(100.0, 300.0), max_lines=1000)  # 4001 lines in the band: every 5th
    choice = choose_lines(data, rule=rule)
    assert choice.n_lines == 801 and choice.data.frequency_hz[[0, -1]].tolist() == [100.0, 300.0]
    assert choice.rule == "every 5th of the model file's band 100-300 Hz ([model] lines)"
    whole = choose_lines(data, rule=LineRule(updating=False, band=(0.0, 550.0), max_lines=20000))
    assert whole.n_lines == 11001 and whole.rule == "the model file's band 0-550 Hz ([model] lines)"
    assert choose_lines(data, band=(250.0, 300.0), rule=rule).n_lines == 1001  # --band overrides the rule
    with pytest.raises(DataError, match=r"r: holds no line in the model file's band 600-700 Hz .*--band F_MIN"):
        choose_lines(data, source="r", rule=LineRule(updating=False, band=(600.0, 700.0)))
    with pytest.raises(DataError, match=r"every 2nd of the model file's band 100-100.5 Hz.*are 6 lines"):
        choose_lines(data, source="r", rule=LineRule(updating=False, band=(100.0, 100.5), max_lines=10))
    with pytest.raises(ModelError, match=r"model\.lines\.max_lines: expected an integer >= 10, got 0"):
        LineRule(updating=False, band=(20.0, 1000.0), max_lines=0)
    with pytest.raises(ModelError, match=r"model\.lines\.band: must be \[F_MIN, F_MAX\]"):
        LineRule(updating=False)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"band": (600.0, 700.0)}, DataError, r"--band 600 700 Hz holds no line of the recording \(11001 lines, 0-550"),
        ({"band": (100.0, 100.2)}, DataError, rf"are 5 lines where at least {MIN_LINES} are needed.*--stride K"),
        ({"stride": 2000}, DataError, r"every 2000th of all lines are 6 lines where at least 10"),
        ({"stride": 0}, ParameterError, r"--stride 0: must be >= 1"),
        ({"band": (300.0, 100.0)}, ParameterError, r"--band 300 100: must be two frequencies 0 <= F_MIN < F_MAX"),
        ({"band": (-5.0, 100.0)}, ParameterError, r"--band -5 100"),
    ],
)
def test_a_line_choice_that_holds_too_few_lines_is_refused(model, recording, kwargs, error, match):
    with pytest.raises(error, match=match):
        choose_lines(check_recording(model, recording, "r").data, source="r", **kwargs)


def test_an_accelerance_recording_loses_its_0_hz_line_and_says_so(model, recording):
    acc = recording.as_kind("accelerance")
    rec = check_recording(model, acc, "acc.uff")
    assert rec.kind == "accelerance" and rec.data.kind == "receptance" and rec.data.frequency_hz[0] == 0.05
    assert rec.notes == [
        "accelerance converted to receptance (divided by (j omega)^2; its 0 Hz line cannot be divided and was "
        "dropped); its g= taken as the noise amplitude of the receptances"
    ]
    assert_allclose(rec.data.H, recording.H[:, 1:], rtol=1e-12)
    note = "its 0 Hz line was dropped by the conversion of accelerance to receptance"
    choice = choose_lines(rec.data, note=note)
    assert choice.n_lines == 55 and choice.missing_hz.tolist() == [0.0]
    assert choice.describe().endswith(f"not in the recording: 0 Hz ({note})")


def test_channels_in_another_order_are_put_in_the_models(model, recording):
    order = np.r_[27, np.arange(27)]
    rec = check_recording(model, recording.select(order), "r")
    assert rec.data.labels == recording.labels and np.array_equal(rec.data.H, recording.H)
    assert rec.notes == ["FRFs put in the model's output order"]


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ("foreign", r"none of its 28 FRFs \(beam\.n0, .*\) is an output of model 'pelvis-reference'.* --model"),
        ("27", r"holds 27 FRFs, model 'pelvis-reference' has 28 outputs; missing: drive"),
        ("29", r"1 of its 29 FRFs are not outputs of model 'pelvis-reference': extra"),
        ("node", r"FRF 'ilium_L\.p1\.x' is at node 99, model 'pelvis-reference' has it at node 1"),
    ],
)
def test_a_recording_that_cannot_be_this_models_is_refused(model, recording, change, match):
    from dataclasses import replace

    if change == "foreign":
        data = replace(recording, labels=tuple(f"beam.n{i}" for i in range(28)))
    elif change == "27":
        data = recording.select(np.arange(27))
    elif change == "29":
        data = replace(
            recording,
            H=np.vstack([recording.H, recording.H[:1]]),
            labels=(*recording.labels, "extra"),
            response_nodes=np.r_[recording.response_nodes, 77],
            response_dirs=np.r_[recording.response_dirs, 1],
        )
    else:
        data = replace(recording, response_nodes=np.r_[99, recording.response_nodes[1:]])
    with pytest.raises(DataError, match=match):
        check_recording(model, data, "r.uff")


@pytest.mark.parametrize(
    ("which", "extra", "match"),
    [
        ("foreign", [], r"foreign\.uff: none of its 28 FRFs"),
        ("27", [], r"27\.uff: holds 27 FRFs, model 'pelvis-reference' has 28 outputs"),
        (
            "coarse",
            [],
            r"holds 0 of the updating grid.s 56 lines .*needs 51 .*1833 lines, 0\.15-549\.75 Hz every 0\.3 Hz.* --band",
        ),
        ("receptance", ["--band", "0", "0.3"], r"are 7 lines where at least 10 are needed"),
        ("receptance", ["--noise-model", "gaussian", "--stride", "0"], r"--stride 0: must be >= 1"),
        ("receptance", ["--case", "7"], r"give either a data file or --case N"),
    ],
)
def test_sample_refuses_a_recording_before_any_heavy_work(capsys, files, which, extra, match):
    """One line naming what is wrong, within seconds (the file is read, nothing fitted), no checkpoint written."""
    out = files["dir"] / f"refused_{which}.h5"
    t0 = time.perf_counter()
    code, _, err = cli(capsys, "sample", files[which], *extra, "--out", out)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and ERROR.match(lines[0]), err
    assert re.search(match, lines[0]), lines[0]
    assert time.perf_counter() - t0 < 20 and not out.exists()


@pytest.mark.filterwarnings("ignore:the fit's cost is:UserWarning")  # version A on case 7's data: said
def test_update_on_an_accelerance_file_uses_the_grid_lines_it_has(capsys, files):
    """Once 'the data have no line at 0.0 Hz ... (use --lines all)' after the conversion: now 55 lines, stated."""
    code, out, err = cli(capsys, "update", files["accelerance"], "--version", "A", "--starts", "0", "--json")
    assert code in (0, 1), err
    assert "accelerance converted to receptance" in err
    assert re.search(r"lines: 55 of the recording's 11000 lines .*not in the recording: 0 Hz \(its 0 Hz line", err)
    assert "as_kind" not in err and json.loads(out)["version"] == "A"


@pytest.mark.filterwarnings("ignore::UserWarning")  # a few-step run: ArviZ warns about its ESS
def test_sample_on_a_recording_states_its_lines_and_writes_a_small_run(capsys, files):
    from bayespelvis.bayes.runs import load_run

    out = files["dir"] / "run.h5"
    args = ["--walkers", "40", "--max-steps", "20", "--chunk", "10", "--modal-draws", "0", "--json"]
    args += ["--start", files["start"]]
    code, stdout, err = cli(capsys, "sample", files["accelerance"], "--version", "B", "--out", out, *args)
    assert code == 0, err
    assert re.search(r"^bayespelvis sample: lines: 55 of the recording's 11000 lines", err, re.M), err
    assert re.search(r"^bayespelvis sample: noise model: gaussian with the file's g = ", err, re.M), err
    summary = json.loads(stdout)
    assert summary["lines"]["n_lines"] == 55 and summary["lines"]["missing_hz"] == [0.0]
    run = load_run(out.with_suffix(".nc"))
    assert run.frequency_hz.size == 55 and run.log_likelihood is not None and run.log_likelihood.shape[-1] == 55
    assert run.meta["lines"]["rule"] == GRID_RULE and run.meta["kind"] == "accelerance"
    assert out.with_suffix(".nc").stat().st_size < 20 * 2**20
    # the same checkpoint on other lines of the recording: refused, never continued on other data
    code, _, err = cli(capsys, "sample", files["accelerance"], "--version", "B", "--out", out, "--stride", "50", *args)
    assert code == 2 and "holds a run on other data" in err, err


def test_read_back_recording_matches_the_simulated_one(files, recording):
    assert np.array_equal(read_uff(files["receptance"]).H, recording.H)


def test_a_recording_driven_elsewhere_is_refused(model, recording):
    """The file's reference (the force) is the model's drive: another node, or another axis there, is refused."""
    from dataclasses import replace

    other = replace(recording, reference_node=recording.response_nodes[0])
    with pytest.raises(DataError, match=rf"^r: its FRFs are driven at node {recording.response_nodes[0]}, model "):
        check_recording(model, other, "r")
    assert check_recording(model, replace(recording, reference_node=0), "r").data.n_out == 28  # no node given


def test_a_beam_recording_driven_along_another_axis_is_refused():
    from dataclasses import replace

    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.spec import load_model

    beam = build_model(load_model("beam-freefree.toml"))
    data = simulate(beam, beam.parameters.nominal, "modal")
    assert data.reference_dir == 3 and check_recording(beam, data, "b").data.n_out == 3
    with pytest.raises(DataError, match=r"driven along direction 1 in the file, model 'beam-freefree' drives along z"):
        check_recording(beam, replace(data, reference_dir=1), "b")


def test_a_drive_along_a_negative_axis_keeps_the_signs_of_its_own_recording(tmp_path):
    """simulate writes the drive's code (-3 for -z); the channels along their axes are not taken as reversed."""
    from bayespelvis.model.assembly import build_model
    from bayespelvis.model.spec import load_model

    text = (ROOT / "models" / "pelvis.toml").read_text()
    start = text.index("[geometry.drive]")
    line = text.index("direction", start)
    end = text.index("\n", line)
    f = tmp_path / "pneg.toml"
    f.write_text(text[:line] + "direction = [0.0, 0.0, -1.0]" + text[end:])
    model = build_model(load_model(f))
    data = read_uff(write_uff(tmp_path / "neg.uff", simulate(model, model.parameters.nominal, "updating")))
    assert data.reference_dir == -3
    rec = check_recording(model, data, "neg.uff")
    assert not any("reversed" in n for n in rec.notes)
    np.testing.assert_array_equal(rec.data.H, data.H)
