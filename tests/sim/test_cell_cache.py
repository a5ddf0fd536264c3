"""simulate() reuses the cell and the identified model per set of cell-defining parameters, with the same numbers."""

from __future__ import annotations

import numpy as np

from dualarm import load_scenario, simulate
from dualarm.report.metrics import without_timing
from dualarm.sim.cell_cache import CACHE, CellCache, cell_for, cell_key, uncached

SHORT = {"timing.samples": 200, "run.transient_s": 0.1}


def test_a_cached_simulate_equals_a_fresh_one_bit_for_bit():
    sc = load_scenario("paper").with_overrides(SHORT)
    with uncached():
        fresh = simulate(sc, ["dmc", "pid"])
    simulate(sc, ["dmc"])  # fills the cache
    hits = CACHE.hits
    again = simulate(sc, ["dmc", "pid"])
    assert CACHE.hits == hits + 1
    assert without_timing(again.metrics) == without_timing(fresh.metrics)
    for name in ("dmc", "pid"):
        np.testing.assert_array_equal(again[name].actual, fresh[name].actual)
    np.testing.assert_array_equal(again.step_response, fresh.step_response)
    # the result's model is its own: changing it leaves the cache's as it was
    again.step_response[:] = 0.0
    np.testing.assert_array_equal(simulate(sc, ["dmc"]).step_response, fresh.step_response)


def test_what_the_cell_carries_is_in_the_key():
    """The metrics' transient lives in the cell: two scenarios that differ only there get their own."""
    sc = load_scenario("paper").with_overrides(SHORT)
    other = sc.with_overrides({"run.transient_s": 0.15})
    assert cell_key(sc) != cell_key(other)
    cache = CellCache()
    assert cell_for(sc, cache)[0].transient_s == 0.1
    assert cell_for(other, cache)[0].transient_s == 0.15
    assert cache.builds == 2
    # the sensor, the weights and the seed are not (the sensor is set per run)
    cell, _ = cell_for(sc.with_overrides({"sensor.latency_ms": 7.0, "dmc.R": 5.0, "seed": 4}), cache)
    assert cache.builds == 2 and cell.scenario.sensor.latency_ms == 7.0 and abs(cell.sensor.latency_s - 0.007) < 1e-15
    assert simulate(other, ["dmc"]).transient_s == 0.15


def test_uncached_builds_every_time():
    sc = load_scenario("paper").with_overrides(SHORT)
    simulate(sc, ["dmc"])
    with uncached():
        b = CACHE.builds
        simulate(sc, ["dmc"])
        simulate(sc, ["dmc"])
        assert CACHE.builds == b + 2
