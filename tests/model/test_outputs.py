"""Output laws (delay, channel gain), versions of the model file, and specimens."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.errors import ParameterError
from bayespelvis.frf.derivatives import frf_jacobian
from bayespelvis.frf.grids import UPDATING_GRID
from bayespelvis.frf.modal_route import ModalEvaluator
from bayespelvis.frf.synthesis import frf, frf_direct
from bayespelvis.modal.exact import exact_poles
from bayespelvis.model.assembly import build_model, default_model
from bayespelvis.model.paper import PAPER_PARAMETERS_18
from bayespelvis.model.spec import load_model
from bayespelvis.model.specimens import draw_specimen, specimen_parameters

ROOT = Path(__file__).parents[2]
FRF_RTOL = 1e-10  # of the peak: the same solve times a known factor
JACOBIAN_RTOL = 3e-6  # central differences' round-off on elements near 0 (1.2e-6 measured on one CPU, 2026-12-24)


@pytest.fixture(scope="module")
def delay_model():
    return build_model(load_model(ROOT / "models" / "pelvis-delay.toml"))


def test_delay_multiplies_every_channel_by_its_phase(delay_model):
    base = default_model()
    tau = 3e-4
    t0 = base.parameters.vector(f_k=1.0, f_c=1.0)
    theta = np.r_[t0, tau]
    w = UPDATING_GRID.omega
    expected = frf_direct(base, t0, w) * np.exp(-1j * w * tau)  # independent: the base model times the phase
    for h in (frf(delay_model, theta, w), frf_direct(delay_model, theta, w), ModalEvaluator(delay_model, w)(theta)):
        assert_allclose(h, expected, rtol=0, atol=FRF_RTOL * np.abs(expected).max())
    # the delay moves no pole
    assert_allclose(exact_poles(delay_model, theta).poles, exact_poles(base, t0).poles, rtol=1e-12)


def test_gain_on_named_channels_and_chain_rule(tmp_path):
    f = tmp_path / "gain.toml"
    f.write_text(
        '[model]\nextends = "pelvis-delay.toml"\nf_max_hz = 550.0\n'
        '[parameters.gain_s]\nvalue = 1.0\nunit = "1"\nprior = {distribution = "normal", mean = 1.0, sd = 0.05}\n'
        '[[output_laws]]\nlaw = "channel_gain"\nparameter = "gain_s"\nchannels = ["sacrum.p1.x", "sacrum.p1.y"]\n'
    )
    model = build_model(load_model(f))
    base = default_model()
    t0 = base.parameters.vector(f_k=0.5, f_c=0.8)
    theta = np.r_[t0, 2e-4, 1.07]
    w = UPDATING_GRID.omega
    expected = frf_direct(base, t0, w) * np.exp(-1j * w * 2e-4)
    rows = [i for i, c in enumerate(model.outputs) if c.label in ("sacrum.p1.x", "sacrum.p1.y")]
    expected[rows] *= 1.07
    assert_allclose(frf(model, theta, w), expected, rtol=0, atol=FRF_RTOL * np.abs(expected).max())
    _, dh = frf_jacobian(model, theta, w)
    for name in ("tau", "gain_s", "k_ph", "f_c"):
        i = model.parameters.index(name)
        e = 1e-6 * max(abs(theta[i]), 1e-4)
        tp, tm = theta.copy(), theta.copy()
        tp[i] += e
        tm[i] -= e
        fd = (frf_direct(model, tp, w, refine=True) - frf_direct(model, tm, w, refine=True)) / (2 * e)
        assert_allclose(dh[i], fd, rtol=0, atol=JACOBIAN_RTOL * np.abs(fd).max(), err_msg=name)


def test_versions_come_from_the_file(delay_model):
    assert delay_model.free_parameters("A") == (*PAPER_PARAMETERS_18, "tau")
    assert delay_model.free_parameters("b") == delay_model.parameters.names  # case-insensitive
    assert delay_model.free_parameters() == delay_model.parameters.names  # default version B
    assert delay_model.free_parameters(["tau", "k_ph"]) == ("tau", "k_ph")
    with pytest.raises(ParameterError, match=r"free parameters listed twice: \['tau'\]"):
        delay_model.free_parameters(["tau", "tau"])
    with pytest.raises(ParameterError, match=r"unknown parameter 'k_zz'"):
        delay_model.free_parameters(["k_zz"])


def test_specimens_are_drawn_about_the_nominal_and_reproducible():
    model = build_model(load_model(ROOT / "models" / "pelvis-sensors.toml"))
    names = specimen_parameters(model)
    assert names == (*PAPER_PARAMETERS_18, "m_sensor")  # factors keep their nominal, for the case to set
    nominal = model.parameters.nominal
    draws = np.array([draw_specimen(model, np.random.default_rng(s)) for s in range(400)])
    idx = model.parameters.indices(names)
    ratio = draws[:, idx] / nominal[idx]
    assert ratio.min() >= 0.85 and ratio.max() <= 1.15
    # uniform on +-15 %: mean 1, SD 0.3 / sqrt(12) = 0.0866 (400 x 19 draws: SE of the SD ~ 0.0016)
    assert_allclose(ratio.mean(), 1.0, atol=0.004)
    assert_allclose(ratio.std(), 0.3 / np.sqrt(12), atol=0.005)
    others = np.setdiff1d(np.arange(model.parameters.size), idx)
    assert np.all(draws[:, others] == nominal[others])
    assert_allclose(draw_specimen(model, np.random.default_rng(5)), draw_specimen(model, np.random.default_rng(5)))
    with pytest.raises(ParameterError, match=r"spread must lie in \(0, 1\), got 1\.5"):
        draw_specimen(model, np.random.default_rng(0), spread=1.5)
