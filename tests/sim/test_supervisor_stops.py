"""The safety supervisor's protective stops for the slave's command: a singularity ahead, beyond the joint limits, beyond the speed limit.

Each check is provoked on the faults tests' short paper-path cell
(``fault_base``) by a threshold the run's own path crosses, and the sample it
stops at is predicted by an independent formulation: the clean run's joint
targets and states (the joint speeds replayed through the servo model), the
checks written again in NumPy, the manipulability from the Robotics Toolbox's
Jacobian (``Arm.manipulability``).  The run must stop at exactly that
sample, for that reason, brake to rest within the acceleration limits and
stay stopped, with every command finite and inside the joint limits.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dualarm.coordination.supervisor import (
    PROTECTIVE_STOP,
    R_JOINT_LIMIT,
    R_SINGULAR,
    R_SPEED,
    TRACKING,
)
from dualarm.robot.servo import JointServo
from dualarm.sim.closed_loop import make_controller, run_loop
from dualarm.task.scenario import SupervisorSpec

T = 1e-3


def run_with(base, engine="fused", **sup):
    sc, cell, a = base
    s2 = sc.model_copy(update={"faults": [], "supervisor": SupervisorSpec(enabled=True, **sup)})
    c2 = dataclasses.replace(cell, scenario=s2)
    return run_loop(c2, make_controller("dmc", c2, a), "dmc", s2.seed, "position", engine=engine)


def replay(base):
    """The supervised run with every command check off, its joint speeds replayed through the servo model, and the manipulabilities."""
    sc = base[0]
    r = run_with(base, min_manipulability=0.0, joint_limit_margin_deg=0.0, max_command_lead_ms=1e9)
    assert np.all(r.supervisor_state == TRACKING)
    s = sc.servo
    servo = JointServo(6, s.natural_frequency_hz, s.damping, T, s.max_velocity_rad_s, s.max_acceleration_rad_s2)
    servo.reset(r.q_slave[0])
    qd = np.zeros_like(r.q_slave)
    for k in range(len(r.q_slave) - 1):
        qd[k] = servo.qd
        servo.step(r.q_slave_command[k])
        assert np.array_equal(servo.q, r.q_slave[k + 1])  # the replay is the run's servo
    return r, qd


@pytest.fixture(scope="module")
def clean(fault_base):
    return replay(fault_base)


def first_stop(run):
    st = run.supervisor_state
    k = int(np.flatnonzero(st == PROTECTIVE_STOP)[0])
    assert st[k - 1] == TRACKING
    return k


def assert_braked(run, base, k_cmd):
    """From the command of sample k_cmd on: braked to rest within the acceleration limits, stopped for good, all finite and inside the limits."""
    sc, cell, _ = base
    amax = sc.servo.max_acceleration_rad_s2
    qd = np.diff(run.q_slave, axis=0) / T
    assert (np.abs(np.diff(qd[k_cmd - 1:], axis=0)) / T).max() <= amax * (1 + 1e-9)
    rest = int(np.flatnonzero(np.all(qd[k_cmd:] == 0.0, axis=1))[0])
    assert rest * T <= np.abs(qd[k_cmd - 1]).max() / amax + T  # as fast as the limit allows (to a sample)
    assert np.all(run.supervisor_state[k_cmd + 1:] == PROTECTIVE_STOP)  # final: the data stays good, it does not resume
    qc = run.q_slave_command
    lo, hi = cell.slave.qlim
    assert np.isfinite(qc).all() and np.all(qc >= lo) and np.all(qc <= hi) and run.failure is None


def test_singularity_ahead(fault_base_long):
    """Past the sine's crest the slave's wrist bends back: a manipulability floor its path crosses there."""
    base = fault_base_long
    cell = base[1]
    r0, qd = replay(base)
    w = np.array([cell.slave.manipulability(q) for q in r0.q_slave_command[:-1]])
    floor = 0.5 * (w[0] + w.min())  # the run starts above it and ends below
    k_exp = int(np.flatnonzero(w < floor)[0])
    assert 500 < k_exp < len(w) - 50 and np.abs(w - floor).min() > 1e-9
    r = run_with(base, min_manipulability=floor, singularity_lookahead_ms=0.0)
    assert first_stop(r) == k_exp + 1 and r.supervisor_reason[k_exp + 1] == R_SINGULAR  # the target of sample k_exp was not sent
    assert np.array_equal(r.q_slave_command[:k_exp], r0.q_slave_command[:k_exp])
    assert r.supervisor_why[1] == pytest.approx(w[k_exp], rel=1e-9)
    assert any("singularity ahead" in e["detail"] and "manipulability" in e["detail"] for e in r.events)
    assert_braked(r, base, k_exp)
    # looking 100 ms ahead at the joints' speed: the first target whose look-ahead posture is below the floor
    look = 0.1
    w_ahead = np.array([cell.slave.manipulability(q + v * look) for q, v in zip(r0.q_slave_command[:k_exp + 1], qd[:k_exp + 1])])
    assert np.abs(w_ahead - floor).min() > 1e-9
    k_ahead = int(np.flatnonzero((w[:k_exp + 1] < floor) | (w_ahead < floor))[0])
    assert k_ahead < k_exp - 10
    ra = run_with(base, min_manipulability=floor, singularity_lookahead_ms=look * 1e3)
    assert first_stop(ra) == k_ahead + 1 and ra.supervisor_reason[k_ahead + 1] == R_SINGULAR
    assert_braked(ra, base, k_ahead)


def test_joint_limit_ahead(fault_base, clean):
    """A margin the path enters: the target, or where the braked joints would rest, within it of a limit."""
    sc, cell, _ = fault_base
    r0, qd = clean
    lo, hi = cell.slave.qlim
    amax = sc.servo.max_acceleration_rad_s2
    qc, q = r0.q_slave_command[:-1], r0.q_slave[:-1]
    t_rest = np.abs(qd[:-1]).max(axis=1) / amax
    rest = q + 0.5 * qd[:-1] * t_rest[:, None]
    room = np.minimum(np.minimum(qc - lo, hi - qc), np.minimum(rest - lo, hi - rest)).min(axis=1)  # rad, per sample
    margin = 0.5 * (room[0] + room[100:].min())
    k_exp = int(np.flatnonzero(room < margin)[0])
    assert 100 < k_exp < 700 and np.abs(room - margin).min() > 1e-9
    r = run_with(fault_base, joint_limit_margin_deg=math.degrees(margin))
    assert first_stop(r) == k_exp + 1 and r.supervisor_reason[k_exp + 1] == R_JOINT_LIMIT
    assert any("beyond the joint limits" in e["detail"] and "): joint 5 at" in e["detail"] for e in r.events)
    assert_braked(r, fault_base, k_exp)
    # the stepwise runner is the same loop
    s = run_with(fault_base, "stepwise", joint_limit_margin_deg=math.degrees(margin))
    for f in ("q_slave", "q_slave_command", "supervisor_state", "supervisor_reason"):
        assert np.array_equal(getattr(r, f), getattr(s, f)), f
    assert r.events == s.events


def test_command_beyond_speed_limit(fault_base, clean):
    """A target farther than max_command_lead_ms at the joints' speed limit (the start-up's reference step, here)."""
    sc, _, _ = fault_base
    r0, _ = clean
    need = (np.abs(r0.q_slave_command[:-1] - r0.q_slave[:-1]) / sc.servo.max_velocity_rad_s).max(axis=1)  # s at full speed
    lead = 0.5 * need.max()
    k_exp = int(np.flatnonzero(need > lead)[0])
    assert k_exp >= 1
    r = run_with(fault_base, max_command_lead_ms=lead * 1e3)
    assert first_stop(r) == k_exp + 1 and r.supervisor_reason[k_exp + 1] == R_SPEED
    assert r.supervisor_why[1] == pytest.approx(need[k_exp], rel=1e-12)
    m = next(e["detail"] for e in r.events if e["kind"] == "supervisor")
    assert m.startswith("tracking -> protective_stop: a command beyond the joint speed limit") and "ms away" in m
    assert_braked(r, fault_base, k_exp)
