"""Yields, their intervals, the loosest class and the failure shares of the Monte Carlo."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from rackqc.design import montecarlo, scatter
from rackqc.design.montecarlo import Process, Tally


def test_wilson_interval_covers_as_a_binomial_does():
    """Of many binomial draws at p = 0.9 and n = 400, the 95 % interval holds p about 95 % of the time."""
    rng = np.random.default_rng(0)
    hits = [lo <= 0.9 <= hi for lo, hi in (montecarlo.wilson_interval(k, 400) for k in rng.binomial(400, 0.9, 4000))]
    assert np.mean(hits) == pytest.approx(0.95, abs=0.015)
    assert all(math.isnan(x) for x in montecarlo.wilson_interval(0, 0))
    lo, hi = montecarlo.wilson_interval(1000, 1000)
    assert hi == 1.0 and lo == pytest.approx(1 - stats.chi2.ppf(0.95, 1) / 1000, rel=0.01)


def _tally(flank_class, passed, n=1000):
    t = Tally(f"class {flank_class}", flank_class)
    t.racks, t.passed, t.failed = n, passed, n - passed
    return t


def test_loosest_class_needs_the_interval_above_target_for_every_finer_class():
    tallies = [_tally(4, 1000), _tally(5, 998), _tally(6, 993), _tally(7, 999), _tally(8, 900)]
    # Class 6's interval reaches below 0.99 (993 of 1000): class 7 is not offered although it looks better.
    assert montecarlo.loosest_class(tallies, 0.99) == 5
    assert montecarlo.loosest_class(tallies, 0.5) == 8
    assert montecarlo.loosest_class([_tally(4, 500)], 0.99) is None


@pytest.fixture(scope="module")
def model(product, racks):
    return scatter.fit_scatter(product, racks)


def test_same_seed_same_yield_and_threads_do_not_matter(product, model):
    procs = [Process("plant", {})]
    a = montecarlo.simulate(product, model, procs, 3000, seed=5, threads=1)["plant"]
    b = montecarlo.simulate(product, model, procs, 3000, seed=5, threads=2)["plant"]
    c = montecarlo.simulate(product, model, procs, 3000, seed=6, threads=2)["plant"]
    assert (a.passed, a.failed) == (b.passed, b.failed)
    assert (a.passed, a.failed) != (c.passed, c.failed)


def test_finer_classes_yield_more_and_shares_name_the_driver(product, model):
    quantiles = scatter.pilot_quantiles_um(product, model)
    procs = [Process(f"class {a}", scatter.class_scales(product, quantiles, a), a) for a in (5, 8, 11)]
    procs.append(Process("plant", {}))
    tallies = montecarlo.simulate(product, model, procs, 4000, seed=1, shares_of="plant")
    yields = [tallies[f"class {a}"].yield_ for a in (5, 8, 11)]
    assert yields[0] > yields[1] > yields[2]
    plant = tallies["plant"]
    assert 0 < plant.failed < plant.racks and plant.judged == plant.racks
    shares = plant.shares()
    # The sample plant's roll fails come from the helix angles (seed eq. 12-14: roll follows the L/R
    # helix difference); the pressure-angle trends drive nothing at these limits.
    assert max(shares, key=shares.get) in ("helix_l", "helix_r")
    assert shares["press_l_trend"] < 0.02
    assert all(0 <= s <= 1 for s in shares.values())
    lo, hi = plant.interval
    assert lo < plant.yield_ < hi and not math.isnan(lo)
