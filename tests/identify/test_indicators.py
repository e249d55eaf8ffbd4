"""Mode indicator functions: CMIF peaks at the modes, MMIF dips at real normal modes."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.errors import ParameterError
from bayespelvis.identify._input import prepare
from bayespelvis.identify.indicators import cmif, cmif_peaks, indicators, mmif
from bayespelvis.identify.lsfd import modal_synthesis
from tests.identify.conftest import modal_system

F = np.arange(0.0, 200.0, 0.1)
MODES = [30.0, 75.0, 140.0]


@pytest.mark.parametrize("kind", ["receptance", "mobility", "accelerance"])
def test_cmif_peaks_at_the_modes(kind):
    data, _, _ = modal_system(F, MODES, [0.01, 0.01, 0.01], n_out=5, kind=kind)
    assert_allclose(cmif_peaks(prepare(data)), MODES, atol=0.15)


@pytest.mark.parametrize("kind", ["receptance", "mobility", "accelerance"])
def test_mmif_dips_at_real_normal_modes(kind):
    data, _, _ = modal_system(F, MODES, [0.005, 0.005, 0.005], n_out=5, kind=kind)
    m = mmif(prepare(data))[0]
    for f in MODES:
        near = np.abs(F - f) < 0.3
        assert m[near].min() < 0.02
    assert np.median(m) > 0.5


def test_two_references_give_two_cmif_curves():
    rng = np.random.default_rng(2)
    w = 2 * np.pi * F
    wn = 2 * np.pi * np.array(MODES)
    poles = -0.01 * wn + 1j * wn
    h = np.stack([modal_synthesis(w, poles, rng.normal(size=(5, 3)) / (2j * poles.imag)) for _ in range(2)], axis=1)
    b = prepare((F, h))
    c = cmif(b)
    assert c.shape == (2, F.size) and np.all(c[0] >= c[1])
    ind = indicators(b)
    assert ind.mmif.shape == (2, F.size) and np.all(ind.mmif[0] <= ind.mmif[1] + 1e-12)


def test_cmif_peaks_rejects_a_bad_prominence():
    data, _, _ = modal_system(F, MODES, [0.01] * 3, n_out=2)
    with pytest.raises(ParameterError, match="prominence 0"):
        cmif_peaks(prepare(data), prominence=0)
