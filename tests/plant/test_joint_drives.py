"""The arm's joint drives in MuJoCo: gravity compensation, friction offsets, torque limits, the computed-torque check drive."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm.errors import ConfigError
from dualarm.plant.physics import PhysicsArm
from dualarm.robot import Arm, JointServo
from dualarm.robot.dynamics import arm_dynamics


@pytest.fixture(scope="module")
def puma():
    arm = Arm("Puma560")
    return arm, arm_dynamics(arm)


def test_gains_from_reflected_inertia_and_the_arm_held_still_by_gravity_compensation(puma):
    arm, dyn = puma
    p = PhysicsArm(dyn, 1e-3, arm.q_home, substeps=2, bandwidth_hz=8.0, damping=0.7)
    J = np.diag(p.mass_matrix(arm.q_home))
    wn = 2 * np.pi * 8.0
    assert np.allclose(p.kp, J * wn**2, rtol=1e-15) and np.allclose(p.kv, 2 * 0.7 * wn * J, rtol=1e-15)
    assert np.all(J > dyn.armature)  # link inertia on top of the motor's
    for _ in range(300):
        p.step(arm.q_home)
    assert np.abs(p.q - arm.q_home).max() < 1e-10  # the friction constraint's solver leaves ~4e-12 rad
    assert np.allclose(p.torque, p.gravity(arm.q_home), atol=1e-6)  # all the drive does at rest: hold the weight
    assert abs(p.torque[1]) > 10.0  # the shoulder carries the arm


def test_coulomb_friction_leaves_an_offset_inside_its_deadband_and_none_without_it(puma):
    arm, dyn = puma
    qc = arm.q_home + np.radians(0.5)
    off = {}
    for friction in (True, False):
        p = PhysicsArm(dyn, 1e-3, arm.q_home, substeps=2, friction=friction)
        for _ in range(1500):
            p.step(qc)
        off[friction] = np.abs(qc - p.q)
    band = dyn.coulomb / p.kp  # kp e must exceed the Coulomb torque for the joint to move on
    assert np.all(off[True] <= band * 1.05)
    assert np.any(off[True] > 0.3 * band)  # stuck short of the set-point: a steady-state offset
    assert off[False].max() < 1e-7


def test_torques_never_exceed_their_limits(puma):
    arm, dyn = puma
    p = PhysicsArm(dyn, 1e-3, arm.q_home, substeps=2)
    peak = np.zeros(6)
    for _ in range(200):
        p.step(arm.q_home + np.radians(20.0))
        peak = np.maximum(peak, np.abs(p.torque))
    assert np.all(peak <= dyn.torque_limit * (1 + 1e-12))
    assert np.any(np.isclose(peak, dyn.torque_limit, rtol=1e-12)) and np.any(p.limited | (peak >= dyn.torque_limit * (1 - 1e-12)))


def test_computed_torque_drive_is_the_kinematic_servo(puma):
    """Every joint q'' = wn^2 (q_cmd - q) - 2 zeta wn q' exactly (decoupled): equal to the ZOH servo to 0.3 % of the step (10 substeps, first order in the step)."""
    arm, dyn = puma
    q0 = arm.q_home
    qc = q0 + np.radians([0.1, -0.1, 0.1, 0.2, -0.2, 0.2])
    p = PhysicsArm(dyn, 1e-3, q0, substeps=10, friction=False, drive="computed_torque")
    s = JointServo(6, 8.0, 0.7, 1e-3)
    s.reset(q0)
    err = 0.0
    for _ in range(300):
        err = max(err, np.abs(p.step(qc) - s.step(qc)).max())
    assert err < 3e-3 * np.abs(qc - q0).max()


def test_feedforward_follows_a_planned_motion(puma):
    """The master's drive: set-points half-way along a plan plus its inverse dynamics track it to within the Coulomb deadband, 10x better than the set-points alone."""
    arm, dyn = puma
    T, n = 1e-3, 600
    t = np.arange(n + 1) * T
    q = arm.q_home + 0.2 * (1 - np.cos(2 * np.pi * t))[:, None] * np.array([1, 0.5, -0.5, 1, 1, 1])  # starts at rest
    qd = np.gradient(q, T, axis=0)
    qdd = np.gradient(qd, T, axis=0)
    p = PhysicsArm(dyn, T, q[0], substeps=2)
    ff = p.feedforward(q, qd, qdd)
    err_ff = err_none = 0.0
    p2 = PhysicsArm(dyn, T, q[0], substeps=2)
    for k in range(n):
        mid = 0.5 * (q[k] + q[k + 1])
        err_ff = max(err_ff, np.abs(p.step(mid, 0.5 * (ff[k] + ff[k + 1])) - q[k + 1]).max())
        err_none = max(err_none, np.abs(p2.step(q[k + 1]) - q[k + 1]).max())
    assert err_ff < 0.1 * err_none  # measured 2.8e-3 against 3.8e-2 rad
    assert err_ff <= 1.05 * np.max(dyn.coulomb / p.kp)  # what is left is the friction's deadband


def test_bad_settings_name_their_field(puma):
    arm, dyn = puma
    with pytest.raises(ConfigError, match="plant.drive"):
        PhysicsArm(dyn, 1e-3, arm.q_home, drive="magic")
    with pytest.raises(ConfigError, match="plant.substeps"):
        PhysicsArm(dyn, 1e-3, arm.q_home, substeps=0)


def test_a_fresh_arm_runs_as_a_newly_built_one_and_row_0_holds_the_arm(puma):
    """fresh() shares the compiled model, not the state: stepped alike, it and a new arm agree bit for bit, the template untouched;
    at rest the torque is the holding torque g(q) under both drives (the computed-torque drive's too, not 0)."""
    arm, dyn = puma
    q0 = arm.q_home
    qc = q0 + np.radians([2.0, -3.0, 4.0, 1.0, -1.0, 1.0])
    for drive in ("pd", "computed_torque"):
        tpl = PhysicsArm(dyn, 1e-3, q0, substeps=2, drive=drive)
        g = tpl.gravity(q0)
        assert np.allclose(tpl.torque, g, rtol=1e-12, atol=1e-12) and abs(g[1]) > 10.0, drive
        a, b = tpl.fresh(), PhysicsArm(dyn, 1e-3, q0, substeps=2, drive=drive)
        assert a.model is tpl.model and a.data is not tpl.data
        for _ in range(50):
            qa, qb = a.step(qc), b.step(qc)
            assert np.array_equal(qa, qb) and np.array_equal(a.torque, b.torque), drive
        assert np.array_equal(tpl.q, q0) and not np.array_equal(a.q, q0)
