"""The MuJoCo model generated from a DH table against the Robotics Toolbox: kinematics, gravity, inertia, energy."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest
import roboticstoolbox as rtb

from dualarm.coordination.frames import transform
from dualarm.plant.mjcf import build_model
from dualarm.plant.physics import PhysicsArm
from dualarm.robot import MODEL_NAMES, Arm
from dualarm.robot.dynamics import arm_dynamics, dynamics_from_toolbox


def _site_pose(m, d, q):
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    T = np.eye(4)
    T[:3, :3] = d.site_xmat[0].reshape(3, 3)
    T[:3, 3] = d.site_xpos[0]
    return T


def _bias(m, d, q, qd):
    d.qpos[:] = q
    d.qvel[:] = qd
    mujoco.mj_fwdPosition(m, d)
    mujoco.mj_fwdVelocity(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return d.qfrc_bias.copy(), M


@pytest.mark.parametrize("model", MODEL_NAMES)
def test_forward_kinematics_equals_the_toolbox_for_every_model(model):
    rng = np.random.default_rng(3)
    base = transform(rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi, 3))
    tool = transform(rng.uniform(-0.1, 0.1, 3), rng.uniform(-np.pi, np.pi, 3))
    arm = Arm(model, base=base, tool=tool)
    m, _ = build_model(arm_dynamics(arm), 1e-3)
    d = mujoco.MjData(m)
    for _ in range(10):
        q = rng.uniform(arm.qlim[0], arm.qlim[1])
        assert np.abs(_site_pose(m, d, q) - arm.fk(q)).max() < 1e-12


def _random_robot(modified: bool, rng):
    """A 6-joint toolbox robot (joint 3 prismatic) of random geometry and dynamics, standard or modified DH."""
    R, P = (rtb.RevoluteMDH, rtb.PrismaticMDH) if modified else (rtb.RevoluteDH, rtb.PrismaticDH)
    links = []
    for i in range(6):
        dyn = {"m": rng.uniform(0.5, 5), "r": rng.uniform(-0.1, 0.1, 3), "I": np.diag(rng.uniform(0.01, 0.02, 3)), "Jm": rng.uniform(0, 0.5), "G": 1.0}
        if i == 2:
            links.append(P(theta=rng.uniform(-1, 1), a=rng.uniform(-0.3, 0.3), alpha=rng.uniform(-np.pi, np.pi), offset=0.1,
                           qlim=[0.0, 0.5], **dyn))
        else:
            links.append(R(d=rng.uniform(-0.3, 0.3), a=rng.uniform(-0.3, 0.3), alpha=rng.uniform(-np.pi, np.pi),
                           offset=rng.uniform(-1, 1), **dyn))
    robot = rtb.DHRobot(links)
    return robot


@pytest.mark.parametrize("modified", [False, True], ids=["standard", "modified"])
def test_both_dh_conventions_with_a_prismatic_joint_kinematics_gravity_and_inertia(modified):
    rng = np.random.default_rng(11 + modified)
    robot = _random_robot(modified, rng)
    dyn = dynamics_from_toolbox(robot, "custom")
    assert dyn.modified == modified and dyn.prismatic.tolist() == [False, False, True, False, False, False]
    # the toolbox's own dynamics (the custom estimates replaced)
    dyn = replace(dyn, mass=np.array([L.m for L in robot.links]), com=np.array([L.r for L in robot.links]),
                  inertia=np.array([L.I for L in robot.links]), armature=np.array([L.Jm for L in robot.links]))
    m, _ = build_model(dyn, 1e-3, gravity_compensation=False)
    d = mujoco.MjData(m)
    for _ in range(8):
        q = rng.uniform(-1.5, 1.5, 6)
        q[2] = rng.uniform(0.0, 0.5)
        assert np.abs(_site_pose(m, d, q) - robot.fkine(q).A).max() < 1e-12
        g, M = _bias(m, d, q, np.zeros(6))
        assert np.abs(g - robot.gravload(q)).max() < 1e-9
        assert np.abs(M - robot.inertia(q)).max() < 1e-9


def test_puma560_gravity_inertia_and_coriolis_equal_the_toolbox():
    """The complete model: gravload, inertia (the armature Jm G^2 included on both sides) and C(q, qd) qd, to 1e-9."""
    arm = Arm("Puma560")
    robot = arm._robot
    dyn = arm_dynamics(arm)
    assert dyn.sources["inertia"] == "toolbox" and dyn.sources["coulomb"] == "toolbox"
    m, regularised = build_model(dyn, 1e-3, gravity_compensation=False)
    assert regularised == [0, 2]  # link 1 (Iyy only) and link 3 (Iyy > Ixx + Izz): the text inertia only
    d = mujoco.MjData(m)
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = rng.uniform(arm.qlim[0], arm.qlim[1])
        qd = rng.uniform(-2, 2, 6)
        g, M = _bias(m, d, q, np.zeros(6))
        assert np.abs(g - robot.gravload(q)).max() < 1e-9
        assert np.abs(M - robot.inertia(q)).max() < 1e-9
        b, _ = _bias(m, d, q, qd)
        assert np.abs(b - g - robot.coriolis(q, qd) @ qd).max() < 1e-9
    G = np.array([abs(L.G) for L in robot.links])
    assert np.allclose(m.dof_armature, [L.Jm for L in robot.links] * G**2, rtol=1e-15)
    assert np.allclose(m.dof_damping, [L.B for L in robot.links] * G**2, rtol=1e-15)


def test_free_swing_without_friction_conserves_energy():
    """Drives off, no friction: kinetic + potential energy stays within 1e-9 relative over 1 s of swinging (RK4, 0.5 ms)."""
    arm = Arm("Puma560")
    phys = PhysicsArm(arm_dynamics(arm), 1e-3, arm.q_home, substeps=2, integrator="RK4", friction=False)
    m = phys.model
    m.actuator_gainprm[:] = 0.0  # no drive, no gravity compensation: the arm falls and swings
    m.actuator_biasprm[:] = 0.0
    m.body_gravcomp[:] = 0.0
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    phys.reset(arm.q_home + 0.3)
    e0 = phys.energy()
    es = []
    for _ in range(1000):
        phys.step(np.zeros(6))
        es.append(phys.energy())
    es = np.array(es)
    assert np.abs(phys.qd).max() > 1.0  # it did swing
    spread = np.abs(es - e0).max()
    assert spread < 1e-9 * abs(e0)  # measured 4e-14 relative
    # the plant's energy is MuJoCo's own (potential + kinetic, armature included)
    assert abs(phys.energy() - float(np.sum(phys.data.energy))) < 1e-9 * abs(phys.energy())


def test_an_inertia_that_is_not_positive_semidefinite_warns_naming_the_arm_and_link():
    """The compiled model's only change to the data is a floor; a negative principal moment (not physical) warns, a zero one does not."""
    import warnings

    dyn = arm_dynamics(Arm("Puma560"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the toolbox's Puma (link 1: Ixx = Izz = 0) builds without a warning
        build_model(dyn, 1e-3, name="slave (Puma560)")
    inertia = np.array(dyn.inertia, dtype=float)
    inertia[2] = np.diag([0.3, 0.2, -0.05])
    with pytest.warns(UserWarning, match=r"slave \(Puma560\): link 3's inertia is not positive semi-definite"):
        build_model(replace(dyn, inertia=inertia), 1e-3, name="slave (Puma560)")


def test_the_kernel_checks_mujocos_library(monkeypatch, tmp_path):
    """The C library the kernel calls is the bindings' own release (a clear ImportError naming both otherwise), and one is found."""
    from dualarm.plant import _mj_kernel

    lib = _mj_kernel._library()
    assert lib.mj_versionString().decode() == mujoco.__version__ == _mj_kernel.PINNED_MUJOCO
    monkeypatch.setattr(mujoco, "__version__", "0.0.1")
    with pytest.raises(ImportError, match=rf"is MuJoCo {_mj_kernel.PINNED_MUJOCO} but the mujoco bindings are 0\.0\.1"):
        _mj_kernel._library()

    def no_proc(*a, **k):
        raise OSError("no /proc")

    monkeypatch.setattr(_mj_kernel, "open", no_proc, raising=False)
    monkeypatch.setattr(mujoco, "__file__", str(tmp_path / "__init__.py"))
    with pytest.raises(ImportError, match="no libmujoco beside the mujoco bindings"):
        _mj_kernel._library_path()
