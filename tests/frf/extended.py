"""Models beyond the paper's for the route tests: the example files and a small resonator model.

Each comes with an off-nominal parameter vector (case 7's factors, the 18 physical parameters
scaled asymmetrically by 0.95-1.05, the added parameters away from their nominal values).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bayespelvis.model.assembly import PelvisModel, build_model, default_model
from bayespelvis.model.cases import CASES
from bayespelvis.model.paper import PAPER_PARAMETERS_18
from bayespelvis.model.spec import load_model

MODELS = Path(__file__).parents[2] / "models"
#: Names of the models of :func:`extended_model`.
MODEL_NAMES = ("paper", "sensors", "delay", "resonator")
#: The file of the resonator model: a mass tuned to 120 Hz on a spring-dashpot at a sacrum point.
RESONATOR = (
    '[model]\nextends = "pelvis.toml"\nname = "pelvis-resonator"\nf_max_hz = 550.0\n'
    '[parameters.m_r]\nvalue = 0.05\nunit = "kg"\n[parameters.f_r]\nvalue = 120.0\nunit = "Hz"\n'
    '[parameters.z_r]\nvalue = 0.05\nunit = "1"\n'
    '[[terms]]\nlaw = "resonator"\nmass = "m_r"\nfrequency = "f_r"\ndamping = "z_r"\npoint = "sacrum.p2"\n'
    "direction = [0.0, 0.6, 0.8]\n"
)
_ADDED = {"m_sensor": 0.004, "tau": 2.0e-4, "m_r": 0.04, "f_r": 131.0, "z_r": 0.03}


def extended_model(name: str, directory: Path) -> PelvisModel:
    """The paper's model, ``models/pelvis-sensors.toml``, ``models/pelvis-delay.toml`` or the resonator model.

    ``directory`` receives the resonator's model file.
    """
    if name == "paper":
        return default_model()
    if name == "resonator":
        f = directory / "pelvis-resonator.toml"
        f.write_text(RESONATOR)
        return build_model(load_model(f))
    return build_model(load_model(MODELS / f"pelvis-{name}.toml"))


def models_by_name(tmp_path_factory: pytest.TempPathFactory) -> dict[str, PelvisModel]:
    """The models of :data:`MODEL_NAMES` by name; a test module makes it a fixture,
    ``extended = pytest.fixture(scope="module")(models_by_name)``."""
    d = tmp_path_factory.mktemp("models")
    return {name: extended_model(name, d) for name in MODEL_NAMES}


def off_nominal(model: PelvisModel, case: int = 7) -> np.ndarray:
    """Case ``case``'s factors, the paper's 18 physical parameters scaled by 0.95-1.05, the added ones moved."""
    theta = CASES[case].theta(model)
    theta[model.parameters.indices(PAPER_PARAMETERS_18)] *= np.linspace(0.95, 1.05, 18)
    for name, value in _ADDED.items():
        if name in model.parameters.names:
            theta[model.parameters.index(name)] = value
    return theta


def derivative_peak_error(dh: np.ndarray, dh_ref: np.ndarray) -> float:
    """max |dh - dh_ref| per parameter (axis 0) over outputs and lines, relative to that parameter's peak |dh_ref|.

    (Per derivative FRF the small ones, 1e-3 of their parameter's peak, carry ~1e-10 of their own peak in
    rounding on either route: the scale of a parameter's sensitivity is its largest one.)
    """
    axes = tuple(range(1, dh.ndim))
    return float(np.max(np.max(np.abs(dh - dh_ref), axis=axes) / np.max(np.abs(dh_ref), axis=axes)))
