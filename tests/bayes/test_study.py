"""The dask study command on a tiny configuration."""

from __future__ import annotations

import json

import pytest

from bayespelvis.cli.main import main
from bayespelvis.cli.study import parse_cases
from bayespelvis.errors import ParameterError
from bayespelvis.io.files import output_folder


def test_parse_cases():
    assert parse_cases("1-7") == [1, 2, 3, 4, 5, 6, 7]
    assert parse_cases("3,1,2-2") == [1, 2, 3]
    with pytest.raises(ParameterError, match=r"cases run from 1 to 7"):
        parse_cases("0-3")
    with pytest.raises(ParameterError, match=r"expected e\.g\. 1-7"):
        parse_cases("one")


def test_study_runs_both_versions_on_a_local_cluster(tmp_path, capsys):
    code = main(
        [
            "study",
            "--cases",
            "7",
            "--versions",
            "A,B",
            "--grid",
            "screening",
            "--walkers",
            "40",
            "--max-steps",
            "100",
            "--modal-draws",
            "5",
            "--no-report",
            "--workers",
            "2",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    runs = {r["version"]: r for r in summary["runs"]}
    assert set(runs) == {"A", "B"}
    assert runs["A"]["ppc_flagged"] and not runs["B"]["ppc_flagged"]
    (comp,) = summary["comparisons"]
    assert comp["verdict"] == "B" and comp["ppc_decided"]
    assert (tmp_path / "case7_A.nc").exists() and (tmp_path / "summary.md").exists()


def test_one_failed_run_does_not_take_the_study_down(tmp_path, capsys):
    import h5py

    output_folder(tmp_path)  # a study's folder (a folder of the user's own is refused before any run)
    h5py.File(tmp_path / "case7_A.h5", "w").close()  # a foreign checkpoint where run 7-A wants to write
    args = ["study", "--cases", "7", "--versions", "A,B", "--grid", "screening", "--walkers", "40"]
    args += ["--max-steps", "100", "--modal-draws", "0", "--no-report", "--workers", "2", "--out", str(tmp_path)]
    assert main(args) == 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [(r["case"], r["version"]) for r in summary["runs"]] == [(7, "B")]
    (failed,) = summary["failed"]
    assert (failed["case"], failed["version"]) == (7, "A")
    assert "was not written by bayespelvis sample" in failed["error"]
    captured = capsys.readouterr()
    assert "FAILED: case 7 version A" in captured.out and "1 run(s) failed" in captured.err


def _tiny_study(out, *extra):
    args = ["study", "--cases", "7", "--versions", "A", "--grid", "screening", "--walkers", "40", "--max-steps", "20"]
    return main([*args, "--modal-draws", "0", "--no-report", "--workers", "1", "--out", str(out), *extra])


def test_a_study_run_again_with_other_options_is_refused_before_any_work(tmp_path, capsys):
    assert _tiny_study(tmp_path) == 0
    summary = (tmp_path / "summary.md").read_text()
    capsys.readouterr()
    assert _tiny_study(tmp_path, "--seed", "5") == 2
    err = capsys.readouterr().err.strip()
    assert (
        err.endswith(
            "holds a study with other options (--seed 1000 there, 5 here): use another --out, or the same "
            "options to resume it"
        )
        and "\n" not in err
    )
    assert (tmp_path / "summary.md").read_text() == summary  # the study's summary is kept
    assert _tiny_study(tmp_path) == 0  # the same options resume it


def test_a_study_of_a_model_without_the_cases_factors_is_refused_up_front(tmp_path, capsys):
    code = main(
        ["study", "--model", "beam-ruler.toml", "--versions", "EB", "--cases", "1", "--out", str(tmp_path / "s")]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "--cases: case 1 sets ['f_c', 'f_k'], which model 'beam-ruler' does not have" in err
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("content", ["[1, 2]", "7"], ids=["list", "number"])
def test_study_options_that_are_not_a_table_are_refused(tmp_path, capsys, content):
    output_folder(tmp_path)
    (tmp_path / "case7_A.h5").write_bytes(b"")  # a run made with the options
    (tmp_path / "study-options.json").write_text(content)
    assert _tiny_study(tmp_path) == 2
    assert "study-options.json holds " in capsys.readouterr().err


def test_study_options_without_a_run_do_not_hold_a_new_study(tmp_path, capsys):
    """A study that failed before any run (a scheduler out of reach) leaves its options; a corrected one is free."""
    output_folder(tmp_path)
    (tmp_path / "study-options.json").write_text('{"--seed": 7}')
    assert _tiny_study(tmp_path, "--seed", "8") == 0


def test_a_study_into_a_folder_of_the_users_own_is_refused(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert _tiny_study(tmp_path) == 2
    assert "holds files bayespelvis did not write ('notes.txt')" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_a_study_folder_cut_short_before_the_marker_is_resumed(tmp_path, capsys):
    """A study interrupted before the output marker existed left its options and checkpoints, no summary."""
    assert _tiny_study(tmp_path) == 0
    for name in (".bayespelvis-output", "summary.json", "summary.md"):
        (tmp_path / name).unlink()
    assert _tiny_study(tmp_path) == 0  # not refused as a folder of the user's own
    assert (tmp_path / "summary.json").exists() and (tmp_path / ".bayespelvis-output").exists()
