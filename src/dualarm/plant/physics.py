"""One arm as rigid-body dynamics in MuJoCo under its own joint drives: the physics plant.

:class:`PhysicsArm` has the joint servo's interface (``reset(q)``,
``step(q_cmd) -> q``, ``q``, ``qd``) plus ``torque``, so it can stand where
a :class:`~dualarm.robot.servo.JointServo` stands (the identification's
:class:`~dualarm.sim.plant.ArmPlant`, the closed loop, a robot emulator).

The drive (what the robot's own controller does), per joint i:

``tau_i = kp_i (q_cmd_i - q_i) - kv_i qd_i + g_i(q) + tau_ff_i``, clamped to
the joint's torque limit,

* ``kp_i = J_i wn^2``, ``kv_i = 2 zeta wn J_i`` from the reflected inertia
  ``J_i = M_ii(q_home)`` (link inertia seen by the joint plus armature) for
  a stated bandwidth ``wn = 2 pi f`` (default: the scenario's servo
  natural frequency and damping), so a joint alone behaves like the
  kinematic plant's second-order servo;
* ``g(q)``: gravity compensation (exact, MuJoCo's ``gravcomp``);
* ``tau_ff``: inverse-dynamics feedforward ``M(q) qdd + c(q, qd) + B qd +
  kv qd`` of a planned motion (the master; :meth:`PhysicsArm.feedforward`).

One period is one compiled call (:func:`dualarm.plant._mj_kernel.arm_period`,
MuJoCo's C library called from numba), the closed loop's too.
The set-point (and the feedforward) is held over a control period; the
drive law itself is MuJoCo's position actuator, evaluated at every physics
step (``substeps`` per period, as a real drive's inner loop runs faster than
the motion controller), with its damping integrated implicitly
(``implicitfast``).  ``drive = "computed_torque"`` replaces it by
``tau = M(q) (wn^2 (q_cmd - q) - 2 zeta wn qd) + c(q, qd) + g(q)`` at every
physics step: each joint then is exactly the kinematic plant's servo
(used to check the physics plant against the kinematic one).
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np

from dualarm.errors import ConfigError
from dualarm.plant._mj_kernel import addresses, arm_period
from dualarm.plant.mjcf import build_model

DRIVES = ("pd", "computed_torque")


class PhysicsArm:
    """One arm (an :class:`~dualarm.robot.dynamics.ArmDynamics`) in MuJoCo, driven at the control period ``period_s``.

    ``substeps`` physics steps per period (timestep ``period_s / substeps``),
    ``integrator`` (MuJoCo's), drive bandwidth ``bandwidth_hz`` and damping
    ratio ``damping``, gains from the reflected inertia at ``q_home`` (rad;
    m for prismatic joints), ``friction`` False for an arm without viscous
    and Coulomb friction, ``drive`` "pd" or "computed_torque".
    """

    def __init__(self, dyn, period_s: float, q_home, substeps: int = 2, integrator: str = "implicitfast", bandwidth_hz: float = 8.0,
                 damping: float = 0.7, friction: bool = True, drive: str = "pd", name: str = "arm"):
        if drive not in DRIVES:
            raise ConfigError(f"unknown drive {drive!r}; choose one of {', '.join(DRIVES)}", "plant.drive")
        if int(substeps) < 1:
            raise ConfigError(f"must be >= 1, got {substeps}", "plant.substeps")
        self.dyn = dyn
        self.n = dyn.n
        self.period_s = float(period_s)
        self.substeps = int(substeps)
        self.drive = drive
        ct = drive == "computed_torque"
        self.name = name
        self.model, self.regularised = build_model(dyn, self.period_s / self.substeps, integrator, friction, name=name,
                                                   gravity_compensation=not ct)
        self.q_home = np.array(q_home, dtype=float)
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)
        n = self.n
        self.wn = 2 * math.pi * float(bandwidth_hz)
        self.zeta = float(damping)
        self.torque_limit = np.asarray(dyn.torque_limit, dtype=float).copy()
        #: reflected inertia per joint at home (kg m^2), the drive gains (N m/rad, N m s/rad)
        self.reflected_inertia = np.diag(self.mass_matrix(q_home)).copy()
        self.kp = self.reflected_inertia * self.wn**2
        self.kv = 2 * self.zeta * self.wn * self.reflected_inertia
        m = self.model
        if not ct:
            m.actuator_gainprm[:n, 0] = self.kp
            m.actuator_biasprm[:n, 1] = -self.kp
            m.actuator_biasprm[:n, 2] = -self.kv
        else:
            m.actuator_gainprm[:n, 0] = 0.0
            m.actuator_biasprm[:n, :3] = 0.0
        # the compiled period's constants and scratch (see kernel_args)
        self._cfg = np.array([self.substeps, 1.0 if ct else 0.0, self.wn, self.zeta])
        self._own_data()

    def _own_data(self) -> None:
        self._addr = addresses(self.model, self.data)
        n = self.n
        self._acc, self._tau, self._zeros = np.zeros(n), np.zeros(n), np.zeros(n)
        self.reset(self.q_home)

    def fresh(self) -> PhysicsArm:
        """The same arm (its compiled model shared, not copied) with data of its own, at rest at ``q_home``.

        What a new :class:`PhysicsArm` of the same arguments would be, without
        building and compiling the model again; the model is not changed after
        construction, so arms from one model may run side by side.
        """
        new = copy.copy(self)
        new.data = mujoco.MjData(self.model)
        new._scratch = mujoco.MjData(self.model)
        new._cfg = self._cfg.copy()
        new._own_data()
        return new

    # ------------------------------------------------------------ state
    @property
    def q(self) -> np.ndarray:
        """Joint positions (rad; m), a copy."""
        return self.data.qpos.copy()

    @property
    def qd(self) -> np.ndarray:
        """Joint velocities (rad/s; m/s), a copy."""
        return self.data.qvel.copy()

    @property
    def torque(self) -> np.ndarray:
        """Joint torques (N m; N) the drives applied in the last physics step (servo + feedforward + gravity compensation, clamped)."""
        return self.data.qfrc_actuator.copy()

    @property
    def limited(self) -> np.ndarray:
        """Which joints were at their torque limit in the last physics step."""
        return np.abs(self.data.qfrc_actuator) >= self.torque_limit * (1 - 1e-9)

    def reset(self, q, qd=None) -> None:
        """At rest (or at velocity ``qd``) at ``q``, the drives' set-point there."""
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = np.asarray(q, dtype=float)
        if qd is not None:
            d.qvel[:] = np.asarray(qd, dtype=float)
        d.ctrl[: self.n] = d.qpos
        mujoco.mj_forward(self.model, d)
        if self.drive == "computed_torque":  # the drive holds the arm: its torque is the bias force (gravity at rest)
            d.ctrl[self.n:] = d.qfrc_bias
            mujoco.mj_forward(self.model, d)

    # ------------------------------------------------------------ dynamics
    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia M(q) (n, n) at ``q`` (rad or m per joint), in kg m^2 (kg for a prismatic joint), armature included."""
        s = self._scratch
        s.qpos[:] = np.asarray(q, dtype=float)
        mujoco.mj_fwdPosition(self.model, s)
        M = np.zeros((self.n, self.n))
        mujoco.mj_fullM(self.model, s, M)
        return M

    def gravity(self, q) -> np.ndarray:
        """Gravity torques g(q) (N m): what holds the arm still at ``q``."""
        s = self._scratch
        s.qpos[:] = np.asarray(q, dtype=float)
        s.qvel[:] = 0.0
        mujoco.mj_fwdPosition(self.model, s)
        mujoco.mj_fwdVelocity(self.model, s)
        return s.qfrc_bias.copy()

    def feedforward(self, q, qd, qdd) -> np.ndarray:
        """Inverse dynamics of a planned motion, rows (k, n): ``M qdd + c(q, qd) + B qd + kv qd`` in N m (gravity: the drive's own).

        ``q`` rad, ``qd`` rad/s, ``qdd`` rad/s^2 per row (m, m/s, m/s^2 and N for a prismatic joint).
        """
        q, qd, qdd = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (q, qd, qdd))
        out = np.empty_like(q)
        s, m = self._scratch, self.model
        res = np.zeros(self.n)
        for k in range(len(q)):
            s.qpos[:] = q[k]
            s.qvel[:] = qd[k]
            mujoco.mj_fwdPosition(m, s)
            mujoco.mj_fwdVelocity(m, s)
            mujoco.mj_mulM(m, s, res, qdd[k])
            # qfrc_bias = c(q, qd) + g(q); the gravity compensation's own force is exactly g(q)
            g = s.qfrc_gravcomp if self.drive == "pd" else self._gravity_at_rest(s)
            out[k] = res + s.qfrc_bias - g + m.dof_damping * qd[k] + self.kv * qd[k]
        return out

    def _gravity_at_rest(self, s) -> np.ndarray:
        v = s.qvel.copy()
        s.qvel[:] = 0.0
        mujoco.mj_fwdVelocity(self.model, s)
        g = s.qfrc_bias.copy()
        s.qvel[:] = v
        mujoco.mj_fwdVelocity(self.model, s)
        return g

    def energy(self) -> float:
        """Kinetic plus potential energy (J) of the current state (armature's kinetic energy included)."""
        s = self._scratch
        s.qpos[:] = self.data.qpos
        s.qvel[:] = self.data.qvel
        mujoco.mj_fwdPosition(self.model, s)
        v = np.zeros(self.n)
        mujoco.mj_mulM(self.model, s, v, s.qvel)
        kin = 0.5 * float(s.qvel @ v)
        mujoco.mj_comPos(self.model, s)
        pot = -float(np.sum(self.model.body_mass[:, None] * s.xipos * self.model.opt.gravity[None, :]))
        return kin + pot

    # ------------------------------------------------------------ stepping
    @property
    def kernel_args(self) -> tuple:
        """What :func:`~dualarm.plant._mj_kernel.arm_period` takes besides the set-point and feedforward:
        (addresses, ctrl, qpos, qvel, qfrc_bias, cfg, acc, tau), the data's arrays being its own memory."""
        d = self.data
        return (self._addr, d.ctrl, d.qpos, d.qvel, d.qfrc_bias, self._cfg, self._acc, self._tau)

    def step(self, q_cmd, tau_ff=None) -> np.ndarray:
        """One control period towards set-point ``q_cmd`` (rad; m), with feedforward ``tau_ff`` (N m) if given; returns q."""
        a = self.kernel_args
        q = np.ascontiguousarray(q_cmd, dtype=float).reshape(self.n)
        ff = self._zeros if tau_ff is None else np.ascontiguousarray(tau_ff, dtype=float).reshape(self.n)
        arm_period(a[0], a[1], a[2], a[3], a[4], q, ff, a[5], a[6], a[7])
        return self.data.qpos.copy()


__all__ = ["DRIVES", "PhysicsArm"]
