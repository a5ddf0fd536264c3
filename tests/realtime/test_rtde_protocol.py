"""The emulator's parts without sockets: RTDE's wire format, the script's register protocol, the dashboard, the host rule."""

from __future__ import annotations

import math
import socket
import struct

import numpy as np
import pytest

from dualarm.errors import ConfigError
from dualarm.realtime import rtde_protocol as rp
from dualarm.realtime.emulator import (
    DONE,
    READY,
    SERVOJ,
    STOP_SCRIPT,
    STOPJ,
    Emulator,
    check_host,
)
from dualarm.realtime.interface import (
    InProcessRobot,
    KinematicJoints,
    RobotInterface,
    RobotLost,
)
from dualarm.robot.servo import JointServo

Q0 = np.radians([0.0, -60.0, 90.0, -30.0, 90.0, -90.0])


def _servo():
    return JointServo(6, 8.0, 0.7, 0.002, 3.0, 50.0)


def test_variable_types_and_recipe_layout():
    assert rp.variable_type("actual_q", "output") == "VECTOR6D"
    assert rp.variable_type("output_int_register_0", "output") == "INT32"
    assert rp.variable_type("input_double_register_10", "input") == "DOUBLE"
    assert rp.variable_type("input_double_register_10", "output") == "NOT_FOUND"  # an input is not an output
    assert rp.variable_type("no_such_variable", "output") == "NOT_FOUND"
    assert rp.names_of(b"input_int_register_0,input_double_register_0,") == ["input_int_register_0", "input_double_register_0"]
    st = rp.recipe_struct(["INT32", "VECTOR6D", "UINT32", "DOUBLE"])
    assert st.size == 4 + 48 + 4 + 8  # big-endian, unpadded
    assert [rp.TYPE_SIZES[t] for t in ("VECTOR6D", "VECTOR3D", "INT32", "VECTOR6INT32")] == [6, 3, 1, 6]


def test_package_round_trip_over_a_socket_pair():
    a, b = socket.socketpair()
    try:
        payload = bytes([3]) + struct.pack(">i6d", 11, *Q0)
        a.sendall(rp.package(rp.DATA, payload) + rp.package(rp.START))
        b.settimeout(1.0)
        assert rp.read_package(b) == (rp.DATA, payload)
        assert rp.read_package(b) == (rp.START, b"")
        a.close()
        with pytest.raises(ConnectionError):
            rp.read_package(b)
    finally:
        b.close()


def test_script_register_protocol():
    emu = Emulator("127.0.0.1", KinematicJoints(_servo(), Q0))  # not started: no sockets
    emu._script_step()
    assert emu.int_out[0] == 0  # no script: not ready
    emu.program_running = True
    emu._script_step()
    assert emu.int_out[0] == READY
    target = Q0 + 0.05
    emu.int_in[0], emu.dbl_in[:6] = SERVOJ, target
    for _ in range(400):  # 0.8 s: the 8 Hz servo settles
        emu._script_step()
        emu.joints.step(emu.target)
    assert emu.int_out[0] == READY  # streaming: ready for the next one
    np.testing.assert_allclose(emu.joints.q, target, atol=1e-4)
    emu.dbl_in[:6] = np.nan  # a non-finite target is not taken
    emu._script_step()
    np.testing.assert_array_equal(emu.target, target)
    emu.int_in[0] = STOPJ  # a non-streaming command: done, the arm held where it is
    emu._script_step()
    assert emu.int_out[0] == DONE
    np.testing.assert_array_equal(emu.target, emu.joints.q)
    emu.int_in[0] = 0  # the client clears the command: ready again
    emu._script_step()
    assert emu.int_out[0] == READY
    emu.int_in[0] = STOP_SCRIPT
    emu._script_step()
    assert not emu.program_running and emu.int_out[0] == 0


def test_dashboard_answers_what_ur_rtde_checks():
    emu = Emulator("127.0.0.1", KinematicJoints(_servo(), Q0), model="UR5")
    assert emu._dashboard_reply("get serial number").isdigit()
    assert emu._dashboard_reply("PolyscopeVersion").startswith("URSoftware 5.")
    assert emu._dashboard_reply("get robot model") == "UR5"
    emu.program_running = True
    assert emu._dashboard_reply("programState").startswith("PLAYING")
    assert emu._dashboard_reply("stop") == "Stopped" and not emu.program_running
    assert emu._dashboard_reply("frobnicate").startswith("could not understand")


def test_host_rule():
    assert check_host("127.0.0.2", False) == "127.0.0.2"
    assert check_host("::1", False) == "::1"
    assert check_host("192.0.2.7", True) == "192.0.2.7"
    with pytest.raises(ConfigError, match="--allow-remote"):
        check_host("192.0.2.7", False)
    with pytest.raises(ConfigError, match="not an IP address"):
        check_host("robot.local", False)


def test_in_process_robot_is_the_servo_and_follows_the_contract():
    robot = InProcessRobot(_servo(), Q0)
    assert isinstance(robot, RobotInterface)
    ref = _servo()
    ref.reset(Q0)
    for k in range(50):
        u = Q0 + 0.01 * math.sin(0.1 * k)
        robot.command(u)
        ref.step(u)
    q, qd, t = robot.read_state()
    np.testing.assert_array_equal(q, ref.q)
    np.testing.assert_array_equal(qd, ref.qd)
    assert t == pytest.approx(50 * 0.002)
    robot.close()
    with pytest.raises(RobotLost):
        robot.read_state()


def test_physics_plant_behind_the_emulator():
    from dualarm.plant.physics import PhysicsArm
    from dualarm.robot.arm import Arm
    from dualarm.robot.dynamics import arm_dynamics

    emu = Emulator("127.0.0.1", PhysicsArm(arm_dynamics(Arm("UR5")), 0.002, Q0))
    emu.program_running = True
    target = Q0 + math.radians(2.0)
    emu.int_in[0], emu.dbl_in[:6] = SERVOJ, target
    for _ in range(500):  # 1 s
        emu._script_step()
        emu.joints.step(emu.target)
    # PD drives with gravity compensation and friction: near the target, not on it
    assert np.max(np.abs(emu.joints.q - target)) < math.radians(0.5)
    assert np.max(np.abs(emu.joints.q - Q0)) > math.radians(1.5)


def test_emulated_arm_of_a_multi_rate_scenario_steps_as_the_simulation_steps_it():
    """emulate-robot --scenario ur5-rtde-multirate: the joints advance at the scenario's 1 ms plant period, two plant periods
    per 2 ms target (held), the very servos of `run`'s cell (the same kernel on the same constants: equal bit for bit)."""
    import argparse
    from pathlib import Path

    from dualarm import load_scenario
    from dualarm.cli.emulate import build
    from dualarm.sim.cell import build_cell

    path = Path(__file__).resolve().parents[2] / "scenarios" / "ur5-rtde-multirate.toml"
    args = argparse.Namespace(model=None, host="127.0.0.1", plant=None, allow_remote=False, scenario=str(path), arm="slave",
                              home_deg=None, rt_priority=0, quiet=True)
    emu = build(args)
    assert emu.joints.substeps == 2 and emu.joints.plant_period_s == pytest.approx(0.001, rel=1e-15)
    cell = build_cell(load_scenario(path))
    ref = cell.servo()
    ref.reset(cell.q_slave_home)
    np.testing.assert_array_equal(emu.joints.q, cell.q_slave_home)
    for k in range(100):
        u = cell.q_slave_home + 0.2 * math.sin(0.05 * k)  # a moving target
        emu.joints.step(u)
        ref.step(u)
        np.testing.assert_array_equal(emu.joints.q, ref.q)
        np.testing.assert_array_equal(emu.joints.qd, ref.qd)
