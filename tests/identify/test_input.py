"""Input checks of the estimators: one clear error per bad condition, naming the value."""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.identify import polymax, rfp
from bayespelvis.identify._input import check_orders, prepare

F = np.linspace(0.0, 100.0, 201)
H = np.ones((3, 201), dtype=complex)

BAD_DATA = [
    ((np.array([]), np.ones((3, 0))), r"non-empty 1-d array"),
    ((np.r_[0.0, 2.0, 1.0], np.ones((1, 3))), r"not strictly increasing: 2.0 Hz then 1.0 Hz"),
    ((np.r_[0.0, np.nan, 1.0], np.ones((1, 3))), r"1 non-finite values"),
    ((np.r_[-1.0, 0.0, 1.0], np.ones((1, 3))), r"starts below 0 Hz: -1.0"),
    ((F, np.ones((3, 200))), r"FRFs have shape \(3, 200\), expected \(n_out, 201\)"),
    ((F, np.where(np.arange(201) == 7, np.nan, 1.0)[None, :] * np.ones((2, 1))), r"NaN or infinite value at 3.5 Hz"),
    ("not data", r"FRFData or a \(frequency_hz, H\) pair"),
]


@pytest.mark.parametrize(("data", "match"), BAD_DATA)
def test_prepare_rejects_bad_data(data, match):
    with pytest.raises(DataError, match=match):
        prepare(data)


BAD_BANDS = [
    ((200.0, 300.0), r"band \[200.0, 300.0\] Hz is outside the data \(0.0-100.0 Hz\)"),
    ((50.0, 40.0), r"lower edge must be below upper edge"),
    ((10.0, 11.0), r"holds 3 lines of the data, at least 8 needed"),
    ((np.nan, 20.0), r"must be finite"),
]


@pytest.mark.parametrize(("band", "match"), BAD_BANDS)
def test_prepare_rejects_bad_bands(band, match):
    with pytest.raises(DataError, match=match):
        prepare((F, H), band)


def test_prepare_keeps_the_band_and_kind():
    b = prepare((F, H), (10.0, 20.0), kind="mobility")
    assert b.frequency_hz[0] == 10.0 and b.frequency_hz[-1] == 20.0
    assert b.H.shape == (3, 1, 21) and b.power == 1


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((0, 10), r"order_min 0: must be >= 1"),
        ((5, 4), r"order_max 4: must be >= order_min 5"),
        ((2, 10, 0), r"step 0"),
    ],
)
def test_check_orders(args, match):
    with pytest.raises(ParameterError, match=match):
        check_orders(*args)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"weighting": "loud"}, r"weighting 'loud' must be one of"),
        ({"weighting": np.ones(5)}, r"weights have shape \(5,\)"),
        ({"subbands": "some"}, r"subbands 'some' must be 'auto', None"),
        ({"subbands": [(50.0, 500.0)]}, r"must lie inside the band"),
        ({"lsfd_partner": "other"}, r"lsfd_partner 'other' must be one of"),
        ({"noise_compensation": -1.0}, r"noise_compensation -1.0"),
        ({"add_modes": -1}, r"add_modes -1: must be an integer >= 0"),
        ({"sigma": 0.0}, r"sigma 0.0: must be positive"),
        ({"residuals": ("middle",)}, r"residual terms \['middle'\] must be 'lower' or 'upper'"),
        ({"order_maxx": 20}, r"unknown option 'order_maxx'; the options are \["),
    ],
)
def test_estimator_options_are_checked(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        polymax((F, H), order_max=4, **kwargs)


def test_rfp_rejects_bad_orders():
    with pytest.raises(ParameterError, match="order_min 0"):
        rfp((F, H), order_max=4, order_min=0)
