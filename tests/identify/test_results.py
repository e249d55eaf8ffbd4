"""Result objects: a warning is its text plus structured fields."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from bayespelvis.errors import ParameterError
from bayespelvis.identify.results import ModeWarning


def test_a_mode_warning_is_its_text_with_fields_that_name_the_modes():
    w = ModeWarning("polymax: modes at 280.5 and 283.5 Hz had merged", "merged", (280.5, 283.5), (275.7, 287.2))
    assert "had merged" in w and json.dumps([w]) == json.dumps([str(w)])
    poles = 2 * np.pi * np.array([-0.01 + 270.0j, -0.01 + 280.52j, -0.01 + 283.46j])
    named = w.with_modes(poles)
    assert named.modes == (2, 3) and named.kind == "merged" and named.band_hz == (275.7, 287.2)
    assert named.as_dict()["modes"] == [2, 3]
    again = pickle.loads(pickle.dumps(named))
    assert again == named and again.modes == (2, 3)
    # a frequency with no mode within 0.5 % names none; a CMIF peak ("missing") never names one
    assert ModeWarning("x", "fit_error", (300.0,)).with_modes(poles).modes == ()
    assert ModeWarning("x", "missing", (280.5,)).with_modes(poles).modes == ()
    assert ModeWarning.of("plain text").kind == "other"


def test_a_mode_warning_of_an_unknown_kind_is_refused():
    with pytest.raises(ParameterError, match=r"warning kind 'oops' must be one of"):
        ModeWarning("text", "oops")
