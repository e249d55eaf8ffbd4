"""Fuzz: a few hundred generated bad inputs to the command line, each a one-line error or a stated acceptance.

Inputs are made from one simulated file (case 7, 56 lines, Eq. 8 noise): truncated and byte-flipped UFF files
(binary 58b and ASCII), datasets changed field by field (function, abscissa, ordinate and denominator types,
real-only values, references, channels), mutated ID lines (the noise amplitude ``g=``), odd paths, and bad
arguments of ``simulate``, ``modes``, ``identify`` (and the argument checks of ``sample``, ``update``, ``demo``).

The rule for every input: no traceback (an exception escaping ``main`` fails the test), and either exit 2 with one
line ``bayespelvis CMD: error: ...`` on stderr, or an acceptance this file states: exit 0 (``identify``: 0, or 1
when no mode is finite) with only one-line notices or warnings on stderr. Runs in-process (``main([...])``).
"""

from __future__ import annotations

import os
import re
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
import pyuff

from bayespelvis.cli.main import main
from bayespelvis.frf.data import simulate
from bayespelvis.io.files import OUTPUT_MARKER, check_report_folder
from bayespelvis.io.uff import read_uff, write_uff
from bayespelvis.model.cases import CASES

IDENTIFY = ("--order-max", "10", "--subbands", "none", "--add-modes", "0", "--json")
ERROR = re.compile(r"^bayespelvis( [a-z]+)?: error: \S.*$")
NOTICE = re.compile(r"^(bayespelvis [a-z]+: (warning: )?|warning: )\S.*$")


@pytest.fixture(scope="module")
def files(tmp_path_factory, model):
    """The simulated data and their files: binary 58b and ASCII 58."""
    d = tmp_path_factory.mktemp("fuzz")
    data = simulate(
        model,
        CASES[7].theta(model),
        "updating",
        noise=True,
        rng=np.random.default_rng(3),
        meta={"case": 7, "seed": 3},
    )
    return {
        "dir": d,
        "data": data,
        "binary": write_uff(d / "b.uff", data),
        "ascii": write_uff(d / "a.uff", data, False),
    }


def cli(capsys, *argv):
    """Exit status and stderr of one command, in-process (argparse's exits included)."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err


def assert_one_line_error(code, err, match=None):
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and ERROR.match(lines[0]), (code, err)
    if match is not None:
        assert re.search(match, lines[0]), lines[0]


def assert_error_or_accepted(code, err, accepted=(0,)):
    """Exit 2 with one line, or a stated acceptance whose stderr holds one-line notices only. Returns 'error'/'ok'."""
    if code == 2:
        assert_one_line_error(code, err)
        return "error"
    assert code in accepted, (code, err)
    assert all(NOTICE.match(line) for line in err.strip().splitlines()), err
    return "ok"


def identify(capsys, path):
    return cli(capsys, "identify", path, *IDENTIFY)


# --------------------------------------------------------------------------- truncated files


def _cuts(raw: bytes, n_spread: int) -> list[int]:
    """Cut points: spread over the file, and at each dataset delimiter (on it, inside it, after its line)."""
    tags = [m.start() for m in re.finditer(rb"    -1(?=\n)", raw)]
    cuts = set(np.linspace(1, len(raw) - 2, n_spread).astype(int).tolist())
    for t in tags:
        cuts.update({t, t + 3, t + 6, t + 7})
    return sorted(c for c in cuts if 0 < c < len(raw) - 1)


@pytest.mark.parametrize("fmt", ["binary", "ascii"])
def test_every_truncated_file_is_refused(capsys, files, fmt):
    """A file cut anywhere (but its final newline) is a one-line error: never read as fewer FRFs or lines."""
    raw = files[fmt].read_bytes()
    cuts = _cuts(raw, 40 if fmt == "binary" else 25)
    assert len(cuts) > (240 if fmt == "binary" else 220)
    f = files["dir"] / f"cut.{fmt}.uff"
    reasons = set()
    for c in cuts:
        f.write_bytes(raw[:c])
        code, err = identify(capsys, f)
        assert_one_line_error(code, err, r"truncated|no dataset 58|declares n_frf|header says|cannot be read")
        reasons.add(re.sub(r"'[^']*'|\d+", "#", err.split(": error: ")[1]).strip())
    assert any("truncated" in r for r in reasons) and any("n_frf" in r for r in reasons), reasons
    f.write_bytes(raw[:-1])  # only the last newline lost: the file is whole
    assert read_uff(f).H.shape == (28, 56)


# --------------------------------------------------------------------------- byte flips


@pytest.mark.parametrize(("fmt", "n"), [("binary", 160), ("ascii", 60)])
def test_byte_flips_give_an_error_or_a_readable_file(capsys, files, fmt, n):
    """Flipped bytes: a one-line error, or a file that reads (a flip inside the values is not detectable: UFF
    carries no checksum; stated acceptance), with identify exiting 0 or 1 (no finite mode)."""
    raw = bytearray(files[fmt].read_bytes())
    rng = np.random.default_rng(1 if fmt == "binary" else 2)
    f = files["dir"] / f"flip.{fmt}.uff"
    outcome = {"error": 0, "ok": 0}
    for pos, mask in zip(rng.integers(0, len(raw), n), rng.integers(1, 256, n), strict=True):
        mutated = raw.copy()
        mutated[pos] ^= mask
        f.write_bytes(bytes(mutated))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # a flipped type code may become 0 (unknown): a warning
            code, err = identify(capsys, f)
        outcome[assert_error_or_accepted(code, err, accepted=(0, 1))] += 1
    assert outcome["error"] > 0 and outcome["ok"] > 0, outcome


# --------------------------------------------------------------------------- datasets changed field by field


def _sets(path):
    return pyuff.UFF(str(path)).read_sets()


def _write_sets(path, sets):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)
        pyuff.UFF(str(path)).write_sets(sets, mode="overwrite")
    return path


def _field(value_of):
    """A mutation setting fields of every dataset 58 (``value_of(s)`` -> dict of new fields)."""

    def mutate(sets):
        for s in sets:
            if s["type"] == 58:
                s.update(value_of(s))
        return sets

    return mutate


def _one(k, **fields):
    """A mutation of dataset 58 number ``k`` only (1-based)."""

    def mutate(sets):
        frfs = [s for s in sets if s["type"] == 58]
        frfs[k - 1].update({key: (v(frfs[k - 1]) if callable(v) else v) for key, v in fields.items()})
        return sets

    return mutate


def _drop(k):
    def mutate(sets):
        frfs = [s for s in sets if s["type"] == 58]
        return [s for s in sets if s is not frfs[k - 1]]

    return mutate


def _no_count(sets):
    for s in sets:
        if s["type"] == 58:
            s["id4"] = s["id4"].replace(" n_frf=28", "")
    return sets


SEMANTIC_ERRORS = [
    *[(f"func_type {v}", _field(lambda s, v=v: {"func_type": v}), rf"function type {v}\b") for v in (0, 1, 2, 3)],
    *[
        (f"ordinate {v}", _field(lambda s, v=v: {"ordinate_spec_data_type": v}), rf"ordinate type {v}\b")
        for v in (0, 1, 2, 15, 17)
    ],
    *[
        (f"abscissa {v}", _field(lambda s, v=v: {"abscissa_spec_data_type": v}), rf"abscissa type {v} ")
        for v in (17, 8, 1)
    ],
    ("denominator 15", _field(lambda s: {"orddenom_spec_data_type": 15}), r"denominator type 15 \(pressure\)"),
    ("real-only values", _field(lambda s: {"data": np.abs(s["data"])}), r"real-only values \(ordinate data type 4\)"),
    ("zero imaginary parts", _field(lambda s: {"data": s["data"].real + 0j}), r"every imaginary part is zero"),
    (
        "sound-pressure samples",
        _field(
            lambda s: {
                "func_type": 1,
                "abscissa_spec_data_type": 17,
                "ordinate_spec_data_type": 15,
                "orddenom_spec_data_type": 0,
                "data": s["data"].real,
            }
        ),
        r"function type 1 \(time response\)",
    ),
    ("another reference", _one(5, ref_node=99), r"different references: node 10 dir 1 .* node 99 dir 1"),
    ("another reference direction", _one(28, ref_dir=3), r"different references"),
    ("duplicated channel", _one(3, rsp_node=lambda s: 1, rsp_dir=lambda s: 1), r"repeats the response node 1 dir 1"),
    ("duplicated label", _one(4, id1="ilium_L.p1.x"), r"repeats the label 'ilium_L\.p1\.x'"),
    (
        "mixed kinds",
        _one(7, ordinate_spec_data_type=12, ordinate_axis_units_lab="m/s^2"),
        r"mixes FRF types \['accelerance', 'receptance'\]",
    ),
    ("type and unit disagree", _one(7, ordinate_spec_data_type=12), r"type 12 \(acceleration\) but ordinate unit 'm'"),
    ("another axis", _one(9, x=lambda s: s["x"] * 1.001), r"dataset 58 number 9 has another frequency axis"),
    ("absurd |H|", _one(2, data=lambda s: s["data"] * 1e300), r"reaches \|H\| = .* above 1e\+100"),
    ("zero FRF", _one(6, data=lambda s: 0 * s["data"]), r"is zero at every line"),
    ("absurd frequencies", _field(lambda s: {"x": s["x"] * 1e10}), r"above 1e\+09 Hz"),
    ("decreasing axis", _field(lambda s: {"x": s["x"][::-1].copy()}), r"not strictly increasing"),
    ("27 of 28 declared", _drop(28), r"holds 27 FRFs where its ID line declares n_frf=28"),
    ("g= given twice", _field(lambda s: {"id3": "g=1e-07 g=2e-07"}), r"its ID lines give g= twice \(1e-07 and 2e-07\)"),
]


@pytest.mark.parametrize(("what", "mutate", "match"), SEMANTIC_ERRORS, ids=[w for w, _, _ in SEMANTIC_ERRORS])
def test_a_dataset_that_is_not_this_kind_of_frf_is_refused(capsys, files, what, mutate, match):
    f = _write_sets(files["dir"] / "semantic.uff", mutate(_sets(files["binary"])))
    code, err = identify(capsys, f)
    assert_one_line_error(code, err, match)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("part", ["real", "imag", "frequency"])
def test_a_non_finite_value_in_the_file_is_refused(capsys, files, value, part):
    """The 8 bytes of one value of FRF 2 at 50 Hz replaced (pyuff would write NaN as 0: patched in the bytes)."""
    data = files["data"]
    x = {"real": data.H[1, 5].real, "imag": data.H[1, 5].imag, "frequency": data.frequency_hz[5]}[part]
    raw = files["binary"].read_bytes()
    old = struct.pack("<d", x)
    assert raw.count(old) >= 1
    f = files["dir"] / "nonfinite.uff"
    f.write_bytes(raw.replace(old, struct.pack("<d", value), 1 if part != "frequency" else -1))
    code, err = identify(capsys, f)
    named = {"frequency": rf"dataset 58 number 1 has frequency {value} as its abscissa value 6 of 56$"}  # 50 Hz
    # pyuff itself cannot read an infinite imaginary part of a binary dataset: where, then
    at = r"NaN or infinite value at 50.0 Hz|cannot be read at dataset 4 \(type 58, line \d+\)"
    assert_one_line_error(code, err, named.get(part, at))


SEMANTIC_ACCEPTED = [
    ("abscissa 0", _field(lambda s: {"abscissa_spec_data_type": 0}), r"abscissa type 0 \(unknown\) taken as frequency"),
    (
        "denominator 0",
        _field(lambda s: {"orddenom_spec_data_type": 0}),
        r"denominator type 0 \(unknown\) taken as force",
    ),
    ("27 FRFs, no count declared", lambda sets: _no_count(_drop(28)(sets)), None),
]


@pytest.mark.filterwarnings("always::UserWarning")
@pytest.mark.parametrize(("what", "mutate", "warning"), SEMANTIC_ACCEPTED, ids=[w for w, _, _ in SEMANTIC_ACCEPTED])
def test_stated_acceptances_say_what_was_assumed(capsys, files, what, mutate, warning):
    """Accepted with a one-line warning naming the assumption (27 FRFs: identify needs no model's 28)."""
    f = _write_sets(files["dir"] / "accepted.uff", mutate(_sets(files["binary"])))
    code, err = identify(capsys, f)
    assert code == 0, err
    assert all(NOTICE.match(line) for line in err.strip().splitlines()), err
    if warning is not None:
        assert re.search(r"^bayespelvis identify: warning: UFF file .*" + warning, err, re.M), err


# --------------------------------------------------------------------------- ID lines: the noise amplitude g=


def _with_g(raw: bytes, value: str, first_only: bool = False) -> bytes:
    pattern = rb"g=[^ \n]*"
    return re.sub(pattern, b"g=" + value.encode(), raw, count=1 if first_only else 0)


BAD_G = ["abc", "inf", "-inf", "1e300", "nan", "-1", "0", "0.0", "", "1e-300", "0x10", "1e-8,2", "2.2e-8e", "1e400"]


@pytest.mark.parametrize("fmt", ["binary", "ascii"])
@pytest.mark.parametrize("value", BAD_G)
def test_a_bad_noise_amplitude_is_a_one_line_error_naming_it(capsys, files, fmt, value):
    f = files["dir"] / f"g.{fmt}.uff"
    f.write_bytes(_with_g(files[fmt].read_bytes(), value))
    code, err = identify(capsys, f)
    assert_one_line_error(code, err, r"noise amplitude g=" + re.escape(value) + r" ")


def test_datasets_that_disagree_on_g_are_refused(capsys, files):
    f = files["dir"] / "g2.uff"
    f.write_bytes(_with_g(files["binary"].read_bytes(), "3e-8", first_only=True))
    code, err = identify(capsys, f)
    assert_one_line_error(code, err, r"disagree on the noise amplitude")


def test_the_noise_amplitude_read_is_the_one_written(files):
    assert read_uff(files["binary"]).noise_g == files["data"].noise_g
    assert read_uff(files["ascii"]).noise_g == files["data"].noise_g


@pytest.mark.parametrize(
    ("old", "new"),
    [(b"case=7", b"case=abc"), (b"seed=3", b"seed=-1e999"), (b"model=", b"modelx="), (b"kind=receptance", b"kind=x")],
)
def test_other_id_line_items_are_provenance_only(capsys, files, old, new):
    """Stated acceptance: items other than g= and n_frf= are provenance (meta), never read as numbers."""
    f = files["dir"] / "meta.uff"
    f.write_bytes(files["binary"].read_bytes().replace(old, new))
    code, err = identify(capsys, f)
    assert code == 0, err


def test_a_bad_declared_count_is_refused(capsys, files):
    f = files["dir"] / "count.uff"
    f.write_bytes(files["binary"].read_bytes().replace(b"n_frf=28", b"n_frf=2x"))
    assert_one_line_error(*identify(capsys, f), r"declares n_frf=2x")


# --------------------------------------------------------------------------- files that are not UFF 58 files


def _not_uff(d: Path) -> list[tuple[str, Path]]:
    rng = np.random.default_rng(5)
    (d / "empty.uff").write_bytes(b"")
    (d / "text.uff").write_text("this is not a universal file\n" * 5)
    (d / "noise.uff").write_bytes(rng.integers(0, 256, 5000, dtype=np.uint8).tobytes())
    (d / "tags.uff").write_bytes(b"    -1\n    58\n    -1\n")
    (d / "nul.uff").write_bytes(b"\0" * 1000)
    (d / "utf16.uff").write_bytes("    -1\n    58\n".encode("utf-16"))
    (d / "folder.uff").mkdir(exist_ok=True)
    fifo = d / "fifo.uff"
    if not fifo.exists():
        os.mkfifo(fifo)
    names = ["empty", "text", "noise", "tags", "nul", "utf16", "folder", "fifo"]
    return [(n, d / f"{n}.uff") for n in names] + [("missing", d / "missing.uff"), ("device", Path("/dev/null"))]


def test_files_that_are_no_uff_58_are_one_line_errors(capsys, files):
    for _, path in _not_uff(files["dir"]):
        for command in (["identify", path, *IDENTIFY], ["sample", path, "--out", files["dir"] / "r.h5"]):
            code, err = cli(capsys, *command)
            assert_one_line_error(code, err, re.escape(str(path)))


# --------------------------------------------------------------------------- arguments


BAD_INTS = ["-1", "abc", "", "3.5", "nan", "inf", "1e400", "0x10"]
BAD_FLOATS = ["abc", "", "nan", "inf", "-inf", "-1", "1e400"]


def _bad_arguments(out: Path, data: Path) -> list[list[str]]:
    uff = str(out / "x.uff")
    cases = []
    for v in BAD_INTS:
        cases += [
            ["simulate", "--noise", "--seed", v, "--out", uff],
            ["identify", data, "--order-max", v],
            ["identify", data, "--order-min", v],
            ["identify", data, "--add-modes", v],
            ["sample", "--case", "7", "--walkers", v, "--out", out / "s.h5"],
            ["sample", "--case", "7", "--ensembles", v, "--out", out / "s.h5"],
            ["sample", "--case", "7", "--chunk", v, "--out", out / "s.h5"],
            ["sample", "--case", "7", "--modal-draws", v, "--out", out / "s.h5"],
            ["sample", "--case", "7", "--seed", v, "--out", out / "s.h5"],
            ["update", "--case", "7", "--starts", v],
            ["update", "--case", "7", "--seed", v],
            ["update", "--case", "7", "--max-trials", v, "--method", "paper"],
            ["demo", "--seed", v, "--out", out / "demo", "--no-sample"],
            ["modes", "--case", v],
        ]
    for v in BAD_FLOATS:
        cases += [
            ["modes", "--tol", v],
            ["simulate", "--noise", "--seed", "1", "--noise-factor", v, "--out", uff],
            ["identify", data, "--band", v, "300"],
            ["identify", data, "--band", "100", v],
        ]
    cases += [
        ["sample", "--case", "7", "--max-steps", "0", "--out", out / "s.h5"],
        ["simulate", "--noise-factor", "1e-5", "--out", uff],  # without --noise
        ["simulate", "--noise", "--seed", "1", "--noise-factor", "0", "--out", uff],
        ["simulate", "--noise", "--seed", "1", "--noise-factor", "2", "--out", uff],
        ["identify", data, "--band", "300", "100"],
        ["identify", data, "--band", "100"],
        ["identify", data, "--method", "lscf"],
        ["identify", data, "--order-min", "30", "--order-max", "20"],
        ["modes", "--case", "8"],
        ["modes", "--case", "0"],
        ["modes", "--bogus"],
        ["simulate"],
        ["identify"],
        ["sample", "--case", "7", data, "--out", out / "s.h5"],
        ["sample", "--case", "7", "--out", out / "s.txt"],
        ["update", "--case", "7", data],
        ["update", data, "--noise-free"],
    ]
    return cases


def _bad_paths(out: Path, data: Path) -> list[list[str]]:
    fifo, link = out / "pipe.h5", out / "link.h5"
    if not fifo.exists():
        os.mkfifo(fifo)
    if not link.is_symlink():
        link.symlink_to("/dev/full")
    (out / "dir.h5").mkdir(exist_ok=True)
    paths = ["/dev/full", "/dev/null", str(out / "dir.h5"), str(fifo), str(link), "/no/such/dir/x.h5", str(out) + "/"]
    cases = []
    for p in paths:
        cases += [
            ["simulate", "--grid", "screening", "--out", p],
            ["identify", data, *IDENTIFY, "--plot", p],
            ["update", "--case", "7", "--starts", "0", "--out", p],
            ["sample", "--case", "7", "--out", p],  # each refused before the start search
            ["modes", "--model", p],
            ["report", p, "--out", str(out / "rep")],
        ]
    cases += [
        ["simulate", "--out", ""],
        ["identify", data, *IDENTIFY, "--plot", out / "p.txt"],
        ["identify", data, *IDENTIFY, "--plot", out / "p"],
        ["identify", data, *IDENTIFY, "--plot", out / "no" / "p.png"],
    ]
    return cases


def test_bad_arguments_are_one_line_errors(capsys, files, tmp_path):
    cases = _bad_arguments(tmp_path, files["binary"])
    assert len(cases) > 150
    for argv in cases:
        code, err = cli(capsys, *argv)
        assert_one_line_error(code, err)


def test_paths_that_cannot_be_written_are_refused_before_any_work(capsys, files, tmp_path):
    """Devices, pipes, folders, links to a device, missing folders: refused, and nothing replaced."""
    cases = _bad_paths(tmp_path, files["binary"])
    for argv in cases:
        code, err = cli(capsys, *argv)
        assert_one_line_error(code, err)
    assert Path("/dev/full").is_char_device() and Path("/dev/null").is_char_device()
    assert (tmp_path / "link.h5").is_symlink() and (tmp_path / "pipe.h5").is_fifo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.h5", "link.h5", "pipe.h5"]  # nothing written


def test_simulate_out_dev_full_keeps_the_device(capsys):
    code, err = cli(capsys, "simulate", "--grid", "screening", "--out", "/dev/full")
    assert_one_line_error(code, err, r"--out '/dev/full' exists and is a character device, not a regular file")
    assert Path("/dev/full").is_char_device()


_HOLDER = """
import sys, time
from pathlib import Path
from bayespelvis.bayes.sampler import _checkpoint_lock
with _checkpoint_lock(Path(sys.argv[1])):
    print("locked", flush=True)
    time.sleep(60)
"""


def test_sample_on_a_checkpoint_in_use_is_refused_at_once(capsys, tmp_path):
    """Another run holds the checkpoint: one line naming it, before the start search; the holder is untouched."""
    import subprocess
    import sys
    import time

    path = tmp_path / "run.h5"
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        t0 = time.perf_counter()
        code, err = cli(capsys, "sample", "--case", "7", "--out", path)
        assert_one_line_error(code, err, r"checkpoint file '.*run\.h5' is in use by another run \(pid \d+ on ")
        assert time.perf_counter() - t0 < 5  # refused before any heavy work
        assert holder.poll() is None
    finally:
        holder.kill()
        holder.communicate(timeout=30)
    assert not path.exists()


# --------------------------------------------------------------------------- findings of the second pass


def _absurd_files(d: Path, data) -> dict[str, Path]:
    """One FRF value 1e8 m/N among values of 1e-5 (an outlier), and every value x 1e90 (a unit error)."""
    from dataclasses import replace

    h = data.H.copy()
    h[3, 20] = 1e8
    return {
        "outlier": write_uff(d / "outlier.uff", replace(data, H=h, noise_g=None)),
        "scaled": write_uff(d / "scaled.uff", replace(data, H=data.H * 1e90, noise_g=None)),
    }


def _geometry_file(d: Path, old: str, new: str, shipped: str = "pelvis.toml") -> Path:
    """A shipped model file (the pelvis by default) with ``old`` replaced by ``new``."""
    from bayespelvis.model.spec import default_model_path

    text = (default_model_path().parent / shipped).read_text()
    assert text.count(old) == 1, old
    path = d / f"{Path(shipped).stem}_{abs(hash(new))}.toml"
    path.write_text(text.replace(old, new))
    return path


_CG = "ilium_L = [0.0678768479538831,"
_GYR = "ilium = [0.0469027920980081,"
_SPRING = "ilium = [0.060142427223633416,"
_DASHPOT = "point = [0.055913380621378336,"
_DIRECTION = "direction = [0.9561119722688747, 0.2899994059935581, -0.04183588181819422]"

FINDINGS = [
    # identify: an absurd FRF value made the equations singular (LinAlgError) or overflow (ValueError)
    *[
        (
            f"identify outlier {m}",
            lambda d, f, m=m: ["identify", f["outlier"], "--method", m, "--json"],
            rf"{'polymax' if m == 'poleres' else m}: the fit breaks down on these FRFs \(Singular matrix\): \|H\| "
            r"reaches 1e\+08 at 200 Hz, 2.*e\+13 times the median",
        )
        for m in ("polymax", "rfp", "poleres")
    ],
    (
        "identify x 1e90",
        lambda d, f: ["identify", f["scaled"], "--json"],
        r"polymax: the fit breaks down .* unit error",
    ),
    # model files with absurd geometry: tracebacks in the assembly or the eigen-solver
    *[
        (f"geometry {new}", lambda d, f, old=old, new=new: ["modes", "--model", _geometry_file(d, old, new)], match)
        for old, new, match in [
            (_CG, "ilium_L = [1e300,", r"geometry\.cg\.ilium_L: coordinate 1e\+300 m lies beyond 1000 m"),
            (
                _GYR,
                "ilium = [1e300,",
                r"geometry\.radius_of_gyration\.ilium: radii \[1e\+300, .* must lie in \[1e-06, 1000\]",
            ),
            (_GYR, "ilium = [1e-300,", r"geometry\.radius_of_gyration\.ilium: radii \[1e-300, "),
            (_SPRING, "ilium = [1e300,", r"geometry\.springs\.iliolumbar\.ilium: coordinate 1e\+300 m"),
            (_DASHPOT, "point = [-1e300,", r"geometry\.dashpots\.sacroiliac_L\[0\]\.point: coordinate 1e\+300 m"),
            (_DIRECTION, "direction = [1e-300, 0, 0]", r"direction \[1e-300, 0, 0\] has zero length"),
        ]
    ],
    # --band outside the data, --tol above a relative change of 1 %
    (
        "identify band outside",
        lambda d, f: ["identify", f["binary"], "--band", "600", "700"],
        r"--band 600 700: outside the data \(0-550 Hz\)",
    ),
    *[
        (
            f"modes --tol {v}",
            lambda d, f, v=v: ["modes", "--tol", v],
            rf"--tol {re.escape(v)}: must lie in \(0, 0\.01\]",
        )
        for v in ("1e+09", "0.5", "0.0101")
    ],
    # counts above their stated limits (refused before any work)
    *[
        (
            f"{cmd} {opt} {v}",
            lambda d, f, cmd=cmd, opt=opt, v=v, tail=tail: [*cmd.split(), opt, v, *tail],
            rf"{opt} {v}: must lie in \[",
        )
        for cmd, opt, v, tail in [
            ("sample --case 7", "--walkers", "100000", ["--out", "/tmp/never.h5"]),
            ("sample --case 7", "--ensembles", "17", ["--out", "/tmp/never.h5"]),
            ("sample --case 7", "--modal-draws", "20001", ["--out", "/tmp/never.h5"]),
            ("sample --case 7", "--max-steps", "1000001", ["--out", "/tmp/never.h5"]),
            ("update --case 7", "--starts", "1001", []),
            ("update --case 7 --method paper", "--max-trials", "20001", []),
            ("study", "--walkers", "4096", []),
            ("study", "--ensembles", "100", []),
            ("study", "--workers", "65", []),
        ]
    ],
    (
        "identify --order-max 201",
        lambda d, f: ["identify", f["binary"], "--order-max", "201"],
        r"--order-max 201: must lie in \[2, 200\]",
    ),
    (
        "identify --add-modes 21",
        lambda d, f: ["identify", f["binary"], "--add-modes", "21"],
        r"--add-modes 21: must lie in \[0, 20\]",
    ),
    (
        "sample checkpoint size",
        lambda d, f: ["sample", "--case", "7", "--walkers", "2048", "--max-steps", "100000", "--out", d / "big.h5"],
        r"the checkpoint could grow to 92 GB \(more than 8 GB\)",
    ),
    (
        "sample --walkers 39",
        lambda d, f: ["sample", "--case", "7", "--walkers", "39", "--out", d / "w.h5"],
        r"--walkers 39: must be at least twice the 20 free parameters",
    ),
    (
        "sample --stride with --case",
        lambda d, f: ["sample", "--case", "7", "--stride", "2", "--out", d / "s.h5"],
        r"--band and --stride choose lines of a data file",
    ),
    (
        "sample --noise-model gaussian without g",
        lambda d, f: ["sample", f["outlier"], "--noise-model", "gaussian", "--out", d / "g.h5"],
        r"--noise-model gaussian needs the noise amplitude g= .* use --noise-model jeffreys",
    ),
    (
        "report --truth missing",
        lambda d, f: ["report", d / "none.nc", "--out", d / "rep"],
        r"run file .* does not exist",
    ),
    # the third pass (2026-12-24): checked before the work
    ("study --seed -100", lambda d, f: ["study", "--seed", "-100", "--out", d / "st"], r"--seed -100: must be >= 0"),
    (
        "study --max-steps 1",
        lambda d, f: ["study", "--max-steps", "1", "--out", d / "st"],
        r"--max-steps 1: must be >= 10",
    ),
    (
        "sample beside someone's netCDF",
        lambda d, f: [_made(d / "s3.nc"), "sample", "--case", "7", "--out", d / "s3.h5"][1:],
        r"netCDF file .*s3\.nc' exists and its checkpoint .*s3\.h5' does not",
    ),
    (
        "simulate --record-truth onto a folder",
        lambda d, f: [_made(d / "q.uff.truth.json", folder=True), "simulate", "--out", d / "q.uff", "--record-truth"][
            1:
        ],
        r"truth file .*q\.uff\.truth\.json' exists and is a folder",
    ),
    # the fourth pass (2026-12-24, fourteenth session): the leftovers of the third
    *[
        (
            f"{cmd} --out into someone's folder",
            lambda d, f, cmd=cmd: _out_at(_page(d / "mine"), cmd, f),
            r"--out .*mine' holds files bayespelvis did not write \('index\.html'\); give a new or empty folder",
        )
        for cmd in ("diagnose DATA", "report DATA", "demo")
    ],
    *[
        (
            f"{cmd} --out a dangling link",
            lambda d, f, cmd=cmd: _out_at(_dangling(d / "dl"), cmd, f),
            r"--out .*dl' is a symbolic link to .*nowhere.*, which does not exist",
        )
        for cmd in ("diagnose DATA", "report DATA", "demo")
    ],
    (
        "simulate --out a dangling link",
        lambda d, f: [_dangling(d / "dl2"), "simulate", "--out", d / "dl2"][1:],
        r"--out .*dl2': folder .*nowhere' does not exist",
    ),
    # the fourth pass' findings (helper, 2026-12-24)
    (
        "sample --start with a word for a value",
        lambda d, f: [
            "sample",
            f["binary"],
            "--start",
            _json(d / "w.json", '{"parameters": {"m_sac": "x"}}'),
            "--out",
            d / "w.h5",
        ],
        r"--start .*w\.json': parameters\.m_sac: expected a finite number, got 'x'",
    ),
    (
        "sample --start with null parameters",
        lambda d, f: [
            "sample",
            f["binary"],
            "--start",
            _json(d / "n.json", '{"parameters": null}'),
            "--out",
            d / "n.h5",
        ],
        r"--start .*n\.json': 'parameters' must be an object",
    ),
    (
        "simulate --set a name twice",
        lambda d, f: ["simulate", "--set", "m_sac=0.3,m_sac=0.4", "--out", d / "t.uff"],
        r"--set 'm_sac=0\.3,m_sac=0\.4': m_sac is given twice",
    ),
    ("study --cases 7,7", lambda d, f: ["study", "--cases", "7,7", "--out", d / "st"], r"case 7 is given twice"),
    (
        "study --versions B,B",
        lambda d, f: ["study", "--versions", "B,B", "--out", d / "st"],
        r"a version is given twice",
    ),
    (
        "simulate --noise-factor 1e-30",
        lambda d, f: ["simulate", "--noise", "--seed", "1", "--noise-factor", "1e-30", "--out", d / "t.uff"],
        r"--noise-factor 1e-30: must lie in \[1e-14, 1\)",
    ),
    *[
        (
            f"beam {old} -> {new}",
            lambda d, f, old=old, new=new: ["modes", "--model", _geometry_file(d, old, new, "beam-freefree.toml")],
            match,
        )
        for old, new, match in [
            ("length = 1.0", "length = 1e300", r"geometry\.length: 1e\+300 m lies beyond 1000 m"),
            ("elements = 40", "elements = 500", r"geometry\.elements: expected an integer in \[1, 200\], got 500"),
        ]
    ],
    (
        "identify a NaN frequency",
        lambda d, f: ["identify", _edited(f["ascii"], d / "nanf.uff", _nan_frequency)],
        r"dataset 58 number 2 has frequency nan as its abscissa value 1 of 56$",
    ),
    (
        "identify a garbled number",
        lambda d, f: ["identify", _edited(f["ascii"], d / "garbled.uff", _garbled_value)],
        r"cannot be read at dataset \d+ \(type 58, line \d+\)",
    ),
    # the fifth pass' findings (helper, 2026-12-25)
    (
        "update --out the recording",
        lambda d, f: ["update", _copy(f["binary"], d / "own.uff"), "--out", d / "own.uff"],
        r"--out '.*own\.uff' is the recording \(.*own\.uff\), which it reads: give another file",
    ),
    (
        "update --free ''",
        lambda d, f: ["update", f["binary"], "--free", "", "--out", d / "f.json"],
        r"--free '': names no parameter",
    ),
    (
        "update --free a name twice",
        lambda d, f: ["update", f["binary"], "--free", "m_sac,m_sac", "--out", d / "f.json"],
        r"--free 'm_sac,m_sac': m_sac is given twice",
    ),
    (
        "sample --start naming no parameter",
        lambda d, f: [
            "sample",
            f["binary"],
            "--start",
            _json(d / "e.json", '{"parameters": {}}'),
            "--out",
            d / "e.h5",
        ],
        r"--start .*e\.json': 'parameters' must be an object \{name: value\}, got \{\}",
    ),
]


def _out_at(out: Path, cmd: str, f: dict) -> list:
    """``cmd`` (``DATA``: the binary recording) with ``--out out``."""
    return [*cmd.replace("DATA", str(f["binary"])).split(), "--out", out]


def _copy(src: Path, dest: Path) -> Path:
    dest.write_bytes(src.read_bytes())
    return dest


def _json(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _page(folder: Path) -> Path:
    """A folder of the user's with their own index.html."""
    folder.mkdir(exist_ok=True)
    (folder / "index.html").write_text("<html>the user's page</html>\n")
    return folder


def _dangling(link: Path) -> Path:
    """A symbolic link to a path that does not exist."""
    link.symlink_to(link.parent / "nowhere" / "x")
    return link


def _edited(src: Path, dest: Path, edit) -> Path:
    """An ASCII UFF ``src`` with its lines edited by ``edit`` (a function of the list of lines)."""
    lines = src.read_bytes().split(b"\n")
    dest.write_bytes(b"\n".join(edit(lines)))
    return dest


def _datasets_58(lines: list[bytes]) -> list[int]:
    return [i for i, line in enumerate(lines) if line.strip() == b"58"]


def _nan_frequency(lines: list[bytes]) -> list[bytes]:
    """The first frequency of the second FRF (its first data line, after the 11 header records) made NaN."""
    j = _datasets_58(lines)[1] + 12
    lines[j] = b"          nan" + lines[j][13:]
    return lines


def _garbled_value(lines: list[bytes]) -> list[bytes]:
    """A value of the third FRF's data made letters."""
    j = _datasets_58(lines)[2] + 20
    lines[j] = lines[j][:5] + b"ABCDEFG" + lines[j][12:]
    return lines


def _made(path, folder: bool = False):
    """A file (or folder) of the user's at ``path``, made before the command runs."""
    path.mkdir() if folder else path.write_text("the user's\n")
    return path


@pytest.mark.parametrize(("what", "argv", "match"), FINDINGS, ids=[w for w, _, _ in FINDINGS])
def test_findings_are_one_line_errors(capsys, files, tmp_path, what, argv, match):
    """Each finding of the second pass: a one-line error naming the bad value, exit 2 (no traceback)."""
    f = {**files, **_absurd_files(tmp_path, files["data"])}
    code, err = cli(capsys, *argv(tmp_path, f))
    assert_one_line_error(code, err, match)


@pytest.mark.filterwarnings("always::UserWarning")
def test_a_band_beyond_the_data_is_used_inside_it_and_said(capsys, files):
    code, err = cli(capsys, "identify", files["binary"], *IDENTIFY, "--band", "0", "1e9")
    assert code == 0, err
    assert re.search(
        r"^bayespelvis identify: warning: --band 0 1e\+09 Hz reaches beyond the data \(0-550 Hz\): "
        r"band used 0-550 Hz$",
        err,
        re.M,
    ), err


def test_a_folder_of_the_users_is_never_written_into_and_the_packages_own_is(capsys, tmp_path, files):
    """A folder holding files the package did not write is refused before any work, whatever the files are; a
    folder it wrote (its marker) is written again (``make run`` twice)."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "index.md").write_text("the user's notes\n")
    (mine / "trace.png").write_bytes(b"the user's figure")
    for argv in (["demo", "--no-sample"], ["report", files["binary"]], ["diagnose", files["binary"]]):
        code, err = cli(capsys, *argv, "--out", mine)
        assert_one_line_error(code, err, r"holds files bayespelvis did not write \('index\.md', 'trace\.png'\)")
    assert sorted(p.name for p in mine.iterdir()) == ["index.md", "trace.png"]
    assert (mine / "index.md").read_text() == "the user's notes\n"
    ours = tmp_path / "ours"
    for _ in range(2):
        code, err = cli(capsys, "demo", "--no-sample", "--out", ours)
        assert code == 0, err
    assert (ours / OUTPUT_MARKER).is_file() and (ours / "case7_noisy.uff").is_file()
    (tmp_path / "empty").mkdir()
    assert check_report_folder(tmp_path / "empty") == tmp_path / "empty"


def test_the_users_files_are_left_as_they_were_when_a_command_is_refused(capsys, tmp_path):
    (tmp_path / "q.uff").write_text("the user's\n")
    (tmp_path / "q.uff.truth.json").mkdir()
    code, _ = cli(capsys, "simulate", "--out", tmp_path / "q.uff", "--record-truth")
    assert code == 2 and (tmp_path / "q.uff").read_text() == "the user's\n"
    (tmp_path / "s.nc").write_text("the user's\n")
    code, _ = cli(capsys, "sample", "--case", "7", "--out", tmp_path / "s.h5")
    assert code == 2 and (tmp_path / "s.nc").read_text() == "the user's\n" and not (tmp_path / "s.h5").exists()


@pytest.mark.filterwarnings("always::RuntimeWarning")  # the CLI shows numpy's warnings as one-line notices
@pytest.mark.parametrize(
    ("setting", "grid", "match"),
    [
        ("m_sac=0", "screening", r"singular or not finite .* at --set m_sac=0: check those values$"),
        ("f_k=1e308,m_sac=1e-300", "screening", r"at --set f_k=1e308,m_sac=1e-300: check those values$"),
        # the modal grid needs the poles: a sacrum of 1e-300 kg leaves modes overdamped
        ("m_sac=1e-300", "modal", r"found \d+ \(overdamped modes\?\) at --set m_sac=1e-300: check those values$"),
    ],
)
def test_values_that_break_the_matrices_are_an_error_naming_them(capsys, tmp_path, setting, grid, match):
    code, err = cli(capsys, "simulate", "--grid", grid, "--out", tmp_path / "t.uff", "--set", setting)
    lines = err.strip().splitlines()
    assert code == 2 and "Traceback" not in err and ERROR.match(lines[-1]), err
    assert re.search(match, lines[-1]), lines[-1]
    assert all(line.startswith("bayespelvis simulate: ") for line in lines)  # notices and the error, no traceback


def test_a_case_factor_set_otherwise_is_recorded_as_set(capsys, tmp_path):
    import json

    out = tmp_path / "fk.uff"
    assert main(["simulate", "--grid", "screening", "--set", "f_k=0.5", "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["case"] == 7 and summary["f_k"] == 0.5 and summary["f_c"] == 1.0  # case 7's f_c, the f_k set


@pytest.mark.filterwarnings("ignore:the fit's cost is:UserWarning")  # one free mass cannot fit case 7: said
@pytest.mark.parametrize(
    ("swap", "refused"),
    [((0, 2), True), ((0, 1), True), ((0, 0), False)],  # x and z of one point swapped, x and y; as the model
    ids=["x-z-swapped", "x-y-swapped", "as-the-model"],
)
def test_a_channel_along_another_axis_is_refused(capsys, files, tmp_path, swap, refused):
    """Two FRFs of one point written with each other's response direction: a one-line error naming the first."""
    from dataclasses import replace

    data = files["data"]
    assert [lab[-2:] for lab in data.labels[:3]] == [".x", ".y", ".z"]
    dirs = data.response_dirs.copy()
    a, b = swap
    dirs[[a, b]] = dirs[[b, a]]
    path = write_uff(tmp_path / "dirs.uff", replace(data, response_dirs=dirs))
    code, err = cli(capsys, "update", path, "--free", "m_sac", "--starts", "0")
    if refused:
        assert_one_line_error(code, err, rf"FRF '{data.labels[0]}' has response direction {dirs[0]} in the file")
    else:
        assert code == 0 and "reversed" not in err, err


def test_a_reversed_channel_is_turned_to_the_models_sign_and_said(capsys, files, tmp_path, model):
    """A sensor the file says measures along -x (its FRF of the opposite sign): the fit sees the model's +x."""
    from dataclasses import replace

    from bayespelvis.cli.recording import check_recording
    from bayespelvis.io.uff import read_uff

    data = files["data"]
    dirs, h = data.response_dirs.copy(), data.H.copy()
    dirs[0], h[0] = -dirs[0], -h[0]
    path = write_uff(tmp_path / "reversed.uff", replace(data, H=h, response_dirs=dirs))
    checked = check_recording(model, read_uff(path), "reversed.uff")
    assert any(f"sign changed to the model's: {data.labels[0]}" in n for n in checked.notes)
    assert np.allclose(checked.data.H, data.H, rtol=1e-6, atol=0)  # the file's sign undone
    assert checked.data.response_dirs[0] == data.response_dirs[0]


def test_a_reference_reversed_with_its_sensors_changes_no_sign(capsys, files, tmp_path, model):
    """Every code reversed, response and reference: the FRFs keep their sign (the two signs cancel)."""
    from dataclasses import replace

    from bayespelvis.cli.recording import check_recording
    from bayespelvis.io.uff import read_uff

    data = files["data"]
    path = write_uff(
        tmp_path / "both.uff", replace(data, response_dirs=-data.response_dirs, reference_dir=-data.reference_dir)
    )
    checked = check_recording(model, read_uff(path), "both.uff")
    assert not any("reversed" in n for n in checked.notes) and np.allclose(checked.data.H, data.H, rtol=1e-6, atol=0)
