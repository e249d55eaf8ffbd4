"""LSFD: residues and residual terms of known poles, for every FRF type."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.identify._input import prepare
from bayespelvis.identify.lsfd import lsfd, modal_synthesis, rank_one
from tests.identify.conftest import POWER

RESIDUE_RTOL = 1e-9


@pytest.mark.parametrize("kind", ["receptance", "mobility", "accelerance"])
def test_lsfd_recovers_residues_and_residual_terms(kind):
    rng = np.random.default_rng(3)
    f = np.linspace(10.0, 200.0, 800)
    w = 2 * np.pi * f
    poles = np.array([-2.0 + 2j * np.pi * 50, -5.0 + 2j * np.pi * 120])
    res = rng.normal(size=(4, 2)) + 1j * rng.normal(size=(4, 2))
    upper = rng.normal(size=4) * 1e-3
    lower = rng.normal(size=4) * 1e2
    p = POWER[kind]
    h = modal_synthesis(w, poles, res, power=p, upper=upper, lower=lower)
    fit = lsfd(prepare((f, h), kind=kind), poles)
    assert_allclose(fit.residues[:, 0, :], res, rtol=RESIDUE_RTOL)
    assert_allclose(fit.upper_residual[:, 0], upper, rtol=1e-7)
    assert_allclose(fit.lower_residual[:, 0], lower, rtol=1e-7)
    assert fit.rms_error < 1e-10 * np.abs(h).max() and fit.rank_ok


def test_independent_partner_residues_fit_a_system_without_conjugate_symmetry():
    rng = np.random.default_rng(4)
    f = np.linspace(1.0, 100.0, 600)
    w = 2 * np.pi * f
    up = np.array([-1.0 + 2j * np.pi * 30, -2.0 + 2j * np.pi * 70])
    lo = np.array([0.5 - 2j * np.pi * 29, 1.0 - 2j * np.pi * 69])  # not the conjugates, one unstable
    r_up = rng.normal(size=(3, 2)) + 1j * rng.normal(size=(3, 2))
    r_lo = rng.normal(size=(3, 2)) + 1j * rng.normal(size=(3, 2))
    h = modal_synthesis(w, np.r_[up, lo], np.c_[r_up, r_lo], symmetric=False)
    fit = lsfd(prepare((f, h)), np.r_[up, lo], symmetric=False, residuals=())
    assert_allclose(fit.residues[:, 0, :2], r_up, rtol=RESIDUE_RTOL)
    conj_fit = lsfd(prepare((f, h)), up, residuals=())
    assert conj_fit.rms_error > 1e3 * fit.rms_error


def test_rank_one_splits_multi_reference_residues():
    rng = np.random.default_rng(5)
    psi = rng.normal(size=(5, 2)) + 1j * rng.normal(size=(5, 2))
    part = rng.normal(size=(3, 2)) + 1j * rng.normal(size=(3, 2))
    res = np.einsum("ok,ik->oik", psi, part)
    shapes, participation = rank_one(res)
    assert_allclose(np.einsum("ok,ik->oik", shapes, participation), res, rtol=1e-12, atol=1e-12)


def test_lsfd_needs_poles():
    from bayespelvis.errors import DataError

    with pytest.raises(DataError, match="no poles to fit in band 0-10 Hz"):
        lsfd(prepare((np.linspace(0, 10, 50), np.ones((2, 50)))), np.zeros(0))
