"""Safe output files: never replace what is not a regular file, never leave a torn file.

Every writer of the package goes through :func:`atomic_output`: the content is
written to a temporary file in the destination's folder (same file system) and
moved onto the destination with :func:`os.replace`, which is atomic. An
interrupted run (Ctrl-C, SIGKILL, a full disk) leaves the previous file intact
or no file, never half a file; the temporary file is removed when the write
fails inside Python (a SIGKILL can leave a hidden ``.NAME.*.part`` beside it).

A destination that exists and is not a regular file (``/dev/full``, a FIFO, a
socket, a folder) is refused before anything is computed
(:func:`check_output_path`): a device must never be replaced by a file. A
symbolic link is followed, so the file it points to is replaced and the link
kept.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from bayespelvis.errors import ParameterError

__all__ = [
    "OUTPUT_MARKER",
    "REPORT_TITLE",
    "atomic_output",
    "check_output_path",
    "check_report_folder",
    "output_folder",
    "save_figure",
    "write_text",
]

#: The start of the title of every report page the package writes (how :func:`check_report_folder` knows a folder
#: written before :data:`OUTPUT_MARKER` existed).
REPORT_TITLE = "<title>bayespelvis"
#: The file :func:`output_folder` leaves in every folder the package writes into (how :func:`check_report_folder`
#: knows its own).
OUTPUT_MARKER = ".bayespelvis-output"

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a named pipe"),
    (stat.S_ISSOCK, "a socket"),
)


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def check_output_path(path: str | os.PathLike[str], what: str = "output file") -> Path:
    """The destination of a write, checked: its folder exists, and it is a regular file or does not exist.

    Parameters
    ----------
    path : str or path-like
    what : str
        How the path is named in the error message (e.g. ``"--out"``).

    Returns
    -------
    Path
        The destination with symbolic links resolved (the file that will be replaced).

    Raises
    ------
    ParameterError
        If the path is empty, exists and is not a regular file (a device, a named pipe,
        a socket, a folder), or its folder does not exist or is not writable.
    """
    text = os.fspath(path)
    if not str(text).strip():
        raise ParameterError(f"{what} {text!r}: empty file name")
    if str(text).endswith(os.sep):
        raise ParameterError(f"{what} {text!r} names a folder, expected a file name")
    p = Path(os.path.realpath(text))
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise ParameterError(f"{what} {str(text)!r}: {exc.strerror or exc}") from None
    if mode is not None and not stat.S_ISREG(mode):
        raise ParameterError(f"{what} {str(text)!r} exists and is {_kind(mode)}, not a regular file; give a file name")
    parent = p.parent
    # the folder the file lands in: where a symbolic link points, when the name is one (a dangling link included)
    shown = str(parent) if os.path.islink(text) else str(Path(text).parent)
    if not parent.is_dir():
        raise ParameterError(f"{what} {str(text)!r}: folder {shown!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ParameterError(f"{what} {str(text)!r}: folder {shown!r} is not writable")
    return p


def check_report_folder(folder: str | os.PathLike[str], what: str = "--out") -> Path:
    """The folder a command writes its files to, checked before anything is computed.

    It may not exist yet (it is created, with its parents), be empty, or be a folder the package wrote (it holds
    :data:`OUTPUT_MARKER`, or, written before the marker existed, a report page whose title starts with
    :data:`REPORT_TITLE`, in it or in its ``report`` folder, or a study's ``summary.json`` and checkpoints). A
    folder of the user's own is refused: its files are never replaced.

    Raises
    ------
    ParameterError
        If the path exists and is not a folder, is a dangling symbolic link, holds files and is not a folder the
        package wrote, or the file ``index.html`` in it is refused by :func:`check_output_path`.
    """
    text = os.fspath(folder)
    p = Path(text)
    if os.path.islink(text) and not p.exists():
        raise ParameterError(f"{what} {text!r} is a symbolic link to {os.readlink(text)!r}, which does not exist")
    if p.exists() and not p.is_dir():
        raise ParameterError(f"{what} {text!r} exists and is not a folder")
    if not p.is_dir():
        return p
    check_output_path(p / "index.html", what)
    try:
        names = sorted(x.name for x in p.iterdir())
    except OSError as exc:
        raise ParameterError(f"{what} {text!r}: {exc.strerror or exc}") from None
    ours = OUTPUT_MARKER in names or _report_page(p / "index.html") or _report_page(p / "report" / "index.html")
    if names and not (ours or _study_folder(p, names)):
        shown = ", ".join(repr(n) for n in names[:3]) + (" ..." if len(names) > 3 else "")
        raise ParameterError(
            f"{what} {text!r} holds files bayespelvis did not write ({shown}); give a new or empty folder"
        )
    return p


def _study_folder(p: Path, names: list[str]) -> bool:
    """Whether ``p`` is a study folder written before the marker existed, finished or not: its options, its
    summary or a run's checkpoint (``case<c>_<version>.h5``)."""
    return bool({"summary.json", "study-options.json"} & set(names)) or any(
        n.startswith("case") and "_" in n and n.endswith(".h5") for n in names
    )


def _report_page(path: Path) -> bool:
    """Whether ``path`` is a report page the package wrote (its title)."""
    try:
        with open(path, "rb") as f:
            return REPORT_TITLE in f.read(4096).decode("utf-8", errors="replace")
    except OSError:
        return False


def output_folder(folder: str | os.PathLike[str]) -> Path:
    """Create ``folder`` (with its parents) if needed and mark it as the package's (:data:`OUTPUT_MARKER`)."""
    p = Path(folder)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"cannot create folder {os.fspath(folder)!r}: {exc.strerror or exc}") from None
    if not (p / OUTPUT_MARKER).exists():
        write_text(p / OUTPUT_MARKER, "written by bayespelvis; its commands may replace the files in this folder\n")
    return p


def _final_mode(dest: Path) -> int:
    try:
        return stat.S_IMODE(os.stat(dest).st_mode)  # keep the permissions of the file replaced
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


@contextmanager
def atomic_output(path: str | os.PathLike[str], what: str = "output file") -> Iterator[Path]:
    """A temporary path to write to; moved onto ``path`` when the block ends without an exception.

    Parameters
    ----------
    path : str or path-like
        Destination (checked with :func:`check_output_path`).
    what : str
        How the path is named in error messages.

    Yields
    ------
    Path
        An empty temporary file in the destination's folder; the block writes the whole
        content there (by name: it may replace or reopen the file).

    Raises
    ------
    ParameterError
        If the destination is refused, or the file system refuses the write (permission,
        full disk, read-only file system), naming the destination.

    Examples
    --------
    >>> with atomic_output("fit.json") as tmp:  # doctest: +SKIP
    ...     tmp.write_text(text)
    """
    dest = check_output_path(path, what)
    try:
        fd, name = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".part")
    except OSError as exc:
        raise ParameterError(f"cannot write {what} {os.fspath(path)!r}: {exc.strerror or exc}") from None
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, _final_mode(dest))
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, dest)
    except OSError as exc:
        raise ParameterError(f"cannot write {what} {os.fspath(path)!r}: {exc.strerror or exc}") from None
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: str | os.PathLike[str], text: str, what: str = "output file") -> Path:
    """Write a text file (UTF-8) atomically (:func:`atomic_output`); returns the destination."""
    with atomic_output(path, what) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def save_figure(fig: Any, path: str | os.PathLike[str], what: str = "figure", **kwargs: Any) -> Path:
    """``fig.savefig`` atomically, the format taken from the destination's extension.

    Raises
    ------
    ParameterError
        If the extension is not a format matplotlib writes (e.g. ``p.txt``), or as
        :func:`atomic_output`.
    """
    fmt = Path(path).suffix.lstrip(".").lower()
    supported = fig.canvas.get_supported_filetypes()
    if fmt not in supported:
        raise ParameterError(
            f"{what} {os.fspath(path)!r}: format {fmt or '(none)'!r} is not one of {sorted(supported)}"
        )
    with atomic_output(path, what) as tmp:
        fig.savefig(tmp, format=fmt, **kwargs)
    return Path(path)
