"""The nested-sampling weighing of the final two refits: which Bayes factor the decision takes, and when none."""

from __future__ import annotations

import numpy as np
import pytest

import bayespelvis.diagnose.select as select
from bayespelvis.bayes.evidence import EDGE_MASS_LIMIT, Evidence
from bayespelvis.diagnose.select import Refit, with_nested

NAN = float("nan")


def _refit(**fields) -> Refit:
    base = dict(candidate=None, model=None, names=(), map=None, theta=np.zeros(1), log_z=0.0, log_bayes_factor=5.0)
    return Refit(**{**base, **fields})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("importance", "reliable", "nested", "decision"),
    [
        (4.0, True, 3.0, 3.0),  # nested sampling ran: it decides
        (4.0, True, NAN, 4.0),  # not run: importance sampling where it is reliable
        (4.0, False, NAN, 5.0),  # neither: Laplace
        (4.0, False, 2.0, 2.0),
    ],
)
def test_the_decision_takes_nested_then_reliable_importance_then_laplace(importance, reliable, nested, decision):
    r = _refit(log_bayes_factor_importance=importance, importance_reliable=reliable, log_bayes_factor_nested=nested)
    assert r.log_bayes_factor_decision == decision


def _evidence(log_z: float, edge: float) -> Evidence:
    return Evidence(log_z, 0.3, "nested (box)", 30.0, 1000, edge_mass=edge, half_width=8.0)


@pytest.mark.parametrize(
    ("edge_refit", "edge_base", "log_bf"),
    [
        (0.0, 0.0, 7.0),
        (2 * EDGE_MASS_LIMIT, 0.0, NAN),  # the refit's box cut its posterior: no nested Bayes factor
        (0.0, 2 * EDGE_MASS_LIMIT, NAN),  # the baseline's did
        (np.inf, 0.0, NAN),  # the refit's run ended at its call budget
        (NAN, 0.0, NAN),
    ],
)
def test_a_box_that_held_too_little_gives_no_nested_bayes_factor(monkeypatch, edge_refit, edge_base, log_bf):
    monkeypatch.setattr(select, "nested_log_evidence_box", lambda post, res, rng: _evidence(107.0, edge_refit))
    r = with_nested(_refit(posterior=object()), _evidence(100.0, edge_base), np.random.default_rng(0))
    assert r.nested is not None and np.array_equal([r.nested.edge_mass], [edge_refit], equal_nan=True)
    assert np.array_equal([r.log_bayes_factor_nested], [log_bf], equal_nan=True)
    assert r.log_bayes_factor_decision == (5.0 if np.isnan(log_bf) else log_bf)
