"""Updating and the Laplace posterior of a beam with a damping ratio per mode (``models/beam-freefree-modal.toml``).

Ground truth: a specimen away from the file's nominal values (stiffness, mass, accelerometer mass, rotary inertia
and six different ratios), simulated with the file's accelerance noise on the 0.05 Hz recording, fitted on the
file's lines. The local fit starts inside the optimum's basin (the stiffness 0.05 % off the truth, every ratio 1.5
or 0.6 times its own): the 1 Hz lines of the file sit 20-200 half-power bandwidths from the peaks, and a start
whose frequencies are off by more than a bandwidth is another basin (docs/beam.md, "Modal damping").
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from bayespelvis.bayes.evidence import laplace_log_evidence
from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import Posterior, find_map
from bayespelvis.frf.data import simulate
from bayespelvis.model.assembly import build_model
from bayespelvis.model.spec import load_model
from bayespelvis.update.cost import UpdateCost
from bayespelvis.update.local import local_fit

COVERAGE_Z = 3.0  # the 99.7 % interval of a Laplace posterior, in its standard deviations
CHI2_PER_DOF_RANGE = (0.9, 1.1)  # the fit's chi^2 per degree of freedom against the true noise


@pytest.fixture(scope="module")
def setting():
    model = build_model(load_model("beam-freefree-modal.toml"))
    truth = model.parameters.nominal.copy()
    values = {"EI": 4420.0, "rho_A": 20.9, "m_acc": 0.045, "rho_I": 4.1e-4}
    values |= dict(zip(model.modal_damping.parameters, [6e-4, 4.2e-4, 2.1e-4, 2.6e-4, 1.4e-4, 1.1e-4], strict=True))
    for name, v in values.items():
        truth[model.parameters.index(name)] = v
    rec = simulate(model, truth, noise=True, rng=np.random.default_rng(20261217))
    data = rec.band(20.0, 1000.0)
    data = data.at_lines(np.arange(0, data.frequency_hz.size, 20))  # the file's lines: ~1 Hz
    return model, truth, data


def test_the_fit_recovers_every_ratio_and_the_posterior_covers_the_truth(setting):
    model, truth, data = setting
    free = model.free_parameters()
    start = truth.copy()
    start[model.parameters.index("EI")] *= 1.0005
    for k, name in enumerate(model.modal_damping.parameters):
        start[model.parameters.index(name)] *= 1.5 if k % 2 else 0.6
    cost = UpdateCost(model, data, free, fixed=start)
    fitted = cost.theta(local_fit(cost, cost.x_of(start)).x)
    post = Posterior(FRFLikelihood(model, data, free, fixed=fitted))
    m = find_map(post, fitted[model.parameters.indices(free)])
    sd = np.sqrt(np.diag(m.covariance)) * post.scale
    z = (m.theta - truth[model.parameters.indices(free)]) / sd
    assert np.all(np.abs(z) < COVERAGE_Z), dict(zip(free, np.round(z, 2), strict=True))
    w = post.likelihood.whitened_residuals(m.theta)
    chi2 = float(w @ w / (w.size - len(free)))
    assert CHI2_PER_DOF_RANGE[0] < chi2 < CHI2_PER_DOF_RANGE[1]
    ratios = model.parameters.indices(model.modal_damping.parameters)
    assert np.all(sd[np.isin(model.parameters.indices(free), ratios)] < 0.1 * truth[ratios])  # identified
    assert np.isfinite(laplace_log_evidence(post, m).log_z)


def test_one_ratio_for_every_mode_does_not_explain_these_data(setting):
    """The truth with its six ratios tied to their mean (a loss factor's picture, zeta = eta / 2 on every bending
    mode): the residuals are no longer the noise, while at the truth they are."""
    model, truth, data = setting
    free = ("EI", "rho_A", "m_acc", "rho_I")
    # the modal model with all six ratios tied to one value is the loss-factor model on the bending modes
    ratios = model.modal_damping.parameters
    tied = truth.copy()
    tied[model.parameters.indices(ratios)] = np.mean(truth[model.parameters.indices(ratios)])
    lik_tied = FRFLikelihood(model, data, free, fixed=tied)
    lik_true = FRFLikelihood(model, data, free, fixed=truth)
    x = truth[model.parameters.indices(free)]
    w_tied, w_true = lik_tied.whitened_residuals(x), lik_true.whitened_residuals(x)
    dof = w_true.size
    assert stats.chi2.sf(float(w_true @ w_true), dof) > 1e-3
    assert float(w_tied @ w_tied) > 1.5 * dof
