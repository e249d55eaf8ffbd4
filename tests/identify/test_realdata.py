"""PolyMAX + LSFD on two measured data sets nobody on this team made, against a peer tool's numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bayespelvis.identify import polymax

REAL = Path(__file__).parents[1] / "data" / "realdata"
AGREEMENT = 0.002  # the issue: frequencies agree with the peer numbers to 0.2 %

BEAM_PEER_HZ = [51.52, 142.18, 278.66, 460.40, 687.17, 958.53]
RULER_PEER_HZ = [39.47, 108.57, 212.50, 352.28, 517.60, 551.18, 729.44, 823.31, 968.74]


def load_beam():
    f = np.arange(1001.0)
    h = np.array([np.genfromtxt(REAL / "pyuff-meas-point" / f"meas_point_{i}.txt", dtype=complex) for i in (1, 2, 3)])
    return f, h


def load_ruler():
    from scipy.io import loadmat

    m = loadmat(REAL / "pydvma-ruler" / "ruler_grid_acc_3.mat")
    return np.fft.rfftfreq(32768, 1 / 20000), m["yspec"].T


def nearest(found, f):
    return found[np.argmin(np.abs(found - f))]


# poles accepted beyond the peer's list (both sides bounded): the beam's weak mode at 900.8 Hz and one split
# from a merged pole; the ruler's extra poles (modes the peer did not list -- 6.8 and 109.3 Hz -- and splits of
# its lightly damped peaks; the automatic sub-bands add edge poles)
EXTRA_POLES = {"beam": 2, "ruler_one_band": 3, "ruler_subbands": 9}
#: The equation-error steps alone (as the peer, an equation-error tool, ran) against the defaults, which refine
#: each pole by output error: on the ruler's FFT spectra that moves a few poles by up to 0.4 %.
PURE_POLYMAX = {"refine": False, "add_modes": 0}


@pytest.mark.parametrize("steps", [PURE_POLYMAX, {}], ids=["equation-error", "defaults"])
def test_beam_modes_agree_with_the_peer(steps):
    r = polymax(load_beam(), band=(5.0, 1000.0), kind="accelerance", **steps)
    for f in BEAM_PEER_HZ:
        assert abs(nearest(r.frequency_hz, f) / f - 1) < AGREEMENT, (f, r.frequency_hz)
    assert len(BEAM_PEER_HZ) <= r.n_modes <= len(BEAM_PEER_HZ) + EXTRA_POLES["beam"], r.frequency_hz
    assert np.all((r.damping_ratio > 0) & (r.damping_ratio < 0.01))


@pytest.mark.parametrize(("subbands", "extra"), [(None, "ruler_one_band"), ("auto", "ruler_subbands")])
def test_ruler_modes_agree_with_the_peer_but_one_where_the_data_peak_sides_with_us(subbands, extra):
    f, h = load_ruler()
    r = polymax((f, h), band=(3.0, 1000.0), kind="accelerance", subbands=subbands, uncertainty=False, **PURE_POLYMAX)
    dev = np.array([nearest(r.frequency_hz, p) / p - 1 for p in RULER_PEER_HZ])
    # one band (as the peer ran it): 8 of 9 within 0.2 %; automatic sub-bands: 6 of 9, all within 0.3 %
    assert np.sum(np.abs(dev) < AGREEMENT) >= (8 if subbands is None else 6), dev
    assert np.all(np.abs(dev) < 0.003), dev
    assert len(RULER_PEER_HZ) <= r.n_modes <= len(RULER_PEER_HZ) + EXTRA_POLES[extra], r.frequency_hz
    # the one that differs: the peer's 823.31 Hz lies 2 Hz below the CMIF peak at 825.2 Hz, ours at it
    sel = (f > 815) & (f < 835)
    peak = f[sel][np.argmax(np.sqrt(np.sum(np.abs(h[:, sel]) ** 2, axis=0)))]
    assert abs(nearest(r.frequency_hz, 823.31) / peak - 1) < 0.001


@pytest.mark.parametrize(("subbands", "extra"), [(None, "ruler_one_band"), ("auto", "ruler_subbands")])
def test_ruler_at_the_defaults_keeps_the_peer_modes_and_a_bounded_number_of_poles(subbands, extra):
    f, h = load_ruler()
    r = polymax((f, h), band=(3.0, 1000.0), kind="accelerance", subbands=subbands, uncertainty=False)
    dev = np.array([nearest(r.frequency_hz, p) / p - 1 for p in RULER_PEER_HZ])
    assert np.sum(np.abs(dev) < AGREEMENT) >= 6 and np.all(np.abs(dev) < 0.004), dev
    assert len(RULER_PEER_HZ) <= r.n_modes <= len(RULER_PEER_HZ) + EXTRA_POLES[extra], r.frequency_hz
