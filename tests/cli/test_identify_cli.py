"""``bayespelvis identify``: the modal table of a UFF file, JSON conventions, and one-line errors."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import pyuff
from numpy.testing import assert_allclose

from bayespelvis.cli.main import main
from bayespelvis.io.uff import write_uff
from tests.identify.conftest import modal_system

MODES = [40.0, 95.0, 180.0]


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture
def uff_file(tmp_path):
    data, poles, _ = modal_system(np.linspace(0.0, 250.0, 1001), MODES, [0.01, 0.02, 0.01], n_out=4, kind="mobility")
    return write_uff(tmp_path / "sys.uff", data), poles


_RFP_SINGULAR = pytest.mark.xfail(
    strict=False,
    reason=(
        "noise-free FRFs above their order make RFP's normal matrix exactly singular on some CPUs"
        " (LinAlgError on the machine of 2026-12-24; the outlier finding relies on that error)"
    ),
)


@pytest.mark.parametrize("method", ["polymax", pytest.param("rfp", marks=_RFP_SINGULAR), "poleres"])
def test_identify_json(capsys, uff_file, method):
    path, poles = uff_file
    code, out, _ = run(capsys, "identify", str(path), "--method", method, "--order-max", "20", "--json")
    assert code == 0
    obj = json.loads(out)
    assert obj["method"] == method and obj["kind"] == "mobility" and obj["band_hz"] == [0.0, 250.0]
    assert_allclose([m["frequency_hz"] for m in obj["modes"]], poles.imag / (2 * np.pi), rtol=1e-6)
    assert_allclose([m["damping_ratio"] for m in obj["modes"]], -poles.real / np.abs(poles), rtol=1e-4)
    m = obj["modes"][0]
    assert {"mode_shape_re", "mode_shape_im", "std_frequency_hz", "std_damping_ratio"} <= set(m)
    assert len(m["mode_shape_re"]) == 4 and isinstance(obj["warnings"], list)
    assert [w["message"] for w in obj["warnings_detail"]] == obj["warnings"]


def test_identify_table_and_plot(capsys, uff_file, tmp_path):
    path, _ = uff_file
    png = tmp_path / "stab.png"
    code, out, _ = run(capsys, "identify", str(path), "--band", "20", "250", "--order-max", "20", "--plot", str(png))
    assert code == 0
    lines = out.splitlines()
    assert lines[0].startswith("polymax: 3 modes from") and "band 20-250 Hz" in lines[0]
    assert [float(x.split()[1]) for x in lines[2:]] == pytest.approx(MODES, rel=1e-3)
    assert png.stat().st_size > 10_000


def _write_raw(path, x, y):
    uff = pyuff.UFF(str(path))
    s = pyuff.prepare_58(
        binary=0,
        func_type=4,
        rsp_node=1,
        rsp_dir=1,
        ref_node=1,
        ref_dir=1,
        data=y,
        x=x,
        abscissa_spacing=0,
        abscissa_spec_data_type=18,
        ordinate_spec_data_type=8,
        orddenom_spec_data_type=13,
        id1="raw",
        rsp_ent_name="x",
        ref_ent_name="x",
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)
        uff.write_sets([s], mode="overwrite")
    return path


BAD = [
    ("missing", r"UFF file '.*nothing\.uff' does not exist"),
    ("garbage", r"cannot be read|holds no dataset 58"),
    ("nan", r"has a NaN or infinite value at 2\.0 Hz"),
    ("nonmonotonic", r"frequency axis is not strictly increasing: 2\.0 Hz then 1\.0 Hz"),
    ("band", r"--band 600 700: outside the data \(0-250 Hz\)"),
]


@pytest.mark.parametrize(("what", "match"), BAD)
def test_identify_errors_are_one_line(capsys, tmp_path, uff_file, what, match):
    args = []
    if what == "missing":
        f = tmp_path / "nothing.uff"
    elif what == "garbage":
        f = tmp_path / "garbage.uff"
        f.write_text("this is not a universal file\n" * 3)
    elif what == "nan":
        f = _write_raw(tmp_path / "nan.uff", np.arange(8.0), np.ones(8, dtype=complex))
        text = f.read_text().replace("  2.00000e+00   1.00000000000e+00", "  2.00000e+00                 nan")
        f.write_text(text)
    elif what == "nonmonotonic":
        f = _write_raw(tmp_path / "mono.uff", np.array([0.0, 2.0, 1.0, 3.0, 4, 5, 6, 7]), np.ones(8, dtype=complex))
    else:
        f = uff_file[0]
        args = ["--band", "600", "700"]
    code, _, err = run(capsys, "identify", str(f), *args)
    assert code == 2
    assert err.startswith("bayespelvis identify: error: ") and err.count("\n") == 1
    assert __import__("re").search(match, err), err


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--order-max", "1"], r"--order-max 1: must lie in \[2, 200\]"),
        (["--order-min", "30", "--order-max", "20"], r"--order-min 30: must lie in 1\.\.--order-max \(20\)"),
        (["--band", "100", "50"], r"--band 100 50: lower edge must be below upper edge"),
        (["--add-modes", "-1"], r"--add-modes -1: must lie in \[0, 20\]"),
        (["--partner", "both"], r"argument --partner: invalid choice: 'both'"),
        (["--method", "ssi"], r"argument --method: invalid choice: 'ssi'"),
    ],
)
def test_identify_rejects_bad_options(capsys, uff_file, args, match):
    try:
        code, _, err = run(capsys, "identify", str(uff_file[0]), *args)
    except SystemExit as exc:  # argparse's own exit with 2
        code, err = int(exc.code or 0), capsys.readouterr().err
    assert code == 2
    assert __import__("re").search(match, err), err
