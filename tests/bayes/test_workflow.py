"""run_study end to end: start from the updating optimum, the misfit check, and what the report says about it."""

from __future__ import annotations

import pytest

from bayespelvis.bayes.runs import load_run
from bayespelvis.bayes.sampler import SamplerSettings
from bayespelvis.bayes.workflow import posterior_summary, run_study
from bayespelvis.plots.report import summary_paragraph, write_report

SHORT = SamplerSettings(n_walkers=40, n_ensembles=2, chunk=50, min_steps=100, max_steps=100, seed=5)


@pytest.fixture(scope="module")
def runs(model, case7_updating, tmp_path_factory):
    data, theta = case7_updating
    out = tmp_path_factory.mktemp("workflow")
    return {
        v: run_study(model, data, v, settings=SHORT, netcdf=out / f"{v}.nc", truth=theta, modal_draws=0)
        for v in ("A", "B")
    }


def test_version_b_starts_at_the_updating_optimum_without_the_truth(runs, case7_updating):
    _, theta = case7_updating
    res = runs["B"]
    assert "updating optimum" in res.datatree.attrs["meta_start"]
    assert "meta_start_outside_prior" not in res.datatree.attrs
    # the MAP from the data-driven start is the truth's basin: every parameter within 5 Laplace SD
    z = (res.map.theta - theta) / (res.map.sd * abs(theta))
    assert abs(z).max() < 5


def test_version_a_misfit_is_flagged_and_reported(runs):
    a, b = runs["A"], runs["B"]
    # version A's least-squares optimum pushes c_s far beyond the +-30 % prior (the paper's Fig. 11)
    assert "c_s_" in a.datatree.attrs["meta_start_outside_prior"]
    assert a.check is not None and a.check.flagged and a.check.chi2_per_dof > 10
    assert b.check is not None and not b.check.flagged
    text_a = summary_paragraph(load_run(a.path), None)
    text_b = summary_paragraph(load_run(b.path), None)
    assert "MISFIT" in text_a and "does not explain the data" in text_a
    assert "MISFIT" not in text_b and "check passes" in text_b
    assert posterior_summary(a)["predictive_check"]["flagged"] is True
    assert "lie inside the prior predictive 99.7 % band (the priors admit the data)" in text_b


def test_report_draws_the_prior_predictive_bands(runs, tmp_path):
    b = runs["B"]
    assert b.prior_check is not None and b.prior_check.inside >= 0.9
    index = write_report(load_run(b.path), tmp_path / "report", prior_check=b.prior_check)
    assert (tmp_path / "report" / "prior_predictive.png").stat().st_size > 0
    assert "prior_predictive.png" in index.read_text()


def test_the_start_reaches_the_truths_basin_on_lightly_damped_data(model):
    """Case 1 of the coverage study (0.01 % damping): the likelihood-weighted search alone ended 2658 nats low.

    The model file's Eq. 6 weights (1, 10) add the optima of their equation-error start; the posterior decides.
    """
    import numpy as np

    from bayespelvis.bayes.posterior import find_map
    from bayespelvis.bayes.workflow import posterior_start
    from bayespelvis.frf.data import simulate
    from bayespelvis.model.cases import get_case
    from bayespelvis.model.specimens import draw_specimen

    rng = np.random.default_rng(1001)  # coverage_study's case 1
    truth = get_case(1).theta(model, draw_specimen(model, rng))
    data = simulate(model, truth, "updating", noise=True, rng=rng)
    names = model.free_parameters("B")
    info = {}
    post, found = posterior_start(model, data, names, seed=1001, info=info)
    at_truth = find_map(post, truth[model.parameters.indices(names)])
    assert "model file's weights (1.0, 10.0)" in info["start"]
    assert found.log_prob > at_truth.log_prob - 1.0  # nats
    z = (found.x - at_truth.x) / np.sqrt(np.diag(at_truth.covariance))
    assert np.max(np.abs(z)) < 1.0  # the same mode, within a Laplace SD
