"""Output files: nothing but a regular file is replaced, and a failed or interrupted write leaves no torn file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bayespelvis.errors import ParameterError
from bayespelvis.io.files import atomic_output, check_output_path, save_figure, write_text
from bayespelvis.io.uff import read_uff, write_uff


@pytest.fixture
def odd_paths(tmp_path):
    """A folder, a named pipe, and a symbolic link to /dev/full."""
    (tmp_path / "dir").mkdir()
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "link").symlink_to("/dev/full")
    return tmp_path


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("/dev/full", r"'/dev/full' exists and is a character device, not a regular file"),
        ("dir", r"exists and is a folder"),
        ("fifo", r"exists and is a named pipe"),
        ("link", r"'.*link' exists and is a character device"),  # the link is followed to the device
        ("dir/", r"names a folder, expected a file name"),
        ("missing/x.uff", r"folder '.*missing' does not exist"),
        ("", r"empty file name"),
    ],
)
def test_paths_that_are_not_regular_files_are_refused(odd_paths, name, message):
    path = name if name.startswith("/") or not name else f"{odd_paths}/{name}"
    with pytest.raises(ParameterError, match=message):
        check_output_path(path, "--out")


def test_write_uff_never_replaces_a_device(odd_paths, model):
    from bayespelvis.frf.data import simulate
    from bayespelvis.model.cases import CASES

    data = simulate(model, CASES[1].theta(model), "screening")
    for target in ("/dev/full", str(odd_paths / "link"), str(odd_paths / "fifo")):
        with pytest.raises(ParameterError, match=r"not a regular file"):
            write_uff(target, data)
    assert Path("/dev/full").is_char_device() and (odd_paths / "link").is_symlink()
    assert (odd_paths / "fifo").is_fifo()


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    f = write_text(tmp_path / "fit.json", "old\n")
    with pytest.raises(RuntimeError, match="disk on fire"):
        with atomic_output(f) as tmp:
            tmp.write_text("half a fi")
            raise RuntimeError("disk on fire")
    assert f.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.json"]


def test_replacing_keeps_the_permissions_and_follows_a_link(tmp_path):
    target = write_text(tmp_path / "target.txt", "old\n")
    target.chmod(0o640)
    link = tmp_path / "link.txt"
    link.symlink_to(target)
    write_text(link, "new\n")
    assert link.is_symlink() and target.read_text() == "new\n"
    assert (target.stat().st_mode & 0o777) == 0o640


def test_a_new_file_gets_the_umask_permissions_not_the_temporary_files(tmp_path):
    umask = os.umask(0o022)
    try:
        f = write_text(tmp_path / "new.txt", "x")
    finally:
        os.umask(umask)
    assert (f.stat().st_mode & 0o777) == 0o644


def test_an_os_error_names_the_destination(tmp_path, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(ParameterError, match=r"cannot write output file '.*x\.txt': No space left on device"):
        write_text(tmp_path / "x.txt", "x")
    assert list(tmp_path.iterdir()) == []


_KILLED_WRITER = """
import sys, time
from bayespelvis.io.files import atomic_output
with atomic_output(sys.argv[1]) as tmp:
    with open(tmp, "w") as f:
        f.write("half a new fi")
        f.flush()
        print("writing", flush=True)
        time.sleep(60)
"""


def test_a_writer_killed_mid_write_leaves_the_old_file_whole(tmp_path):
    f = write_text(tmp_path / "data.txt", "the old, whole content\n")
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(f)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "writing"
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert f.read_text() == "the old, whole content\n"
    leftovers = [p.name for p in tmp_path.iterdir() if p.name != "data.txt"]
    assert len(leftovers) == 1 and leftovers[0].startswith(".data.txt.") and leftovers[0].endswith(".part")


def test_save_figure_refuses_an_unknown_format_and_writes_a_known_one(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot(np.arange(3))
    with pytest.raises(ParameterError, match=r"--plot '.*p\.txt': format 'txt' is not one of"):
        save_figure(fig, tmp_path / "p.txt", what="--plot")
    out = save_figure(fig, tmp_path / "p.png")
    plt.close(fig)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["p.png"]


def test_an_interrupted_uff_write_keeps_the_old_file(tmp_path, model, monkeypatch):
    import pyuff

    from bayespelvis.frf.data import simulate
    from bayespelvis.model.cases import CASES

    old = simulate(model, CASES[1].theta(model), "screening")
    f = write_uff(tmp_path / "d.uff", old)

    def interrupted(self, sets, mode="add", force_double=True):
        with open(self._filename, "w") as fh:
            fh.write("    -1\n    58\n")  # part of a dataset, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setattr(pyuff.UFF, "write_sets", interrupted)
    new = simulate(model, CASES[7].theta(model), "screening")
    with pytest.raises(KeyboardInterrupt):
        write_uff(f, new)
    np.testing.assert_array_equal(read_uff(f).H, old.H)
    assert [p.name for p in tmp_path.iterdir()] == ["d.uff"]
