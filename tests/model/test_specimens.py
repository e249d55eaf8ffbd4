"""Specimens: drawn away from the book values, but not where the model file declares a value known."""

from __future__ import annotations

import numpy as np

from bayespelvis.model.assembly import build_model
from bayespelvis.model.spec import load_model
from bayespelvis.model.specimens import DEFAULT_SPREAD, draw_specimen, specimen_parameters


def test_a_specimen_keeps_the_parameters_the_model_file_fixes():
    """beam-ruler.toml fixes its soft support (k_suspension): no version frees it, so a specimen keeps it."""
    model = build_model(load_model("beam-ruler.toml"))
    assert [p.name for p in model.spec.parameters if p.fixed] == ["k_suspension"]
    assert "k_suspension" not in specimen_parameters(model)
    theta = draw_specimen(model, np.random.default_rng(2))
    nominal = model.parameters.nominal
    i = model.parameters.names.index("k_suspension")
    assert theta[i] == nominal[i]
    drawn = model.parameters.indices(specimen_parameters(model))
    assert np.all(np.abs(theta[drawn] / nominal[drawn] - 1) <= DEFAULT_SPREAD) and np.all(
        theta[drawn] != nominal[drawn]
    )
