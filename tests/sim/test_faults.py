"""Fault injection and the safety supervisor: every fault kind, both runners, the state machine, the brake, random schedules.

A short paper-path cell (800 samples, 1 ms) with a noisy laser is built once
(``fault_base`` in conftest.py); each test swaps the scenario's faults and
supervisor into it (the cell's arms and plans do not depend on them) and runs
DMC through ``run_loop``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs

from dualarm.coordination.sensor import LaserSensor, SensorConfig
from dualarm.coordination.supervisor import F_GATED, F_REACQUIRED, HOLD, PROTECTIVE_STOP, TRACKING
from dualarm.errors import ConfigError
from dualarm.sim.cell import build_cell
from dualarm.sim.closed_loop import make_controller, run_loop
from dualarm.sim.faults import faulted_cell, fault_metrics, laser_fault_arrays, stop_time_law, supervisor_events
from dualarm.task.scenario import FaultSpec, SupervisorSpec, load_scenario, scenario_from_dict

K = 800
T = 1e-3


@pytest.fixture(scope="module")
def base(fault_base):
    return fault_base


def run_with(base, faults, engine="fused", **sup):
    sc, cell, a = base
    s2 = sc.model_copy(update={"faults": [FaultSpec(**f) for f in faults], "supervisor": SupervisorSpec(**sup)})
    c2 = dataclasses.replace(cell, scenario=s2)
    return run_loop(c2, make_controller("dmc", c2, a), "dmc", s2.seed, "position", engine=engine)


def assert_safe(run, cell):
    """Nothing non-finite and nothing beyond the joint limits reached the slave's servos."""
    qc = run.q_slave_command
    assert np.isfinite(qc).all() and np.isfinite(run.q_slave).all()
    lo, hi = cell.slave.qlim
    assert np.all(qc >= lo - 1e-12) and np.all(qc <= hi + 1e-12)
    assert run.failure is None


def err_mm(run):
    return np.linalg.norm(run.error, axis=1) * 1e3


# ------------------------------------------------------------------ the schema
def test_fault_keys_validated():
    ok = scenario_from_dict({"faults": [{"kind": "outliers", "start_s": 0.5, "duration_s": 0.2, "probability": 0.2, "magnitude_mm": 5.0}]})
    assert ok.supervised and ok.faults[0].end_s == pytest.approx(0.7)
    for bad, word in [
        ({"kind": "blackout", "start_s": 1.0}, "needs duration_s"),
        ({"kind": "blackout", "start_s": 1.0, "duration_s": 0.0}, "duration_s"),
        ({"kind": "outliers", "start_s": 1.0, "duration_s": 0.1, "probability": 1.5, "magnitude_mm": 5.0}, "probability"),
        ({"kind": "nan", "start_s": -1.0, "duration_s": 0.1}, "start_s"),
        ({"kind": "blackout", "start_s": 1.0, "duration_s": 0.1, "latency_ms": 5.0}, "does not apply"),
        ({"kind": "melt", "start_s": 1.0}, "kind"),
    ]:
        with pytest.raises(ConfigError, match=word):
            scenario_from_dict({"faults": [bad]})
    assert not scenario_from_dict({}).supervised
    assert scenario_from_dict({"supervisor": {"enabled": True}}).supervised


def test_fault_outside_the_run_refused():
    sc = scenario_from_dict({"timing": {"samples": 500}, "faults": [{"kind": "blackout", "start_s": 0.4, "duration_s": 0.2}]})
    with pytest.raises(ConfigError, match=r"faults\[0\].duration_s.*after the run's end"):
        build_cell(sc)


def test_laser_fault_arrays_seeded():
    sc = scenario_from_dict({"seed": 5, "faults": [
        {"kind": "outliers", "start_s": 0.1, "duration_s": 0.5, "probability": 0.3, "magnitude_mm": 5.0},
        {"kind": "latency_spike", "start_s": 0.7, "duration_s": 0.1, "latency_ms": 40.0},
        {"kind": "blackout", "start_s": 0.9, "duration_s": 0.05},
        {"kind": "nan", "start_s": 1.0, "duration_s": 0.01},
        {"kind": "freeze", "start_s": 1.1, "duration_s": 0.02}]})
    m1, o1, l1 = laser_fault_arrays(sc, 2000, T, 3)
    m2, o2, l2 = laser_fault_arrays(sc, 2000, T, 3)
    assert np.array_equal(m1, m2) and np.array_equal(o1, o2, equal_nan=True) and np.array_equal(l1, l2)
    hit = np.linalg.norm(np.nan_to_num(o1[100:600]), axis=1)
    assert np.allclose(hit[hit > 0], 5e-3) and 0.2 < np.mean(hit > 0) < 0.4  # 30 % of 500 frames, 5 mm each
    assert np.all(o1[:100] == 0) and np.all(l1[700:800] == 40) and l1[699] == 3 and l1[800] == 3
    assert np.all(m1[900:950] == 1) and np.all(m1[1100:1120] == 2) and np.isnan(o1[1000:1010]).all()


def test_sensor_face_blackout_and_freeze():
    s = LaserSensor(SensorConfig(noise_std_m=1e-5), T, seed=1)
    s.set_frame_modes({2: "blackout", 3: "freeze", 4: "freeze"})
    Ts = np.eye(4)
    got = {}
    for k in range(6):
        s.acquire(k, Ts, np.array([0.0, 0.0, 0.1 + k * 1e-3]))
        m = s.poll(k)
        got[k] = None if m is None else m.position_m.copy()
    assert got[2] is None and s.blacked_out == 1 and s.frozen == 2
    assert np.array_equal(got[3], got[1]) and np.array_equal(got[4], got[1])  # the last delivered frame again
    assert got[5][2] == pytest.approx(0.105, abs=1e-4)
    with pytest.raises(ConfigError, match="frame_modes"):
        s.set_frame_modes({1: "melt"})


# ------------------------------------------------------------------ each fault kind
KINDS = {
    "blackout": {"kind": "blackout", "start_s": 0.3, "duration_s": 0.05},
    "latency_spike": {"kind": "latency_spike", "start_s": 0.3, "duration_s": 0.1, "latency_ms": 40.0},
    "nan": {"kind": "nan", "start_s": 0.3, "duration_s": 0.05},
    "outliers": {"kind": "outliers", "start_s": 0.3, "duration_s": 0.3, "probability": 0.3, "magnitude_mm": 5.0},
    "freeze": {"kind": "freeze", "start_s": 0.3, "duration_s": 0.05},
    "master_jump": {"kind": "master_jump", "start_s": 0.3, "offset_mm": [0.0, 0.0, 1.0]},
    "master_stop": {"kind": "master_stop", "start_s": 0.5, "decel_s": 0.05},
}


@pytest.fixture(scope="module")
def clean(base):
    return run_with(base, [], enabled=True)


@pytest.mark.parametrize("kind", list(KINDS))
def test_each_fault_kind_safe_and_engines_equal(base, clean, kind):
    fused = run_with(base, [KINDS[kind]], "fused")
    step = run_with(base, [KINDS[kind]], "stepwise")
    assert_safe(fused, base[1])
    for f in ("actual", "reference", "command", "q_slave", "q_slave_command", "supervisor_state", "frame_flag", "deviation_estimate"):
        assert np.array_equal(getattr(fused, f), getattr(step, f)), f
    assert fused.events == step.events and fused.sensor_stats == step.sensor_stats
    # the slave never loses the path in these short faults (the 1 mm slip aside, within 0.5 mm of the clean run)
    extra = 1.0 if kind == "master_jump" else 0.0
    assert err_mm(fused)[300:].max() < err_mm(clean)[300:].max() + 0.5 + extra, kind


def test_blackout_holds_and_recovers(base):
    r = run_with(base, [KINDS["blackout"]])
    st = r.supervisor_state
    assert np.all(st[:300] == TRACKING) and HOLD in st[300:360] and PROTECTIVE_STOP not in st
    assert st[-1] == TRACKING
    assert r.sensor_stats["blacked_out"] == 50
    kinds = [e["kind"] for e in r.events]
    assert kinds.count("fault_start") == 1 and kinds.count("fault_end") == 1
    assert any("tracking -> hold: data stale" in e["detail"] for e in r.events)


def test_nan_frames_dropped(base):
    r = run_with(base, [KINDS["nan"]])
    assert r.sensor_stats["non_finite"] == 50 and np.isfinite(r.deviation_estimate).all()


def test_gate_rejects_outliers(base, clean):
    r = run_with(base, [KINDS["outliers"]])
    sc = base[0].model_copy(update={"faults": [FaultSpec(**KINDS["outliers"])]})
    hit = np.linalg.norm(laser_fault_arrays(sc, K + 1, T, 2)[1], axis=1) > 0
    gated = r.frame_flag == F_GATED
    # every 5 mm outlier rejected (delivered 2 samples later), nothing else (the start-up's transient neither)
    assert np.array_equal(gated, np.roll(hit, 2)) and hit.sum() > 50
    assert np.abs(err_mm(r) - err_mm(clean))[300:700].max() < 0.02
    # without the gate (a huge gate_sigma) the same outliers reach the slave
    ungated = run_with(base, [KINDS["outliers"]], gate_sigma=1e6)
    assert np.abs(err_mm(ungated) - err_mm(clean))[300:700].max() > 0.3


def test_freeze_detected_as_stale(base):
    r = run_with(base, [{"kind": "freeze", "start_s": 0.3, "duration_s": 0.1}])
    assert r.sensor_stats["frozen"] == 100 and r.sensor_stats["frozen_rejected"] >= 97
    assert HOLD in r.supervisor_state[300:420]


def test_slip_reacquired_without_overshoot(base):
    r = run_with(base, [KINDS["master_jump"]])
    assert np.sum(r.frame_flag == F_REACQUIRED) == 1
    sc = base[0].model_copy(update={"faults": [FaultSpec(**KINDS["master_jump"])]})
    f = fault_metrics(sc, r, T)["faults"][0]
    assert f["recovery_s"] is not None and f["recovery_s"] < 0.3 and f["overshoot_fraction"] < 0.1
    # the slave ends on the slipped workpiece: its error is back to the pre-slip level
    assert err_mm(r)[-100:].max() < 0.1


def test_master_stop_slave_follows_to_rest(base):
    r = run_with(base, [KINDS["master_stop"]])
    moving = run_with(base, [], enabled=True)
    assert np.abs(np.diff(r.master_planned[560:], axis=0)).max() == 0.0  # the master's plan is at rest and stays
    assert np.abs(np.diff(moving.master_planned[560:], axis=0)).max() > 1e-5  # (it was not)
    # the master's end only vibrates (0.1 mm, 2 Hz: at most 1.3 um a sample), the torch with it
    assert np.abs(np.diff(r.master_actual[-100:], axis=0)).max() < 1.3e-6
    assert np.abs(np.diff(r.actual[-100:], axis=0)).max() < 2e-6
    assert err_mm(r)[500:].max() < 0.2  # the relative pose held while both came to rest
    tau = stop_time_law(100, 10, 20)
    assert tau[10] == 10 and np.all(np.diff(tau) >= 0) and tau[-1] == pytest.approx(20.0) and np.diff(tau)[30:].max() == 0


def test_long_blackout_protective_stop(base):
    sc, cell, _ = base
    r = run_with(base, [{"kind": "blackout", "start_s": 0.3, "duration_s": 0.3}], max_data_age_ms=100.0)
    st = r.supervisor_state
    k0 = int(np.flatnonzero(st == PROTECTIVE_STOP)[0])
    assert abs(k0 * T - (0.3 + 0.1)) <= 0.010  # within 10 ms of max_data_age_ms
    qd = np.diff(r.q_slave, axis=0) / T
    amax = sc.servo.max_acceleration_rad_s2
    allowed = np.abs(qd[k0 - 1]).max() / amax
    rest = int(np.flatnonzero(np.all(qd[k0:] == 0.0, axis=1))[0])
    assert rest * T <= allowed + T  # at rest within the time the acceleration limit allows (to a sample)
    assert (np.abs(np.diff(qd[k0 - 1 : k0 + rest + 1], axis=0)) / T).max() <= amax * (1 + 1e-9)
    assert st[-1] == TRACKING  # resumed after the blackout
    assert_safe(r, cell)
    # resume = false: it stays stopped, and the run says so
    r2 = run_with(base, [{"kind": "blackout", "start_s": 0.3, "duration_s": 0.3}], max_data_age_ms=100.0, resume=False)
    assert r2.supervisor_state[-1] == PROTECTIVE_STOP and np.abs(np.diff(r2.q_slave[-200:], axis=0)).max() == 0.0


def test_events_and_metrics_shape(base):
    r = run_with(base, [KINDS["blackout"], KINDS["outliers"] | {"start_s": 0.45}])
    for e in r.events:
        assert set(e) == {"t_s", "kind", "detail"}
    assert [e["t_s"] for e in r.events] == sorted(e["t_s"] for e in r.events)
    assert any(e["kind"] == "rejected_frames" for e in r.events)
    sc = base[0].model_copy(update={"faults": [FaultSpec(**KINDS["blackout"])]})
    m = fault_metrics(sc, r, T)
    assert sum(m["time_in_state_s"].values()) == pytest.approx((K + 1) * T)
    assert m["protective_stops"] == 0 and m["first_protective_stop_s"] is None
    ev = supervisor_events(sc, r.t_s, r.supervisor_state, r.supervisor_reason, r.frame_flag)
    assert [e["kind"] for e in ev if e["kind"] != "rejected_frames"][:2] == ["fault_start", "supervisor"]


def test_unsupervised_run_unchanged(base):
    """No faults, no supervisor: the run has no supervisor record, and enabling the supervisor on a clean run changes nothing it need not."""
    sc, cell, a = base
    plain = run_loop(cell, make_controller("dmc", cell, a), "dmc", sc.seed, "position")
    assert plain.supervisor_state is None and plain.events == []
    sup = run_with(base, [], enabled=True, gate_sigma=1e9)
    assert np.all(sup.supervisor_state == TRACKING) and sup.events == []
    for f in ("actual", "command", "q_slave_command", "deviation_estimate"):  # the supervisor's delivery is the loop's
        assert np.array_equal(getattr(sup, f), getattr(plain, f)), f


# ------------------------------------------------------------------ random schedules
_kinds = hs.sampled_from(list(KINDS))


@hs.composite
def schedules(draw):
    out = []
    for _ in range(draw(hs.integers(1, 4))):
        f = dict(KINDS[draw(_kinds)])
        f["start_s"] = draw(hs.floats(0.05, 0.7))
        if "duration_s" in f:
            f["duration_s"] = draw(hs.floats(0.001, 0.79 - f["start_s"]))
        if "probability" in f:
            f["probability"] = draw(hs.floats(0.0, 1.0))
        if "latency_ms" in f:
            f["latency_ms"] = draw(hs.floats(1.0, 300.0))
        if "offset_mm" in f:
            f["offset_mm"] = [draw(hs.floats(-3.0, 3.0)) for _ in range(3)]
        out.append(f)
    return out


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(schedules(), hs.floats(20.0, 200.0))
def test_random_fault_schedules(base, faults, max_age_ms):
    r = run_with(base, faults, max_data_age_ms=max_age_ms)
    assert_safe(r, base[1])
    assert np.isfinite(r.actual).all() and np.isfinite(r.command).all()
    again = run_with(base, faults, max_data_age_ms=max_age_ms)
    assert np.array_equal(r.q_slave_command, again.q_slave_command) and r.events == again.events


def test_faulted_cell_without_master_faults_is_the_cell(base):
    sc, cell, _ = base
    assert faulted_cell(cell) is cell
    assert load_scenario("seam-line-faults").supervised
