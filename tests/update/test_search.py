"""The global search finds the global minimum (issue 4 checks); fit() is what the sampler starts from."""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.errors import ParameterError
from bayespelvis.model.cases import get_case
from bayespelvis.update.search import cluster_optima, fit, global_search, latin_hypercube
from tests.update.conftest import FACTOR_ATOL, NOISE_FREE_RTOL, PHYSICAL_RTOL, case_data, recovery_errors


def _noise_free(model, case, n_starts=0):
    result = global_search(model, case_data(case), "B", n_starts=n_starts, rng=np.random.default_rng(0))
    phys, fac = recovery_errors(result.theta, get_case(case).theta(model))
    assert result.success
    assert phys <= NOISE_FREE_RTOL and fac <= NOISE_FREE_RTOL
    return result


@pytest.mark.parametrize("case", [1, 7])
def test_version_b_recovers_noise_free_parameters(model, case):
    _noise_free(model, case)


@pytest.mark.slow
@pytest.mark.parametrize("case", [2, 3, 4, 5, 6])
def test_version_b_recovers_noise_free_parameters_all_cases(model, case):
    _noise_free(model, case)


def _noisy(model, case, seed, n_starts=2):
    data = case_data(case, seed=seed)
    result = global_search(model, data, "B", n_starts=n_starts, start_range=0.1, rng=np.random.default_rng(seed))
    phys, fac = recovery_errors(result.theta, get_case(case).theta(model))
    assert phys <= PHYSICAL_RTOL and fac <= FACTOR_ATOL
    # the global minimum: no better than the noise allows, and not above the truth's cost
    assert result.cost <= result.optima[0].cost * (1 + 1e-9)
    # the equation-error start, its refinement (which confirms it at this noise), the Latin hypercube
    assert result.n_local_fits == 2 + n_starts <= 20
    assert result.optima[0].trials[0] == 0 and result.trials[1].origin == "equation-error (refined)"
    return result


@pytest.mark.parametrize("case", [5, 7])
def test_version_b_with_eq8_noise_meets_the_papers_criterion(model, case):
    """Cases 5 and 7 are the two the paper's procedure failed on."""
    result = _noisy(model, case, seed=11)
    assert result.cost < 1.2 * result.noise_floor
    # the secondary optima of the Latin-hypercube starts cost at least 1000 times more
    assert all(o.cost > 1e3 * result.cost for o in result.optima[1:])


@pytest.mark.slow
@pytest.mark.parametrize("case", range(1, 8))
@pytest.mark.parametrize("seed", [21, 22, 23])
def test_version_b_with_eq8_noise_all_cases(model, case, seed):
    _noisy(model, case, seed, n_starts=8)


def test_version_a_on_case_1_is_within_one_percent(model):
    result = global_search(model, case_data(1, seed=4), "A", n_starts=0)
    assert result.names[-1] == "c_p" and len(result.names) == 18
    assert recovery_errors(result.theta, get_case(1).theta(model))[0] <= PHYSICAL_RTOL
    assert result.theta[18] == 0 and result.theta[19] == 0


@pytest.mark.slow
@pytest.mark.parametrize("case", [2, 3, 6, 7])
def test_version_a_inflates_the_sacroiliac_damping_when_fc_is_positive(model, case):
    """Section 5.3: c_s left and right absorb the hysteretic damping (+300..+500 % in the paper)."""
    result = global_search(model, case_data(case, seed=4), "A", n_starts=2, rng=np.random.default_rng(0))
    err = result.theta[15:17] / get_case(case).theta(model)[15:17] - 1
    assert np.all(err > 1.0)


def test_fit_returns_what_the_sampler_needs(model):
    data = case_data(6, seed=5)
    r = fit(model, data, "B", n_starts=1, rng=np.random.default_rng(1))
    assert r.theta.shape == (20,) and r.names == tuple(model.parameters.names)
    assert r.jacobian.shape == (2 * 28 * 56, 20) and r.residuals.shape == (2 * 28 * 56,)
    assert r.cost == pytest.approx(r.residual_scale**2 * float(r.residuals @ r.residuals))
    assert r.residual_norm == pytest.approx(np.sqrt(r.cost))
    assert np.allclose(r.jacobian_si * r.scale, r.jacobian)
    assert r.parameters["f_k"] == r.theta[18] and set(r.free_parameters) == set(r.names)
    assert r.noise_floor == pytest.approx(data.H.size * 11 * data.noise_g**2 / 2)
    assert r.n_evaluations > 0 and r.n_jacobians > 0 and r.wall_time > 0
    assert [t.origin for t in r.trials] == ["equation-error", "equation-error (refined)", "latin-hypercube"]


def test_without_the_equation_error_start_it_is_a_multistart(model):
    r = global_search(model, case_data(1), "B", n_starts=2, equation_error=False, rng=np.random.default_rng(2))
    assert [t.origin for t in r.trials] == ["latin-hypercube"] * 2
    assert r.n_local_fits == 2 and 1 <= len(r.optima) <= 2


def test_latin_hypercube_has_one_point_per_stratum():
    rng = np.random.default_rng(0)
    pts = latin_hypercube(10, [0.0, 1.0], [1.0, 3.0], rng)
    assert pts.shape == (10, 2)
    assert sorted(np.floor(pts[:, 0] * 10).astype(int)) == list(range(10))
    assert sorted(np.floor((pts[:, 1] - 1) / 2 * 10).astype(int)) == list(range(10))
    with pytest.raises(ParameterError, match=r"rng must be a numpy\.random\.Generator"):
        latin_hypercube(2, [0.0], [1.0], 0)  # type: ignore[arg-type]


def test_cluster_merges_close_end_points(model):
    r = global_search(model, case_data(1), "B", n_starts=0)
    f = r.trials[0].full
    assert f is not None
    opt = cluster_optima([(0, f), (1, f)], 1e-3)
    assert len(opt) == 1 and opt[0].trials == (0, 1)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_starts": -1}, "n_starts"),
        ({"start_range": 1.5}, "start_range"),
        ({"centre": "middle"}, "centre 'middle'"),
        ({"cluster_tol": 0.0}, "cluster_tol"),
        ({"factor_range": (1.0, 0.0)}, "factor_range"),
        ({"n_starts": 0, "equation_error": False}, "nothing to search from"),
    ],
)
def test_global_search_rejects_bad_options(model, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        global_search(model, case_data(1), "B", **kwargs)


def test_refinement_recovers_the_global_minimum_with_large_noise(model):
    """g from the 0.05 Hz grid (84 times larger for case 5): the first polish can miss, the refined ones do not."""
    from bayespelvis.frf.data import simulate
    from bayespelvis.frf.grids import MODAL_GRID
    from bayespelvis.frf.synthesis import frf

    truth = get_case(5).theta(model)
    g = 5e-6 * float(np.abs(frf(model, truth, MODAL_GRID.omega)).max())
    data = simulate(model, truth, "updating", noise=True, rng=np.random.default_rng(1), noise_g=g)
    r = global_search(model, data, "B", n_starts=0)
    assert r.cost <= 1.05 * r.noise_floor
    assert r.trials[0].full.cost > 2 * r.cost  # the equation-error start alone missed the basin
    assert r.trials[-1].origin == "equation-error (refined)"
