"""Identification at its defaults (issue 12): all 18 modes of the pelvis, the close pair 15/16 included.

The data are what ``bayespelvis simulate --case N --noise --seed 1`` writes (modal grid, 28 receptances x
11001 lines, Eq. 8 noise); the truth is the 36 exact poles of Eq. 1 (``pelvis_truths(...)["exact"]``), an
independent computation (the eigenvalues of the complex quadratic). Every estimator runs at its defaults; the
poleres fit starts from the shared PolyMAX result, which is exactly what its default start computes.
Simulated data and fits are shared by the tests of this module (one fit per case and method).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from bayespelvis.frf.data import FRFData, simulate
from bayespelvis.identify import IdentifiedModes, polymax, rfp
from bayespelvis.identify.evaluation import Truth, compare, pelvis_truths
from bayespelvis.identify.poleres import poleres
from bayespelvis.model.cases import CASES

#: The issue's checks against the exact poles.
FREQUENCY_TOL_PCT = 0.05
DAMPING_TOL_PCT = 2.0
DAMPING_TOL_SD = 3.0
CI_CASES = (1, 3, 4, 7)
CI_SEED = 1
METHODS = ("polymax", "rfp", "poleres")


class Fits:
    """Noisy data, truths and default fits, computed once per (case, seed, method)."""

    def __init__(self, model: object) -> None:
        self.model = model
        self._data: dict[tuple[int, int], FRFData] = {}
        self._fits: dict[tuple[int, int, str], IdentifiedModes] = {}

    def data(self, case: int, seed: int = CI_SEED) -> FRFData:
        key = (case, seed)
        if key not in self._data:
            theta = CASES[case].theta(self.model)
            self._data[key] = simulate(self.model, theta, "modal", noise=True, rng=np.random.default_rng(seed))
        return self._data[key]

    def truth(self, case: int) -> Truth:
        return pelvis_truths(self.model, CASES[case].theta(self.model))["exact"]

    def fit(self, case: int, method: str, seed: int = CI_SEED) -> IdentifiedModes:
        key = (case, seed, method)
        if key not in self._fits:
            data = self.data(case, seed)
            if method == "polymax":
                self._fits[key] = polymax(data)
            elif method == "rfp":
                self._fits[key] = rfp(data)
            else:
                self._fits[key] = poleres(data, start=self.fit(case, "polymax", seed))
        return self._fits[key]


@pytest.fixture(scope="module")
def fits(model) -> Fits:
    return Fits(model)


def check_issue_tolerances(result: IdentifiedModes, truth: Truth) -> None:
    """18/18 modes, |df| <= 0.05 %, |dz| <= 2 % or 3 of the estimator's SDs, no mode switched."""
    c = compare(result, truth)
    assert c.n_found == 18, (np.flatnonzero(~c.found) + 1, [str(w) for w in result.warnings])
    assert result.n_modes == 18, result.frequency_hz
    assert np.max(np.abs(c.frequency_error_pct)) <= FREQUENCY_TOL_PCT, c.frequency_error_pct
    damping_ok = (np.abs(c.damping_error_pct) <= DAMPING_TOL_PCT) | (np.abs(c.damping_error_sd) <= DAMPING_TOL_SD)
    assert np.all(damping_ok), (c.damping_error_pct, c.damping_error_sd)
    assert c.switched == ()


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case", CI_CASES)
def test_defaults_find_all_18_modes_within_the_issue_tolerances(fits, case, method):
    check_issue_tolerances(fits.fit(case, method), fits.truth(case))


@pytest.mark.parametrize("case", CI_CASES)
def test_the_merged_close_pair_is_split_and_named(fits, case):
    """PolyMAX's diagram holds one stable pole for modes 15/16; the default fit splits it and says so by mode."""
    r = fits.fit(case, "polymax")
    truth = fits.truth(case)
    merged = [w for w in r.warnings if w.kind == "merged"]
    assert len(merged) == 1, [str(w) for w in r.warnings]
    c = compare(r, truth)
    assert merged[0].modes == (int(c.index[14]) + 1, int(c.index[15]) + 1) == (15, 16)
    # the fit-error region lies at the pair (its edges are window centres: within a half bandwidth)
    lo, hi = merged[0].band_hz
    f, half = truth.frequency_hz[14:16], truth.frequency_hz[14:16] * truth.damping_ratio[14:16]
    assert np.any((lo - half <= f) & (f <= hi + half)), (merged[0].band_hz, f)


def test_without_the_output_error_steps_the_merge_is_reported_at_the_merged_mode(fits):
    """Pure PolyMAX loses mode 15 into 16: a fit-error warning names the mode that took both, by its fields."""
    data, truth = fits.data(7), fits.truth(7)
    r = polymax(data, refine=False, add_modes=0, uncertainty=False)
    c = compare(r, truth)
    assert (np.flatnonzero(~c.found) + 1).tolist() == [15]
    took_both = int(c.index[15]) + 1
    flagged = [w for w in r.warnings if w.kind == "fit_error" and w.modes == (took_both,)]
    assert flagged, [(w.kind, w.modes, str(w)) for w in r.warnings]
    assert any(w.band_hz[0] <= truth.frequency_hz[14] <= w.band_hz[1] for w in flagged)


def test_the_cli_at_its_defaults_gives_the_library_defaults(fits, tmp_path, capsys):
    """``simulate --case 7 --noise --seed 1`` then ``identify`` as a user calls it: the same 18 modes."""
    from bayespelvis.cli.main import main

    path = tmp_path / "case7.uff"
    assert main(["simulate", "--case", "7", "--noise", "--seed", "1", "--out", str(path)]) == 0
    capsys.readouterr()
    assert main(["identify", str(path), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    lib = fits.fit(7, "polymax")
    np.testing.assert_allclose([m["frequency_hz"] for m in obj["modes"]], lib.frequency_hz, rtol=1e-9)
    np.testing.assert_allclose([m["damping_ratio"] for m in obj["modes"]], lib.damping_ratio, rtol=1e-7)
    merged = [w for w in obj["warnings_detail"] if w["kind"] == "merged"]
    assert [w["modes"] for w in merged] == [[15, 16]]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("case", range(1, 8))
def test_defaults_all_cases_and_seeds(fits, case, seed):
    """The 7 cases x 3 seeds, each method at its defaults."""
    for method in METHODS:
        check_issue_tolerances(fits.fit(case, method, seed), fits.truth(case))
