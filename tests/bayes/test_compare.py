"""The A-against-B verdict: predictive checks first, then PSIS-LOO when reliable, then the Bayes factor."""

from __future__ import annotations

import numpy as np
import pytest

import bayespelvis.bayes.compare as compare
from bayespelvis.bayes.compare import compare_versions

N_LINES = 56


def _fake_loo(table):
    """``_loo`` returning (elpd, pointwise, max k, n bad k) by run name."""

    def loo(dt):
        return table[dt]

    return loo


def _run(per_line, khat=0.2, bad=0):
    pointwise = np.full(N_LINES, per_line, dtype=float)
    return (float(pointwise.sum()), pointwise, khat, bad)


@pytest.mark.parametrize(
    ("a", "b", "ppc", "log_z", "verdict", "words"),
    [
        # version A misfits (case 2-7): decided by the checks whatever LOO says
        (_run(-5.0, 50.0, 9), _run(1.0), (True, False), (-1e6, 5e4), "B", "version A fails the posterior-predictive"),
        # case 1: both fit, LOO reliable and within 2 SE, evidence prefers A by the Occam factor
        (_run(1.0), _run(1.0 + 1e-3), (False, False), (10.0, -8.0), "indistinguishable", "Occam factor"),
        # both fit, LOO reliable and decisive
        (_run(1.0), _run(1.5), (False, False), None, "B", "predicts the data better"),
        # some Pareto k > 0.7 (each line is very informative): the verdict stands, the sentence says so
        (_run(1.0, 0.9, 3), _run(1.5), (False, False), (0.0, 20.0), "B", "indicative only, Pareto k > 0.7 (A: 3"),
        (_run(1.0, 0.9, 3), _run(1.0), (False, False), (0.0, -18.0), "indistinguishable", "Occam factor"),
        # an undefined LOO difference: a strong Bayes factor decides, a weak one does not
        (_run(np.nan, np.nan, 56), _run(1.5), (False, False), (0.0, 20.0), "B", "indicative only"),
        (_run(np.nan, np.nan, 56), _run(1.5), (False, False), (0.0, 2.0), "indistinguishable", "indicative only"),
    ],
)
def test_verdict_table(monkeypatch, a, b, ppc, log_z, verdict, words):
    monkeypatch.setattr(compare, "_loo", _fake_loo({"A": a, "B": b}))
    za, zb = (None, None) if log_z is None else log_z
    res = compare_versions("A", "B", za, zb, *ppc)
    assert res.verdict == verdict
    assert words in res.sentence()


def test_noisy_difference_within_two_se_is_indistinguishable(monkeypatch):
    rng = np.random.default_rng(0)
    pa = rng.normal(0.0, 1.0, N_LINES)
    pb = pa + rng.normal(0.1, 3.0, N_LINES)  # mean +5.6 over 56 lines, SE ~22
    monkeypatch.setattr(compare, "_loo", _fake_loo({"A": (pa.sum(), pa, 0.2, 0), "B": (pb.sum(), pb, 0.2, 0)}))
    res = compare_versions("A", "B")
    assert res.verdict == "indistinguishable" and abs(res.elpd_diff) < 2 * res.diff_se
