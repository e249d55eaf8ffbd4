"""UFF 58 round trip of the 28 receptances, and clear errors for bad files."""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import Any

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


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda h: h.real + 0j, r"every imaginary part is zero"),  # an undamped model's FRFs
        (lambda h: h * 1e300, r"reaches \|H\| = .* above 1e\+100"),
        (lambda h: np.where(np.arange(h.shape[0])[:, None] == 2, 0j, h), r"is zero at every line"),
    ],
    ids=["real", "huge", "zero"],
)
def test_values_the_reader_refuses_are_not_written(tmp_path, noisy, edit, message):
    from dataclasses import replace

    with pytest.raises(DataError, match=r"^UFF file not written: '.*w\.uff': .*" + message):
        write_uff(tmp_path / "w.uff", replace(noisy, H=edit(noisy.H)))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("cause", "raised", "message"),
    [
        (KeyboardInterrupt(), KeyboardInterrupt, None),
        (
            ValueError("bad field"),
            DataError,
            r"'w\.uff' cannot be written: pyuff: Error writing data-set #58 \(bad field\)",
        ),
    ],
    ids=["ctrl-c", "failure"],
)
def test_a_write_that_pyuff_fails_leaves_no_file(tmp_path, noisy, monkeypatch, cause, raised, message):
    import pyuff

    def failing(self, sets, mode="add"):  # pyuff's bare except turns any error, Ctrl-C too, into Exception
        try:
            raise cause
        except BaseException:
            raise Exception("Error writing data-set #58")  # noqa: B904 (pyuff's own form)

    monkeypatch.setattr(pyuff.UFF, "write_sets", failing)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(raised, match=message):
        write_uff("w.uff", noisy)
    assert list(tmp_path.iterdir()) == []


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


# Units: the same FRFs written in other units must read back as the SI ones, with one warning naming the conversion.

G0 = 9.80665  # standard gravity, m/s^2 (3rd CGPM, 1901): one "g"
LBF = 0.45359237 * G0  # the pound-force, N (international pound, 1959)
UNIT_RTOL = 1e-12  # values scaled by a unit factor and back: a few ulp
SHARED_SAMPLE = Path(__file__).parents[3] / "shared" / "realdata" / "pyuff-meas-point" / "Sample_UFF58_ascii.uff"
MM_N = {"units_code": 9, "units_description": "mm N", "temp_mode": 1, "length": 1000.0, "force": 1.0}
BG = {"units_code": 2, "units_description": "BG", "temp_mode": 1, "length": 3.28083989501312334}
BG |= {"force": 0.224808943099710480}  # the spec's foot and pound-force factors


def _oscillator(kind: str) -> FRFData:
    """Two FRFs of a 1-dof oscillator (1e6 N/m, 1 kg, 1 % damping, 159 Hz) over 1-400 Hz, g= 1 % of the peak."""
    f = np.linspace(1.0, 400.0, 50)
    w = 2 * np.pi * f
    h = 1.0 / (1e6 - w**2 + 2j * 0.01 * 1e3 * w)
    h = h * (1j * w) ** {"receptance": 0, "mobility": 1, "accelerance": 2}[kind]
    return FRFData(
        frequency_hz=f,
        H=np.vstack([h, 0.5 * h]),
        kind=kind,
        labels=("p1.x", "p2.y"),
        response_nodes=np.array([1, 2]),
        response_dirs=np.array([1, 2]),
        reference_node=1,
        reference_dir=1,
        noise_g=0.01 * float(np.max(np.abs(h))),
    )


def _write_edited(path: Path, data: FRFData, edit: dict[str, Any]) -> Path:
    """``data`` written by write_uff, then rewritten by pyuff in other units.

    ``edit``: the labels ``abscissa``, ``ordinate``, ``denominator``; ``h`` (file value of 1 SI unit of the FRF,
    for the values and g=) and ``x`` (file value of 1 Hz); ``exps`` (unit exponents, ``{"ordinate_len": 1}``);
    ``units`` (datasets 164, first in the file); ``only`` (the datasets 58 edited, from 0); ``g`` (False: no g=).
    """
    import pyuff

    write_uff(path, data)
    sets = pyuff.UFF(str(path)).read_sets()
    frfs = [s for s in sets if s["type"] == 58]
    for i, s in enumerate(frfs):
        s["id3"] = f"g={data.noise_g * edit.get('h', 1.0)!r}" if edit.get("g", True) else "NONE"
        if i not in edit.get("only", range(len(frfs))):
            continue
        for key, axis in (("abscissa", "abscissa"), ("ordinate", "ordinate"), ("denominator", "orddenom")):
            if key in edit:
                s[f"{axis}_axis_units_lab"] = edit[key]
        s["data"] = s["data"] * edit.get("h", 1.0)
        s["x"] = s["x"] * edit.get("x", 1.0)
        for key, value in edit.get("exps", {}).items():
            s[f"{key}_unit_exp"] = value
    units = [pyuff.prepare_164(temp=1.0, temp_offset=273.15, **u) for u in edit.get("units", [])]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)
        pyuff.UFF(str(path)).write_sets([*units, *sets], mode="overwrite")
    return path


def _read_with_warnings(path: Path) -> tuple[FRFData, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        data = read_uff(path)
    return data, [str(w.message) for w in caught if issubclass(w.category, UserWarning)]


NONE = {"ordinate": "NONE", "denominator": "NONE"}
LENGTH_OVER_FORCE = {"ordinate_len": 1, "orddenom_force": 1}  # the unit exponents of an FRF over force


@pytest.mark.parametrize(
    ("kind", "edit", "warning"),
    [
        pytest.param("receptance", {}, None, id="SI"),
        pytest.param(
            "receptance", {"ordinate": "mm", "h": 1e3}, r"FRFs in mm/N \(x 0\.001\) converted to m/N$", id="mm"
        ),
        pytest.param("accelerance", {"ordinate": "g", "h": 1 / G0}, r"FRFs in g/N \(x 9\.80665\) converted", id="g"),
        pytest.param(
            "accelerance", {"denominator": "lbf", "h": LBF}, r"FRFs in \(m/s\^2\)/lbf \(x 0\.224809\) conv", id="lbf"
        ),
        pytest.param(
            "mobility", {"ordinate": "mm/sec", "h": 1e3}, r"FRFs in \(mm/sec\)/N \(x 0\.001\) converted to \(m/s\)/N$"
        ),
        pytest.param(
            "receptance",
            {"ordinate": "IN", "denominator": "LBF", "h": LBF / 0.0254},
            r"FRFs in IN/LBF \(x 0\.00571015\) converted to m/N$",
            id="IN/LBF",
        ),
        pytest.param("receptance", {"abscissa": "kHz", "x": 1e-3}, r": frequency in kHz \(x 1000\) to Hz$", id="kHz"),
        pytest.param(
            "receptance", {"abscissa": "rad/s", "x": 2 * np.pi}, r": frequency in rad/s \(x 0\.159155\) to Hz$"
        ),
        pytest.param("receptance", {"abscissa": "rpm", "x": 60.0}, r": frequency in rpm \(x 0\.0166667\) to Hz$"),
        pytest.param(
            "receptance",
            {"ordinate": "mm/N", "denominator": "NONE", "h": 1e3},
            r"FRFs in mm/N \(x 0\.001\) converted",
            id="whole-unit-mm/N",
        ),
        pytest.param(  # the SI FRF unit spelt whole: no FRF conversion
            "accelerance",
            {"ordinate": "(m/s^2)/N", "denominator": "NONE", "abscissa": "KHZ", "x": 1e-3},
            r": frequency in KHZ \(x 1000\) to Hz$",
            id="whole-unit-SI-and-KHZ",
        ),
        pytest.param(
            "receptance",
            {**NONE, "units": [MM_N], "exps": LENGTH_OVER_FORCE, "h": 1e3},
            r"FRFs in units system 'mm N' of dataset 164 \(length factor 1000, force 1\) \(x 0\.001\) converted",
            id="164-mm-N",
        ),
        pytest.param(
            "receptance",
            {**NONE, "units": [BG], "exps": LENGTH_OVER_FORCE, "h": LBF / 0.3048},
            r"FRFs in units system 'BG' of dataset 164 \(length factor 3\.28084, force 0\.224809\) \(x 0\.0685218\)",
            id="164-ft-lbf",
        ),
        pytest.param(
            "receptance",
            {"ordinate": "mm", "units": [MM_N], "h": 1e3},
            r"FRFs in mm/N \(x 0\.001\) converted",
            id="164-agreeing-labels",
        ),
        pytest.param(
            "receptance",
            {"ordinate": "ft", "denominator": "NONE", "units": [BG], "h": LBF / 0.3048},
            r"FRFs in ft/N \(the unlabelled part in units system 'BG' of dataset 164\) \(x 0\.0685218\) converted",
            id="164-an-unlabelled-force",
        ),
        pytest.param(
            "receptance", {**NONE, "units": [{**MM_N, "length": 1.0, "units_code": 1}]}, None, id="164-SI-no-exponents"
        ),
        pytest.param(
            "receptance",
            {**NONE, "units": [MM_N], "h": 1e3},
            r"FRFs in units system 'mm N' of dataset 164 \(length factor 1000, force 1\) \(x 0\.001\) converted",
            id="164-mm-N-exponents-implied",
        ),
    ],
)
def test_frfs_in_other_units_read_back_as_the_si_ones(tmp_path, kind, edit, warning):
    truth = _oscillator(kind)
    back, caught = _read_with_warnings(_write_edited(tmp_path / "u.uff", truth, edit))
    assert_allclose(back.H, truth.H, rtol=UNIT_RTOL, atol=0)
    assert_allclose(back.frequency_hz, truth.frequency_hz, rtol=UNIT_RTOL, atol=0)
    assert back.noise_g is not None and truth.noise_g is not None
    assert_allclose(back.noise_g, truth.noise_g, rtol=UNIT_RTOL)
    if warning is None:
        assert caught == [] and "units" not in back.meta
    else:
        assert len(caught) == 1 and re.search(warning, caught[0]), caught
        assert "\n" not in caught[0] and back.meta["units"].startswith("FRF ")


@pytest.mark.parametrize(
    ("kind", "ordinate", "si_value"),
    [
        ("accelerance", "m/s2", 1.0),
        ("accelerance", "m/s**2", 1.0),
        ("accelerance", "m/sec^2", 1.0),
        ("accelerance", "M/S²", 1.0),
        ("accelerance", "G", G0),
        ("accelerance", "mm/s^2", 1e-3),
        ("accelerance", "g/N", G0),
        ("accelerance", "m/s^2/N", 1.0),
        ("mobility", "m/sec", 1.0),
        ("mobility", "(in/s)/lbf", 0.0254 / LBF),
        ("receptance", "µm", 1e-6),
        ("receptance", "μm", 1e-6),
        ("receptance", "micron", 1e-6),
        ("receptance", "cm", 1e-2),
        ("receptance", "ft", 0.3048),
    ],
)
def test_unit_label_spellings(tmp_path, kind, ordinate, si_value):
    """Each spelling of a response unit (the force N unless the label has one): values scaled by 1 / its SI value."""
    truth = _oscillator(kind)
    edit = {"ordinate": ordinate, "h": 1 / si_value}
    if "/N" in ordinate or "lbf" in ordinate:
        edit["denominator"] = "NONE"
    back, caught = _read_with_warnings(_write_edited(tmp_path / "u.uff", truth, edit))
    assert_allclose(back.H, truth.H, rtol=UNIT_RTOL, atol=0)
    assert len(caught) == (0 if si_value == 1.0 else 1), caught


@pytest.mark.parametrize(
    ("kind", "edit", "message"),
    [
        pytest.param(
            "receptance", {"ordinate": "furlong"}, r"number 1 \('p1\.x'\) has ordinate unit 'furlong'; expected m, mm,"
        ),
        pytest.param("receptance", {"denominator": "kgf"}, r"has ordinate denominator unit 'kgf'; expected a force: N"),
        pytest.param(
            "accelerance",
            {"ordinate": "m"},
            r"has ordinate type 12 \(acceleration\) but ordinate unit 'm' \(a unit of displacement\)",
            id="type-12-in-m",
        ),
        pytest.param(
            "receptance",
            {"ordinate": "g"},
            r"has ordinate type 8 \(displacement\) but ordinate unit 'g' \(a unit of acceleration\)",
            id="type-8-in-g",
        ),
        pytest.param(
            "receptance", {"ordinate": "mm/N", "denominator": "lbf"}, r"'mm/N' over denominator unit 'lbf': two forces"
        ),
        pytest.param("receptance", {"abscissa": "Mhz?"}, r"has frequency unit 'Mhz\?'; expected Hz, kHz, rad/s"),
        pytest.param(
            "receptance",
            {**NONE, "units": [MM_N], "exps": {"ordinate_len": 1}},
            r"has unit exponents length 1/0, force 0/0 \(ordinate/denominator\): not a length over a force",
            id="164-exponents-of-a-length",
        ),
        pytest.param(
            "receptance",
            {**NONE, "units": [MM_N], "exps": {"ordinate_len": 120, "orddenom_len": 119, "orddenom_force": 1}},
            r"has unit exponents length 120/119, force 0/1 \(ordinate/denominator\): beyond \+-3",
            id="164-exponents-that-overflow",
        ),
        pytest.param(
            "receptance",
            {"units": [{**MM_N, "length": 0.0}]},
            r"164 'mm N' has length factor 0\.0 and force factor 1\.0",
        ),
        pytest.param(
            "receptance", {"units": [MM_N, BG]}, r"units datasets 164 disagree: 'mm N' \(length 1000, force 1\), 'BG'"
        ),
    ],
)
def test_bad_units_are_refused_naming_the_value(tmp_path, kind, edit, message):
    f = _write_edited(tmp_path / "u.uff", _oscillator(kind), edit)
    with pytest.raises(DataError, match=message) as info:
        read_uff(f)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("edit", "warning"),
    [
        ({"ordinate": "mm", "h": 1e3}, r"FRFs in mm/N \(x 0\.001; 1 of 2 datasets 58\) converted to m/N$"),
        ({"abscissa": "kHz", "x": 1e-3}, r"frequency in kHz \(x 1000; 1 of 2 datasets 58\) to Hz$"),
    ],
    ids=["frf", "frequency"],
)
def test_mixed_units_are_converted_per_dataset(tmp_path, edit, warning):
    truth = _oscillator("receptance")
    f = _write_edited(tmp_path / "u.uff", truth, {**edit, "only": [0], "g": False})
    back, caught = _read_with_warnings(f)
    assert_allclose(back.H, truth.H, rtol=UNIT_RTOL, atol=0)
    assert_allclose(back.frequency_hz, truth.frequency_hz, rtol=UNIT_RTOL, atol=0)
    assert len(caught) == 1 and re.search(warning, caught[0]), caught


def test_a_noise_amplitude_over_datasets_in_different_units_is_refused(tmp_path):
    f = _write_edited(tmp_path / "u.uff", _oscillator("receptance"), {"ordinate": "mm", "h": 1e3, "only": [0]})
    with pytest.raises(DataError, match=r"g=\S+ cannot be converted to SI: .* different units \(m/N, mm/N\)"):
        read_uff(f)


def test_labels_win_over_a_contradicting_dataset_164_with_a_warning(tmp_path):
    truth = _oscillator("receptance")  # labels m / N / Hz, values in SI, under a dataset 164 of mm and N
    back, caught = _read_with_warnings(_write_edited(tmp_path / "u.uff", truth, {"units": [MM_N]}))
    assert_allclose(back.H, truth.H, rtol=0, atol=0)
    assert len(caught) == 1, caught
    assert re.search(
        r"the unit labels \(m/N\) disagree with the units system 'mm N' of dataset 164 .* labels are used$", caught[0]
    )


@pytest.mark.parametrize("kind", ["receptance", "mobility", "accelerance"])
@pytest.mark.parametrize("binary", [True, False], ids=["58b", "58"])
def test_files_this_package_writes_read_back_without_a_warning(tmp_path, kind, binary):
    truth = _oscillator(kind)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        back = read_uff(write_uff(tmp_path / "d.uff", truth, binary=binary))
    assert "units" not in back.meta and back.kind == kind
    assert_allclose(back.H, truth.H, rtol=1e-10)


def test_the_shared_time_series_sample_is_still_refused_as_not_an_frf():
    if not SHARED_SAMPLE.is_file():
        pytest.skip(f"{SHARED_SAMPLE} is not on this machine")
    with pytest.raises(DataError, match=r"number 1 \('Mic 01\.0Scalar'\) has function type 1 \(time response\), not 4"):
        read_uff(SHARED_SAMPLE)
