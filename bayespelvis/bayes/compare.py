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
   where ``f_k = f_c = 0`` and A is B with the factors at their bound).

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

    def sentence(self) -> str:
        """The verdict in words."""
        bf = f"; log Bayes factor B:A = {self.log_bayes_factor:.1f}" if self.log_bayes_factor is not None else ""
        if self.verdict == "indistinguishable":
            head = "the data cannot tell A and B apart"
        elif self.ppc_decided:
            other = "A" if self.verdict == "B" else "B"
            head = f"version {self.verdict}: version {other} fails the posterior-predictive check (physics left out)"
        else:
            head = f"version {self.verdict} predicts the data better"
        return f"{head} (elpd_loo B - A = {self.elpd_diff:.1f} +- {self.diff_se:.1f}{bf})"


def _loo(dt: xr.DataTree) -> tuple[float, np.ndarray, float]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # Pareto-k warnings: reported through max_khat
        res = arviz_stats.loo(dt, pointwise=True)
    pointwise = np.asarray(res.elpd_i).ravel()
    return float(res.elpd), pointwise, float(np.max(np.asarray(res.pareto_k)))


def compare_versions(
    dt_a: xr.DataTree,
    dt_b: xr.DataTree,
    log_z_a: float | None = None,
    log_z_b: float | None = None,
    ppc_flagged_a: bool = False,
    ppc_flagged_b: bool = False,
) -> VersionComparison:
    """Compare two runs on the same data: predictive checks, PSIS-LOO, evidence (module docstring)."""
    ea, pa, ka = _loo(dt_a)
    eb, pb, kb = _loo(dt_b)
    d = pb - pa
    diff = float(np.sum(d))
    se = float(np.sqrt(d.size * np.var(d, ddof=1)))
    if ppc_flagged_a != ppc_flagged_b:
        verdict = "A" if ppc_flagged_b else "B"
    elif abs(diff) > 4 and abs(diff) > 2 * se:
        verdict = "B" if diff > 0 else "A"
    else:
        verdict = "indistinguishable"
    bf = None if log_z_a is None or log_z_b is None else float(log_z_b - log_z_a)
    return VersionComparison(ea, eb, diff, se, ka, kb, bf, verdict, ppc_flagged_a != ppc_flagged_b)
