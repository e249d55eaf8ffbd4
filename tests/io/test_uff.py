"""UFF 58 round trip of the 28 receptances, and clear errors for bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from bayespelvis.errors import DataError
from bayespelvis.frf.data import FRFData, simulate
from bayespelvis.io.uff import read_uff, write_uff
from bayespelvis.model.cases import CASES

REALDATA = Path(__file__).parents[2] / "tests" / "data"


@pytest.fixture
def noisy(model):
    return simulate(
        model,
        CASES[7].theta(model),
        "updating",
        noise=True,
        rng=np.random.default_rng(3),
        meta={"case": 7, "f_k": 1.0, "f_c": 1.0, "seed": 3},
    )


def test_binary_round_trip_is_exact(tmp_path, noisy, model):
    path = write_uff(tmp_path / "d.uff", noisy)
    back = read_uff(path)
    assert_array_equal(back.H, noisy.H)
    assert_array_equal(back.frequency_hz, noisy.frequency_hz)
    assert back.labels == noisy.labels
    assert back.kind == "receptance"
    assert back.noise_g == noisy.noise_g
    assert back.meta["case"] == 7 and back.meta["seed"] == 3 and back.meta["grid"] == "updating"
    assert_array_equal(back.response_nodes, noisy.response_nodes)
    assert_array_equal(back.response_dirs, noisy.response_dirs)
    assert back.reference_node == model.drive.node and back.reference_dir == 1
    for node, xyz in noisy.node_coordinates.items():
        assert_array_equal(back.node_coordinates[node], xyz)
    # the drive point measures along the oblique drive direction: its frame's x axis
    assert_allclose(back.node_directions[model.drive.node][0], model.drive.direction, rtol=0, atol=1e-15)
    assert not (tmp_path / "d.uff.part").exists()


def test_ascii_round_trip_to_12_digits(tmp_path, noisy):
    back = read_uff(write_uff(tmp_path / "a.uff", noisy, binary=False))
    assert_allclose(back.H, noisy.H, rtol=1e-10)


def test_directions_and_coordinates_describe_the_channels(noisy, model):
    # response direction 1-3 along global x, y, z of each measurement point; the drive FRF is the drive point
    for c, node, d in zip(model.outputs[:-1], noisy.response_nodes, noisy.response_dirs, strict=False):
        assert_allclose(noisy.node_directions[node][d - 1], c.direction)
        assert_allclose(noisy.node_coordinates[node], c.point)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", r"holds no dataset 58"),
        (b"    -1\n    58\ngarbage\n    -1\n", r"cannot be read"),
    ],
    ids=["empty", "garbage"],
)
def test_unreadable_files(tmp_path, content, message):
    f = tmp_path / "bad.uff"
    f.write_bytes(content)
    with pytest.raises(DataError, match=message):
        read_uff(f)


def test_missing_file():
    with pytest.raises(DataError, match=r"UFF file '/no/such\.uff' does not exist"):
        read_uff("/no/such.uff")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"frequency_hz": np.array([0.0, 2.0, 1.0])},
            r"frequency axis is not strictly increasing: 2\.0 Hz then 1\.0 Hz",
        ),
        ({"frequency_hz": np.array([])}, r"frequency axis must be a non-empty 1-d array"),
        ({"H": np.array([[1.0, np.nan, 1.0]])}, r"FRF 0 has a NaN or infinite value at 1\.0 Hz"),
        ({"H": np.ones((2, 4))}, r"FRFs have shape \(2, 4\), expected \(n_out, 3\)"),
        ({"kind": "inertance"}, r"FRF kind 'inertance' must be one of"),
    ],
)
def test_bad_frf_data(kwargs, message):
    base = {"frequency_hz": np.array([0.0, 1.0, 2.0]), "H": np.ones((1, 3))}
    base.update(kwargs)
    with pytest.raises(DataError, match=message):
        FRFData(**base)


def test_band_outside_the_data(noisy):
    with pytest.raises(DataError, match=r"band \[600\.0, 700\.0\] Hz is outside the data \(0\.0-550\.0 Hz\)"):
        noisy.band(600.0, 700.0)
    assert noisy.band(100, 200).frequency_hz.tolist() == list(np.arange(100.0, 201.0, 10.0))


def test_kind_conversion(noisy):
    acc = noisy.as_kind("accelerance")
    assert_allclose(acc.H, -(noisy.omega**2) * noisy.H)
    back = acc.as_kind("receptance")
    assert back.frequency_hz[0] == 10.0  # 0 Hz dropped when dividing by j omega
    assert_allclose(back.H, noisy.H[:, 1:], rtol=1e-12)


def test_a_truncated_last_dataset_is_an_error_not_dropped(tmp_path, noisy):
    raw = write_uff(tmp_path / "d.uff", noisy).read_bytes()
    cut = tmp_path / "cut.uff"
    cut.write_bytes(raw[: raw.rfind(b"    -1") - 100])  # inside the values of the 28th FRF
    with pytest.raises(DataError, match=r"is truncated: its last dataset \(from byte \d+ of \d+\) has no closing"):
        read_uff(cut)
    whole = raw[: raw.rfind(b"    -1", 0, raw.rfind(b"    -1"))]  # 27 whole datasets, the 28th cut off
    cut.write_bytes(whole)
    with pytest.raises(DataError, match=r"holds 27 FRFs where its ID line declares n_frf=28"):
        read_uff(cut)


@pytest.mark.parametrize("value", ["abc", "inf", "1e300", "nan", "-1", "0"])
def test_a_bad_noise_amplitude_is_an_error_naming_it(tmp_path, noisy, value):
    f = write_uff(tmp_path / "d.uff", noisy)
    f.write_bytes(f.read_bytes().replace(f"g={noisy.noise_g!r}".encode(), f"g={value}".encode()))
    reason = r"(on the ID line is not a number|must be a positive finite number|is not below the largest \|H\|)"
    with pytest.raises(DataError, match=rf"noise amplitude g={value} {reason}"):
        read_uff(f)


def test_an_unknown_abscissa_type_is_read_as_frequency_with_a_warning(tmp_path, noisy):
    import pyuff

    f = write_uff(tmp_path / "d.uff", noisy)
    sets = pyuff.UFF(str(f)).read_sets()
    for s in sets:
        if s["type"] == 58:
            s["abscissa_spec_data_type"] = 0
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)
        pyuff.UFF(str(f)).write_sets(sets, mode="overwrite")
    with pytest.warns(UserWarning, match=r"abscissa type 0 \(unknown\) taken as frequency in Hz \(28 of 28 datasets"):
        back = read_uff(f)
    assert_array_equal(back.H, noisy.H)


def test_files_without_a_count_or_g_still_read(tmp_path, noisy):
    """Files of other programs carry neither n_frf= nor g=."""
    f = write_uff(tmp_path / "d.uff", noisy)
    raw = f.read_bytes().replace(b" n_frf=28", b"").replace(f"g={noisy.noise_g!r} ".encode(), b"")
    f.write_bytes(raw)
    back = read_uff(f)
    assert back.noise_g is None and back.H.shape == (28, 56)
