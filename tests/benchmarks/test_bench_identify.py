"""Speed of modal identification (pytest-benchmark; `make bench` reports medians).

Targets (issues 3 and 12), on this shared 2-core VM: PolyMAX at its defaults (orders 2-60, sub-bands, output-error
refinement, modes from the fit error, LSFD, standard deviations) on 28 FRFs x 11001 lines (0-550 Hz) <= 10 s;
poleres (free partners, output error of all 36 poles) from that PolyMAX result <= 30 s. The data are those of
``bayespelvis simulate --case 7 --noise --seed 1``. The ratio to sdypy-EMA's LSCF and SDynPy's PolyPy on the same
data is measured by analysis/identify_peers.py in one run (the peers are not dependencies of the package).
"""

from __future__ import annotations

import numpy as np
import pytest

from bayespelvis.frf.data import simulate
from bayespelvis.identify import polymax, rfp
from bayespelvis.identify._input import prepare
from bayespelvis.identify.lsfd import lsfd
from bayespelvis.identify.poleres import poleres
from bayespelvis.model.cases import CASES

POLYMAX_TARGET_S = 10.0
POLERES_TARGET_S = 30.0


def only_when_benchmarking(benchmark) -> None:
    """The default suite (benchmarks disabled) runs these fits in tests/identify/test_defaults.py already."""
    if benchmark.disabled:
        pytest.skip("benchmark only (make bench); the same call is tested in tests/identify/test_defaults.py")


@pytest.fixture(scope="module")
def case7(model):
    return simulate(model, CASES[7].theta(model), "modal", noise=True, rng=np.random.default_rng(1))


@pytest.fixture(scope="module")
def case7_polymax(case7):
    return polymax(case7)


@pytest.mark.benchmark(group="identify-28x11001")
def test_polymax_defaults(benchmark, case7):
    only_when_benchmarking(benchmark)
    r = benchmark.pedantic(lambda: polymax(case7), rounds=3, iterations=1)
    assert r.n_modes == 18
    if benchmark.stats is not None:
        assert benchmark.stats.stats.median <= POLYMAX_TARGET_S


@pytest.mark.benchmark(group="identify-28x11001")
def test_polymax_equation_error_only(benchmark, case7):
    benchmark.pedantic(lambda: polymax(case7, refine=False, add_modes=0, uncertainty=False), rounds=3, iterations=1)


@pytest.mark.benchmark(group="identify-28x11001")
def test_polymax_one_band(benchmark, case7):
    only_when_benchmarking(benchmark)
    benchmark.pedantic(lambda: polymax(case7, subbands=None, uncertainty=False), rounds=3, iterations=1)


@pytest.mark.benchmark(group="identify-28x11001")
def test_rfp_defaults(benchmark, case7):
    only_when_benchmarking(benchmark)
    r = benchmark.pedantic(lambda: rfp(case7), rounds=3, iterations=1)
    assert r.n_modes == 18


@pytest.mark.benchmark(group="identify-28x11001")
def test_poleres_from_polymax(benchmark, case7, request):
    only_when_benchmarking(benchmark)
    start = request.getfixturevalue("case7_polymax")
    r = benchmark.pedantic(lambda: poleres(case7, start=start), rounds=2, iterations=1)
    assert r.n_modes == 18
    if benchmark.stats is not None:
        assert benchmark.stats.stats.median <= POLERES_TARGET_S


@pytest.mark.benchmark(group="identify-28x11001")
def test_lsfd_18_modes(benchmark, model, case7):
    from bayespelvis.modal.exact import exact_poles

    poles = exact_poles(model, CASES[7].theta(model)).upper
    b = prepare(case7)
    benchmark(lambda: lsfd(b, poles))
