"""Shared fixtures: the default model, the reference data, seeded generators."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bayespelvis.model.assembly import PelvisModel, default_model

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def model() -> PelvisModel:
    return default_model()


@pytest.fixture(scope="session")
def reference() -> dict[str, Any]:
    """Independent implementation's values (tests/data/modal-reference.json)."""
    return json.loads((DATA / "modal-reference.json").read_text())


@pytest.fixture(scope="session")
def paper_tables() -> dict[str, Any]:
    from bayespelvis.model.paper import paper_tables as tables

    return tables()


@pytest.fixture(scope="session")
def geometry_json() -> dict[str, Any]:
    return json.loads((DATA / "pelvis-geometry.json").read_text())


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(42)


def specimen(model: PelvisModel, case: int, seed: int, spread: float = 0.15) -> np.ndarray:
    """The truth of a synthetic test: case ``case``'s factors on a specimen drawn +-``spread`` about the nominal."""
    from bayespelvis.model.cases import get_case
    from bayespelvis.model.specimens import draw_specimen

    return get_case(case).theta(model, draw_specimen(model, np.random.default_rng(seed), spread))


def reference_case(reference: dict[str, Any], case: int) -> dict[str, Any]:
    return next(c for c in reference["cases"] if c["case"] == case)
