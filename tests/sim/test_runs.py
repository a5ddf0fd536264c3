"""simulate(workers=...): the controllers' closed loops in threads give what one after another gives, bit for bit."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.control import DMC
from dualarm.errors import ConfigError
from dualarm.report.metrics import without_timing
from dualarm.sim import closed_loop, runs

SHORT = {"timing.samples": 300, "run.transient_s": 0.1}


def _same(a, b, path: str) -> None:
    """Every field equal: arrays bit for bit (NaN where NaN), dtypes and shapes included."""
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, path
        assert np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"), path
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for k in a:
            _same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{path}[{i}]")
    else:
        assert a == b, (path, a, b)


def _runs_equal(serial, threaded) -> None:
    assert list(serial.runs) == list(threaded.runs)
    for name in serial.runs:
        s, t = dataclasses.asdict(serial.runs[name]), dataclasses.asdict(threaded.runs[name])
        assert s.pop("step_time_s").shape == t.pop("step_time_s").shape  # the only field that is a clock
        _same(s, t, name)
    assert without_timing(serial.metrics) == without_timing(threaded.metrics)


class _Threads:
    """Which thread ran each closed loop (run_loop wrapped)."""

    def __init__(self, monkeypatch, meet: int = 0):
        """``meet`` > 0: that many runs in the pool's threads wait for each other before their loops, so they overlap."""
        self.by_name: dict[str, str] = {}
        real = closed_loop.run_loop
        barrier = threading.Barrier(meet) if meet else None

        def spy(cell, controller, name, *a, **kw):
            self.by_name[name] = threading.current_thread().name
            if barrier is not None and self.by_name[name].startswith("dualarm-run"):
                barrier.wait(timeout=120)  # broken (the test fails) unless all of them are running at once
            return real(cell, controller, name, *a, **kw)

        monkeypatch.setattr(closed_loop, "run_loop", spy)


class Proportional:
    name = "p"

    def reset(self, y0, u0):
        pass

    def step(self, y, reference):
        return reference[0] + 0.5 * (reference[0] - y)


@pytest.mark.parametrize("preset", ["paper-limited", "paper-orientation", "paper-dynamics"])
def test_threads_give_the_serial_runs_bit_for_bit(preset, monkeypatch):
    """DMC, QDMC (joint-speed limits, pose and position) and PID, kinematic and physics plant: every recorded array and metric."""
    sc = load_scenario(preset).with_overrides(SHORT)
    serial = simulate(sc, workers=1)
    seen = _Threads(monkeypatch, meet=len(sc.run.controllers))
    threaded = simulate(sc, workers=len(sc.run.controllers))
    _runs_equal(serial, threaded)
    n = len(sc.run.controllers)
    assert [c["step_time_us"]["runs_at_once"] for c in threaded.metrics["controllers"].values()] == [n] * n
    assert [c["step_time_us"]["runs_at_once"] for c in serial.metrics["controllers"].values()] == [1] * n
    # they did run in the pool's threads, not here
    assert set(seen.by_name) == set(sc.run.controllers)
    assert all(t.startswith("dualarm-run") for t in seen.by_name.values()), seen.by_name
    # and again: nothing the threads shared was changed by them (the cell, the cached models and controllers)
    _runs_equal(serial, simulate(sc, workers=1))


def test_a_python_controller_runs_here_while_the_fused_ones_run_in_threads(monkeypatch):
    sc = load_scenario("paper").with_overrides(SHORT)
    d = sc.dmc
    mine = DMC(simulate(sc, ["dmc"]).step_response, d.P, d.M, Q=d.Q, R=d.R, h=d.h, alpha=d.alpha)
    serial = simulate(sc, ["dmc", Proportional(), "pid"], workers=1)
    seen = _Threads(monkeypatch)
    threaded = simulate(sc, ["dmc", Proportional(), "pid"], workers=2)
    _runs_equal(serial, threaded)
    main = threading.main_thread().name
    assert seen.by_name["p"] == main
    assert seen.by_name["dmc"].startswith("dualarm-run") and seen.by_name["pid"].startswith("dualarm-run")
    # one DMC object given twice must not run twice at the same time: both in this thread, one after another
    seen.by_name.clear()
    simulate(sc, [mine, mine], workers=2)
    assert set(seen.by_name.values()) == {main} and len(seen.by_name) == 2
    # workers = 1: all here
    seen.by_name.clear()
    simulate(sc, ["dmc", "pid"], workers=1)
    assert set(seen.by_name.values()) == {main}


class Broken:
    name = "broken"

    def reset(self, y0, u0):
        pass

    def step(self, y, reference):
        return np.full(3, np.nan)


def test_the_first_error_in_the_controllers_order_is_raised_as_serially():
    sc = load_scenario("paper").with_overrides(SHORT)
    for workers in (1, 2):
        with pytest.raises(ConfigError, match=r"broken: step\(\) returned u\[0\] = nan"):
            simulate(sc, ["dmc", Broken(), "pid"], workers=workers)


@pytest.mark.parametrize("bad", [0, -1, 1.5, "2", True])
def test_workers_must_be_a_positive_integer(bad):
    with pytest.raises(ConfigError, match="must be an integer >= 1") as exc:
        simulate(load_scenario("paper").with_overrides(SHORT), workers=bad)
    assert exc.value.field == "workers"


def test_the_fused_runner_releases_the_gil():
    """What makes the threads run at the same time: the fused runner is compiled with nogil (a kernel it calls holds no GIL of its own)."""
    from dualarm.sim import loop

    assert loop.run_fused.targetoptions.get("nogil") is True
    assert loop.run_fused.targetoptions.get("nopython") is True


def test_the_default_is_one_thread_a_fused_run_at_most_the_cpus(monkeypatch):
    monkeypatch.setattr(runs, "usable_cpus", lambda: 2)
    assert [runs.default_workers(n) for n in (0, 1, 2, 3, 5)] == [1, 1, 2, 2, 2]
    # run_all: values in order, the concurrent jobs in threads
    names = []

    def job(i):
        def f():
            names.append((i, threading.current_thread().name))
            return i * i
        return f

    assert runs.run_all([job(i) for i in range(4)], [True, False, True, True], None) == [0, 1, 4, 9]
    where = dict(names)
    assert where[1] == threading.main_thread().name
    assert all(where[i].startswith("dualarm-run") for i in (0, 2, 3))


def test_qp_iteration_stats_equal_numpys_histogram_median_and_percentile():
    from dualarm.sim.closed_loop import qp_iteration_stats

    edges = [0, 1, 2, 5, 10, 20, 50, 100, 200, 500, 10**9]
    rng = np.random.default_rng(3)
    cases = [np.array([7]), np.array([0, 1, 2, 4, 5, 9, 10, 499, 500, 501, 10**6]), rng.integers(0, 700, 2001), rng.integers(0, 3, 10)]
    for it in cases:
        got = qp_iteration_stats(it)
        hist, _ = np.histogram(it, bins=edges)
        assert list(got["histogram"].values()) == hist.tolist() and sum(hist) == it.size
        assert list(got["histogram"])[:3] == ["0-0", "1-1", "2-4"] and list(got["histogram"])[-1] == ">=500"
        assert got["median"] == float(np.median(it)) and got["p99"] == float(np.percentile(it, 99))
        assert got["max"] == int(it.max()) and got["max_after_first"] == int((it[1:] if it.size > 1 else it).max())
    assert qp_iteration_stats(np.zeros(0, dtype=np.int64)) == {}


def test_the_physics_arms_asked_for_by_two_threads_at_once_are_built_once():
    import time

    from dualarm.sim import physics_stage

    built = []

    def build():
        built.append(threading.current_thread().name)
        time.sleep(0.05)  # long enough for the other thread to ask meanwhile
        return object()

    key = ("test-only", threading.get_ident(), time.perf_counter_ns())
    got = []
    threads = [threading.Thread(target=lambda: got.append(physics_stage._kept(key, build))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(built) == 1 and len(got) == 2 and got[0] is got[1]
    physics_stage._KEPT.pop(key, None)


def test_threads_building_their_physics_arms_afresh_give_the_serial_runs():
    from dualarm.sim.cell_cache import uncached

    sc = load_scenario("paper-dynamics").with_overrides(SHORT)
    with uncached():
        serial = simulate(sc, workers=1)
        threaded = simulate(sc, workers=2)
    _runs_equal(serial, threaded)
