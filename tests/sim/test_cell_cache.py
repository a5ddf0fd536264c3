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


def test_the_masters_feedforward_is_computed_once_per_plan_and_each_call_gets_a_copy():
    import dataclasses

    from dualarm.sim.cell import _feedforward

    sc = load_scenario("paper").with_overrides(SHORT)
    cell, _ = cell_for(sc)
    s = sc.servo
    fresh = _feedforward(cell.q_master_plan, s.natural_frequency_hz, s.damping, cell.period_s)
    first = cell.master_feedforward()
    np.testing.assert_array_equal(first, fresh)
    # by the textbook: q + 2 zeta / wn q' + q'' / wn^2 by central differences, aimed at the next sample
    wn = 2 * np.pi * s.natural_frequency_hz
    q, T = cell.q_master_plan, cell.period_s
    k = 57
    qd = (q[k + 2] - q[k]) / (2 * T)
    qdd = ((q[k + 3] - q[k + 1]) / (2 * T) - (q[k + 1] - q[k - 1]) / (2 * T)) / (2 * T)
    np.testing.assert_allclose(first[k], q[k + 1] + 2 * s.damping / wn * qd + qdd / wn**2, rtol=0, atol=1e-9)
    first[:] = 0.0  # the caller's copy
    np.testing.assert_array_equal(cell.master_feedforward(), fresh)
    # another servo, or another plan: their own
    slow = sc.with_overrides({"servo.natural_frequency_hz": 5.0})
    other = dataclasses.replace(cell, scenario=slow)
    np.testing.assert_array_equal(other.master_feedforward(), _feedforward(q, 5.0, s.damping, T))
    shifted = dataclasses.replace(cell, q_master_plan=q + 0.01)
    np.testing.assert_array_equal(shifted.master_feedforward(), _feedforward(q + 0.01, s.natural_frequency_hz, s.damping, T))


def test_the_masters_feedforward_is_computed_once_and_anew_for_a_plan_changed_in_place(monkeypatch):
    import dataclasses

    from dualarm.sim import cell as cell_mod

    calls = []
    real = cell_mod._feedforward
    monkeypatch.setattr(cell_mod, "_feedforward", lambda *a: calls.append(1) or real(*a))
    cached, _ = cell_for(load_scenario("paper").with_overrides(SHORT))
    cell = dataclasses.replace(cached, q_master_plan=cached.q_master_plan.copy())  # the cache's cell stays as it is
    first = cell.master_feedforward()
    np.testing.assert_array_equal(cell.master_feedforward(), first)
    assert len(calls) == 1
    cell.q_master_plan[50:] += 0.05
    s = cell.scenario.servo
    np.testing.assert_array_equal(cell.master_feedforward(), real(cell.q_master_plan, s.natural_frequency_hz, s.damping, cell.period_s))
    assert len(calls) == 2
