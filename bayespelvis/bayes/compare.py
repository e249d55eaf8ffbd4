"""Model comparison of versions A and B on the same data: PSIS-LOO (ArviZ) and the evidence.

LOO uses the pointwise log-likelihood of each frequency line (all 28 FRFs of
a line are one observation). The verdict:

1. if exactly one version fails its posterior-predictive check
   (:func:`~bayespelvis.bayes.checks.predictive_check`), the other wins: a
   version that cannot reproduce the data to the noise level has left physics
   out (A on frequency-dependent data). The LOO standard error cannot decide
   this case by itself: the misfit sits on a few lines near resonances, so the
   paired per-line differences are huge but uneven and their SE is of the
   order of the difference;
2. otherwise, after Sivula et al. (2022), the difference in expected log
   predictive density is decisive when it exceeds both 4 and twice its
   standard error; below that the data cannot tell the versions apart (case 1,
   where ``f_k = f_c = 0`` and A is B with the factors at their bound). When
   that difference is undefined (a NaN from degenerate importance weights),
   a log Bayes factor beyond 5 (odds 150:1) decides.

Each line (56 real numbers) is very informative at the paper's noise, so
leaving one out moves the posterior far and PSIS-LOO has Pareto k > 0.7 at
7-9 of the 56 lines even for the right model (version B), and at 24-48 for A.
The sentence says so: the LOO numbers are then indicative, and the verdict
rests on the predictive checks (A against B on f > 0 data) or on a LOO
difference far inside its SE (case 1).

The log Bayes factor from the evidences (Laplace, validated against nested
sampling in ``analysis/bayes_evidence.py``) is reported beside it; in case 1
it favours A by the Occam factor of B's two extra parameters.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import arviz_stats
import numpy as np
import xarray as xr

from bayespelvis.errors import DataError

__all__ = ["VersionComparison", "compare_versions"]


@dataclass(frozen=True)
class VersionComparison:
    """A against B.

    Attributes
    ----------
    elpd_a, elpd_b : float
        PSIS-LOO expected log predictive densities.
    elpd_diff : float
        ``elpd_b - elpd_a``.
    diff_se : float
        Standard error of the difference (paired over the lines).
    max_khat_a, max_khat_b : float
        Largest Pareto k of each LOO (above 0.7: that line's estimate is unreliable).
    n_bad_khat_a, n_bad_khat_b : int
        Lines whose Pareto k exceeds 0.7 or is undefined.
    log_bayes_factor : float or None
        ``log Z_B - log Z_A`` when evidences were given.
    verdict : str
        ``"B"``, ``"A"`` or ``"indistinguishable"``.
    ppc_decided : bool
        The verdict came from the predictive checks (one version fails).
    """

    elpd_a: float
    elpd_b: float
    elpd_diff: float
    diff_se: float
    max_khat_a: float
    max_khat_b: float
    log_bayes_factor: float | None
    verdict: str
    ppc_decided: bool = False
    n_bad_khat_a: int = 0
    n_bad_khat_b: int = 0

    def sentence(self) -> str:
        """The verdict in words."""
        bf = f"; log Bayes factor B:A = {self.log_bayes_factor:.1f}" if self.log_bayes_factor is not None else ""
        if self.verdict == "indistinguishable":
            head = "the data cannot tell A and B apart"
            if self.log_bayes_factor is not None and self.log_bayes_factor < 0:
                head += " (the evidence prefers the simpler A by the Occam factor of f_k, f_c)"
        elif self.ppc_decided:
            other = "A" if self.verdict == "B" else "B"
            head = f"version {self.verdict}: version {other} fails the posterior-predictive check (physics left out)"
        else:
            head = f"version {self.verdict} predicts the data better"
        bad = [f"{v}: {n} lines" for v, n in (("A", self.n_bad_khat_a), ("B", self.n_bad_khat_b)) if n]
        loo = f"elpd_loo B - A = {self.elpd_diff:.4g} +- {self.diff_se:.2g}"
        if bad:
            loo += f"; PSIS-LOO indicative only, Pareto k > 0.7 ({', '.join(bad)})"
        return f"{head} ({loo}{bf})"


KHAT_LIMIT = 0.7


def _loo(dt: xr.DataTree) -> tuple[float, np.ndarray, float, int]:
    if "log_likelihood" not in dt.children:
        raise DataError(
            "a run stored without its pointwise log-likelihood cannot enter PSIS-LOO; sample it again with --pointwise"
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # Pareto-k warnings: reported through max_khat
        warnings.simplefilter("ignore", RuntimeWarning)  # undefined k of degenerate weights: counted as bad
        res = arviz_stats.loo(dt, pointwise=True)
    pointwise = np.asarray(res.elpd_i).ravel()
    k = np.asarray(res.pareto_k, dtype=float).ravel()
    bad = int(np.sum(~(k <= KHAT_LIMIT)))  # NaN counts as bad
    return float(res.elpd), pointwise, float(np.nanmax(k)) if np.any(np.isfinite(k)) else float("nan"), bad


def compare_versions(
    dt_a: xr.DataTree,
    dt_b: xr.DataTree,
    log_z_a: float | None = None,
    log_z_b: float | None = None,
    ppc_flagged_a: bool = False,
    ppc_flagged_b: bool = False,
) -> VersionComparison:
    """Compare two runs on the same data: predictive checks, PSIS-LOO, evidence (module docstring)."""
    ea, pa, ka, bad_a = _loo(dt_a)
    eb, pb, kb, bad_b = _loo(dt_b)
    d = pb - pa
    diff = float(np.sum(d))
    se = float(np.sqrt(d.size * np.var(d, ddof=1)))
    bf = None if log_z_a is None or log_z_b is None else float(log_z_b - log_z_a)
    if ppc_flagged_a != ppc_flagged_b:
        verdict = "A" if ppc_flagged_b else "B"
    elif np.isfinite(diff):
        verdict = ("B" if diff > 0 else "A") if abs(diff) > 4 and abs(diff) > 2 * se else "indistinguishable"
    elif bf is not None and abs(bf) > 5.0:
        verdict = "B" if bf > 0 else "A"
    else:
        verdict = "indistinguishable"
    return VersionComparison(
        ea, eb, diff, se, ka, kb, bf, verdict, ppc_flagged_a != ppc_flagged_b, n_bad_khat_a=bad_a, n_bad_khat_b=bad_b
    )
