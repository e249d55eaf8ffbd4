"""Speed of modal identification (pytest-benchmark; `make bench` reports medians).

Target (issue 3): PolyMAX up to order 60 plus LSFD on 28 FRFs x 11001 lines <= 10 s on one core. The ratio
to sdypy-EMA's LSCF and SDynPy's PolyPy on the same data is measured by analysis/identify_peers.py in one run
(the peers are not dependencies of the package).
"""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.frf.data import simulate
from bayespelvis.identify import polymax, rfp
from bayespelvis.identify._input import prepare
from bayespelvis.identify.lsfd import lsfd
from bayespelvis.model.cases import CASES


@pytest.fixture(scope="module")
def case7(model):
    return simulate(model, CASES[7].theta(model), "modal", noise=True, rng=np.random.default_rng(2014))


@pytest.mark.benchmark(group="identify-28x11001")
def test_polymax_order60_with_lsfd(benchmark, case7):
    r = benchmark.pedantic(lambda: polymax(case7, order_max=60, uncertainty=False), rounds=3, iterations=1)
    assert r.n_modes >= 16


@pytest.mark.benchmark(group="identify-28x11001")
def test_polymax_order60_one_band(benchmark, case7):
    benchmark.pedantic(lambda: polymax(case7, order_max=60, subbands=None, uncertainty=False), rounds=3, iterations=1)


@pytest.mark.benchmark(group="identify-28x11001")
def test_rfp_order60_with_lsfd(benchmark, case7):
    benchmark.pedantic(lambda: rfp(case7, order_max=60, uncertainty=False), rounds=3, iterations=1)


@pytest.mark.benchmark(group="identify-28x11001")
def test_lsfd_18_modes(benchmark, model, case7):
    from bayespelvis.modal.exact import exact_poles

    poles = exact_poles(model, CASES[7].theta(model)).upper
    b = prepare(case7)
    benchmark(lambda: lsfd(b, poles))
