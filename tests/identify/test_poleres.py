"""Pole/residue output-error fit (Eq. 5): convergence, calibrated standard deviations, free partners, added modes."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.identify import polymax
from bayespelvis.identify.lsfd import modal_synthesis
from bayespelvis.identify.poleres import poleres
from tests.identify.conftest import modal_system

F = np.linspace(20.0, 200.0, 361)
MODES = [50.0, 90.0, 150.0]
ZETAS = [0.02, 0.01, 0.015]


def test_poleres_converges_from_a_perturbed_start_on_noise_free_data():
    data, poles, _ = modal_system(F, MODES, ZETAS, n_out=4, seed=1)
    start = poles * (1 + 0.003) + 0.3
    r = poleres(data, start=start)
    assert_allclose(r.poles, poles, rtol=1e-9)
    assert r.info["status"] > 0


def test_standard_deviations_match_the_scatter_of_the_estimates():
    """Monte Carlo: 60 noise draws; the linearized SDs predict the spread within 25 %, no bias beyond 4 SE."""
    from dataclasses import replace

    clean, poles, _ = modal_system(F, MODES, ZETAS, n_out=4, seed=1)
    g = 1e-3 * float(np.max(np.abs(clean.H)))
    est, sds = [], []
    for seed in range(60):
        rng = np.random.default_rng(1000 + seed)
        e = g / np.sqrt(2) * (rng.normal(size=clean.H.shape) + 1j * rng.normal(size=clean.H.shape))
        r = poleres(replace(clean, H=clean.H + e, noise_g=g), start=poles)
        est.append(np.r_[r.frequency_hz, r.damping_ratio])
        sds.append(np.r_[r.std_frequency_hz, r.std_damping_ratio])
    est, sds = np.array(est), np.array(sds)
    ratio = est.std(axis=0, ddof=1) / sds.mean(axis=0)
    assert np.all(np.abs(ratio - 1) < 0.25), ratio
    truth = np.r_[np.imag(poles) / (2 * np.pi), -np.real(poles) / np.abs(poles)]
    z = (est.mean(axis=0) - truth) / (sds.mean(axis=0) / np.sqrt(len(est)))
    assert np.all(np.abs(z) < 4), z


def test_free_partners_fit_a_system_without_conjugate_symmetry():
    rng = np.random.default_rng(8)
    w = 2 * np.pi * F
    up = np.array([-3.0 + 2j * np.pi * 60, -4.0 + 2j * np.pi * 130])
    lo = np.array([1.0 - 2j * np.pi * 59, 2.0 - 2j * np.pi * 128])
    res = rng.normal(size=(4, 4)) + 1j * rng.normal(size=(4, 4))
    h = modal_synthesis(w, np.r_[up, lo], res, symmetric=False)
    free = poleres((F, h), start=up * 1.001, partner="free", add_modes=0)
    assert_allclose(free.poles, up, rtol=1e-8)
    # the partner poles lie off the data's (positive) frequencies; their effect is smooth and partly taken
    # up by the residual terms, so they are determined only roughly
    assert_allclose(free.info["partner_poles"], lo, rtol=0.05)
    conj = poleres((F, h), start=up * 1.001, partner="conjugate", add_modes=0)
    assert np.max(np.abs(conj.poles - up) / np.abs(up)) > 100 * np.max(np.abs(free.poles - up) / np.abs(up))


def test_a_mode_missing_from_the_start_is_added_and_reported():
    data, poles, _ = modal_system(F, MODES, ZETAS, n_out=4, seed=1, noise_rel=1e-4)
    r = poleres(data, start=poles[[0, 2]], partner="conjugate", add_modes=2)
    assert r.n_modes == 3
    assert_allclose(r.poles, poles, rtol=1e-4)
    assert r.info["added_modes_hz"] and any("mode added near" in w for w in r.warnings)
    added = [w for w in r.warnings if w.kind == "added"]
    assert len(added) == 1 and added[0].modes == (2,), added


def test_poleres_default_start_is_polymax():
    data, poles, _ = modal_system(F, MODES, ZETAS, n_out=4, seed=1, noise_rel=1e-5)
    r = poleres(data)
    assert_allclose(r.poles, poles, rtol=1e-5)
    assert r.diagram is not None


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"partner": "both"}, ParameterError, r"partner 'both' must be one of"),
        ({"max_nfev": 0}, ParameterError, r"max_nfev 0: must be >= 1"),
        ({"start": [1.0 + 100j]}, DataError, r"starting poles must be stable"),
        ({"start": np.zeros(0, complex)}, DataError, r"no starting poles in band"),
    ],
)
def test_poleres_rejects_bad_options(kwargs, exc, match):
    data, _, _ = modal_system(F, MODES, ZETAS, n_out=2)
    with pytest.raises(exc, match=match):
        poleres(data, **kwargs)


def test_poleres_from_an_identified_start_keeps_its_warnings():
    data, _, _ = modal_system(F, MODES, ZETAS, n_out=3, seed=4, noise_rel=1e-5)
    from dataclasses import replace

    start = replace(polymax(data, order_max=20, subbands=None), warnings=("polymax: a warning of the start",))
    r = poleres(data, start=start)
    assert set(start.warnings) <= set(r.warnings)


@pytest.mark.slow
@pytest.mark.parametrize("case", range(1, 8))
def test_poleres_noisy_pelvis_meets_the_issue_checks(model, case):
    """All 18 modes, |df| <= 0.05 %, |dz| <= 2 % or 3 SD; MAC >= 0.99 or within 0.01 of what noise allows."""
    from bayespelvis.frf.data import simulate
    from bayespelvis.identify._input import prepare
    from bayespelvis.identify.evaluation import compare, pelvis_truths
    from bayespelvis.identify.uncertainty import expected_mac_loss
    from bayespelvis.model.cases import CASES

    theta = CASES[case].theta(model)
    data = simulate(model, theta, "modal", noise=True, rng=np.random.default_rng(2007 + case))
    start = polymax(data, lsfd_partner="independent", uncertainty=False)
    r = poleres(data, start=start, partner="free", add_modes=2)
    truth = pelvis_truths(model, theta)["exact"]
    c = compare(r, truth)
    assert c.n_found == 18, r.warnings
    assert np.max(np.abs(c.frequency_error_pct)) <= 0.05
    assert np.all((np.abs(c.damping_error_pct) <= 2.0) | (np.abs(c.damping_error_sd) <= 3.0))
    allowed = 1 - expected_mac_loss(prepare(data), np.r_[truth.poles, truth.poles.conj()], symmetric=False)[:18]
    assert np.all((c.mac >= 0.99) | (c.mac >= allowed - 0.01)), (c.mac, allowed)


def test_poles_that_are_not_modes_leave_the_table_for_the_rejected_list():
    """Negative damping, negative frequency, outside the band, the upper of a converged pair: rejected, with why."""
    from bayespelvis.cli.identify import format_rejected
    from bayespelvis.identify._input import prepare
    from bayespelvis.identify.poleres import _physical

    data, _, _ = modal_system(F, MODES, ZETAS, n_out=4, seed=1)
    band = prepare(data)

    def pole(f_hz, zeta):
        w = 2 * np.pi * f_hz
        return complex(-zeta * w, w * np.sqrt(1 - zeta**2))

    lam = np.array(
        [pole(50, 0.02), pole(70, -0.01), -3.0 - 2j * np.pi * 80, pole(90, 0.01), pole(90.0005, 0.01), pole(260, 0.01)]
    )
    keep, rejected = _physical(band, lam)
    assert keep.tolist() == [0, 3]
    assert [(round(r.frequency_hz, 2), r.reason) for r in rejected] == [
        (70.0, "unstable"),
        (-80.0, "negative frequency"),
        (90.0, "duplicated"),
        (259.99, "outside the band"),
    ]
    assert rejected[0].damping_ratio == pytest.approx(-0.01)
    from dataclasses import replace

    res = replace(poleres(data, start=np.array([pole(f, z) for f, z in zip(MODES, ZETAS, strict=True)])),
                  rejected=tuple(rejected))  # fmt: skip
    text = format_rejected(res)
    assert text.splitlines()[0] == "poles left out of the table:"
    assert "69.9965 Hz  damping   -1.0000 %  unstable" in text and "duplicated" in text
