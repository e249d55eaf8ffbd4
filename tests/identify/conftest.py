"""Synthetic modal systems with known answers (generic, not the pelvis) and shared pelvis data."""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.frf.data import FRFData, simulate
from bayespelvis.identify.lsfd import modal_synthesis
from bayespelvis.model.cases import CASES

POWER = {"receptance": 0, "mobility": 1, "accelerance": 2}


def modal_system(
    frequency_hz: np.ndarray,
    modes_hz: list[float],
    zetas: list[float],
    n_out: int,
    kind: str = "receptance",
    seed: int = 0,
    noise_rel: float = 0.0,
) -> tuple[FRFData, np.ndarray, np.ndarray]:
    """A real system with real normal modes: ``H = (j w)^p sum_k A_k/(2 j w_d) [1/(s-l) - 1/(s-l*)]``.

    Returns the data, the poles (upper half-plane) and the mode shapes (n_out, n_modes, real).
    """
    rng = np.random.default_rng(seed)
    wn = 2 * np.pi * np.asarray(modes_hz)
    z = np.asarray(zetas)
    poles = -z * wn + 1j * wn * np.sqrt(1 - z**2)
    shapes = rng.normal(size=(n_out, len(modes_hz)))
    drive = rng.uniform(0.5, 1.5, len(modes_hz))
    res = shapes * drive[None, :] / (2j * poles.imag)[None, :]
    w = 2 * np.pi * np.asarray(frequency_hz, dtype=float)
    h = modal_synthesis(w, poles, res, power=0) * (1j * w[None, :]) ** POWER[kind]
    g = None
    if noise_rel > 0:
        g = noise_rel * float(np.max(np.abs(h)))
        h = h + g / np.sqrt(2) * (rng.normal(size=h.shape) + 1j * rng.normal(size=h.shape))
    data = FRFData(frequency_hz=np.asarray(frequency_hz, dtype=float), H=h, kind=kind, noise_g=g)
    return data, poles, shapes


@pytest.fixture(scope="session")
def case7_clean(model):
    return simulate(model, CASES[7].theta(model), "modal")


@pytest.fixture(scope="session")
def case7_noisy(model):
    return simulate(model, CASES[7].theta(model), "modal", noise=True, rng=np.random.default_rng(2007 + 7))
