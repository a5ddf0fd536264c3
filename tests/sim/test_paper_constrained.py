"""Preset `paper-constrained`: with the limits inside the QP, QDMC settles faster than the PID, without overshoot, inside every limit."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.sim.cell import build_cell


@pytest.fixture(scope="module")
def constrained():
    return simulate(load_scenario("paper-constrained"))


def test_qdmc_settles_the_steps_faster_than_the_pid_without_overshoot(constrained):
    c = constrained.metrics["controllers"]
    q, p = c["qdmc"]["axes"], c["pid"]["axes"]
    for ax in "yz":
        assert q[ax]["settling_time_s"] is not None and p[ax]["settling_time_s"] is not None
        assert q[ax]["settling_time_s"] < 0.9 * p[ax]["settling_time_s"], ax  # more than 10 % sooner
        assert q[ax]["overshoot"] < 1e-5, ax  # below 1 um of the 80 mm step
    # the paper's x claim, in its units: the x error after the transient inside 0.1 mm
    assert q["x"]["max_abs_error_after_transient_mm"] < 0.1
    assert q["x"]["max_abs_error_after_transient_mm"] < p["x"]["max_abs_error_after_transient_mm"]


def test_qdmc_keeps_every_limit(constrained):
    lim = constrained.metrics["controllers"]["qdmc"]["limits"]
    assert lim["speed_violations"] == 0 and lim["joint_speed_violations"] == 0 and lim["workspace_violations"] == 0
    assert lim["qp_solves"] == constrained.scenario.samples and lim["qp_fallbacks"] == 0
    cmd = constrained["qdmc"].command[:-1]
    assert np.abs(np.diff(cmd, axis=0)).max() <= 0.5 * constrained.period_s * (1 + 1e-6) + 1e-9


def test_the_servos_never_reach_their_speed_or_acceleration_limit(constrained):
    """The slave's joint commands replayed through its servos: the recorded joints to the bit, and no joint ever limited."""
    sc = constrained.scenario
    servo = build_cell(sc).servo()
    for name in ("qdmc", "pid"):
        run = constrained[name]
        q, q_cmd = run.q_slave, run.q_slave_command
        servo.reset(q[0])
        limited = 0
        speed = acc = 0.0
        for k in range(len(q) - 1):
            qd0 = servo.qd
            np.testing.assert_array_equal(servo.step(q_cmd[k]), q[k + 1])
            limited += int(servo.limited.any())
            speed = max(speed, float(np.abs(servo.qd).max()))
            acc = max(acc, float(np.abs(servo.qd - qd0).max()) / sc.timing.period_s)
        assert limited == 0, name
        assert speed < sc.servo.max_velocity_rad_s and acc < sc.servo.max_acceleration_rad_s2, (name, speed, acc)


def test_paper_constrained_matches_its_golden_file(constrained, check_golden):
    """tests/data/golden/paper-constrained.json (see tests/sim/test_golden_presets.py for the bands)."""
    check_golden("paper-constrained", constrained)
