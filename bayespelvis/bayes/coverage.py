"""Coverage study: does the posterior cover the truth, case by case and over all parameters?

For each case of Table 2, a specimen (the physical parameters +-15 % about
the nominal) with the case's factors is simulated on the 56 lines of the
updating grid with the recording's Eq. 8 noise (seed ``base_seed + case`` for
both), the version-B posterior is sampled from the updating optimum until
converged, and the truth is located in it
(:func:`~bayespelvis.bayes.checks.coverage`). Two tests:

* per case, the truth's squared Mahalanobis distance under the posterior
  covariance lies inside the 99.9 % quantile of chi-square with 20 degrees of freedom;
* over the ``7 x 20`` parameter-case pairs, the number of truths outside their
  95 % interval is consistent with 5 %. The exact binomial test (two-sided,
  ``p > 0.001``) treats the pairs as independent, but the pairs of one case
  share one data set and the marginal errors are strongly correlated
  (posterior correlations up to 0.98): on 150 replications of case 7 the
  count per case had variance 1.5 against the binomial 0.95, and the total
  over the 7 cases variance 13 against 6.7. The study therefore also gives the
  p-value of the count under its correlation-aware null
  (:func:`~bayespelvis.bayes.checks.outside_count_null`), and the test uses
  that one; the binomial p-value is reported beside it.

Quantiles, not z-scores, decide the 95 % intervals, so ``f_k, f_c`` piled at
their lower bound 0 in case 1 are handled.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from bayespelvis.bayes.checks import Coverage, coverage, outside_count_null
from bayespelvis.bayes.sampler import SamplerSettings
from bayespelvis.bayes.workflow import run_study
from bayespelvis.errors import ParameterError
from bayespelvis.frf.data import simulate
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.model.cases import get_case
from bayespelvis.model.specimens import draw_specimen

__all__ = ["CaseCoverage", "CoverageStudy", "correlated_p_value", "coverage_study", "format_coverage"]


@dataclass(frozen=True)
class CaseCoverage:
    """Coverage of one case: the check, and the run's convergence."""

    case: int
    coverage: Coverage
    converged: bool
    n_steps: int
    max_rhat: float
    min_ess: float
    path: str


@dataclass(frozen=True)
class CoverageStudy:
    """All cases.

    Attributes
    ----------
    cases : tuple of CaseCoverage
    n_outside : int
        Truths outside their 95 % interval, over all pairs.
    n_pairs : int
    binomial_p : float
        Two-sided exact binomial p-value of ``n_outside`` under rate 0.05.
    correlated_p : float
        Two-sided p-value of ``n_outside`` under the correlation-aware null.
    """

    cases: tuple[CaseCoverage, ...]
    n_outside: int
    n_pairs: int
    binomial_p: float
    correlated_p: float

    @property
    def all_within(self) -> bool:
        """Every case's Mahalanobis distance inside the 99.9 % chi-square quantile."""
        return all(c.coverage.within(0.999) for c in self.cases)


def coverage_study(
    model: PelvisModel,
    cases: Sequence[int] = (1, 2, 3, 4, 5, 6, 7),
    base_seed: int = 1000,
    settings: SamplerSettings | None = None,
    out_dir: str | Path | None = None,
    grid: str = "updating",
    modal_draws: int = 0,
) -> CoverageStudy:
    """Run the coverage study (module docstring); netCDF runs go to ``out_dir`` when given."""
    rows = []
    flats: list[NDArray[np.float64]] = []
    for c in cases:
        rng = np.random.default_rng(base_seed + c)
        truth = get_case(c).theta(model, draw_specimen(model, rng))  # a specimen: the fit knows only the file
        data = simulate(model, truth, grid, noise=True, rng=rng, meta={"case": c})
        s = settings if settings is not None else SamplerSettings(seed=base_seed + c)
        nc = None if out_dir is None else Path(out_dir) / f"case{c}_B.nc"
        if nc is not None:
            nc.parent.mkdir(parents=True, exist_ok=True)
        res = run_study(
            model,
            data,
            "B",
            settings=s,
            netcdf=nc,
            truth=truth,
            modal_draws=modal_draws,
            meta={"case": c, "grid": grid},
        )
        prior = res.posterior.prior
        assert prior is not None
        flat = res.sampling.flat()
        cov = coverage(flat, truth, res.sampling.names, prior.lower, prior.upper)
        flats.append(flat)
        d = res.sampling.diagnostics
        rows.append(
            CaseCoverage(
                c,
                cov,
                res.sampling.converged,
                res.sampling.n_steps,
                d.max_rhat_between,
                min(d.min_ess_bulk, d.min_ess_tail),
                str(nc or ""),
            )
        )
    n_out = int(sum(int(np.sum(r.coverage.outside95)) for r in rows))
    n_pairs = int(sum(r.coverage.z.size for r in rows))
    p = float(stats.binomtest(n_out, n_pairs, 0.05).pvalue)
    return CoverageStudy(
        tuple(rows), n_out, n_pairs, p, correlated_p_value(n_out, flats, np.random.default_rng(base_seed))
    )


def coverage_from_runs(model: PelvisModel, paths: Sequence[str | Path], base_seed: int = 1000) -> CoverageStudy:
    """The coverage study's tests recomputed from saved version-B runs (netCDF with the truth in ``meta``)."""
    from bayespelvis.bayes.priors import model_prior
    from bayespelvis.bayes.runs import load_run

    rows, flats = [], []
    for path in paths:
        run = load_run(path)
        if run.truth is None:
            raise ParameterError(f"run {str(path)!r} carries no truth (not a synthetic case)")
        prior = model_prior(model, run.names)
        flat = run.flat()
        cov = coverage(flat, run.truth, run.names, prior.lower, prior.upper)
        diag = run.attrs.get("diagnostics", [])
        rows.append(
            CaseCoverage(
                int(run.meta.get("case", 0)),
                cov,
                bool(run.attrs.get("converged", 0)),
                int(run.attrs.get("n_steps", 0)),
                max(float(d["r_hat_nested"]) for d in diag),
                min(min(float(d["ess_bulk"]), float(d["ess_tail"])) for d in diag),
                str(path),
            )
        )
        flats.append(flat)
    n_out = int(sum(int(np.sum(r.coverage.outside95)) for r in rows))
    n_pairs = int(sum(r.coverage.z.size for r in rows))
    p = float(stats.binomtest(n_out, n_pairs, 0.05).pvalue)
    return CoverageStudy(
        tuple(rows), n_out, n_pairs, p, correlated_p_value(n_out, flats, np.random.default_rng(base_seed))
    )


def correlated_p_value(n_outside: int, draws: list[NDArray[np.float64]], rng: np.random.Generator) -> float:
    """Two-sided p-value of a count of truths outside their 95 % intervals under the correlation-aware null."""
    null = outside_count_null(draws, rng)
    return float(min(1.0, 2 * min(np.mean(null >= n_outside), np.mean(null <= n_outside))))


def format_coverage(study: CoverageStudy) -> str:
    """The z-score table (parameters x cases) and the two tests, as text."""
    names = study.cases[0].coverage.names
    head = f"{'parameter':>10}" + "".join(f"{'case ' + str(r.case):>9}" for r in study.cases)
    lines = [head]
    for i, n in enumerate(names):
        cells = []
        for r in study.cases:
            z = r.coverage.z[i]
            q = r.coverage.quantile[i]
            mark = "*" if r.coverage.outside95[i] else " "
            cells.append(f"{z:8.2f}{mark}" if np.isfinite(z) else f"{'q=' + format(q, '.2f'):>8}{mark}")
        lines.append(f"{n:>10}" + "".join(cells))
    q999 = stats.chi2.ppf(0.999, len(names))
    lines.append(
        f"{'mahal^2':>10}"
        + "".join(f"{r.coverage.mahalanobis2:9.1f}" for r in study.cases)
        + f"   (99.9 % of chi2_{len(names)}: {q999:.1f})"
    )
    lines.append(f"{'p':>10}" + "".join(f"{r.coverage.p_value:9.3f}" for r in study.cases))
    lines.append(f"{'converged':>10}" + "".join(f"{'yes' if r.converged else 'NO':>9}" for r in study.cases))
    lines.append(
        f"outside 95 %: {study.n_outside} of {study.n_pairs} (expected {0.05 * study.n_pairs:.0f}); "
        f"p = {study.correlated_p:.3g} with the parameters' correlations (binomial, as if independent: "
        f"{study.binomial_p:.3g}); * = outside"
    )
    return "\n".join(lines)
