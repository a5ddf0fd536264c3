"""The closed loop's physics stage: both arms of a cell as :class:`~dualarm.plant.physics.PhysicsArm` (``[plant] kind = "mujoco"``).

Both arms built at rest at their starts, and the master's set-points and
feedforward along its plan; :func:`dualarm.sim.loop.prepare` hands their
MuJoCo data to the loop, whose :func:`~dualarm.sim.loop.actuate` runs one
control period of both arms in compiled code
(:func:`dualarm.plant._mj_kernel.arm_period`, the kernel
:meth:`PhysicsArm.step <dualarm.plant.physics.PhysicsArm.step>` calls), so
the fused and the stepwise runner both take the physics plant.  A robot
emulator takes a :class:`~dualarm.plant.physics.PhysicsArm` (``reset(q)``,
``step(q_cmd, tau_ff) -> q``, ``qd``, ``torque``) per arm.
"""

from __future__ import annotations

import numpy as np


def physics_arm(cell, which: str, q_home, period: str = "control"):
    """A :class:`~dualarm.plant.physics.PhysicsArm` of the cell's ``"slave"`` or ``"master"``, gains at ``q_home``.

    ``period = "control"``: one :meth:`~dualarm.plant.physics.PhysicsArm.step` per control period, which is
    ``scenario.plant_periods`` plant periods of ``plant.substeps`` physics steps each (the set-point held over
    them all, so this is the plant period's arm stepped that many times, step for step); ``"plant"``: one step
    per plant period (an emulated robot's own stepping).
    """
    from dualarm.plant.physics import PhysicsArm
    from dualarm.robot.dynamics import arm_dynamics

    sc = cell.scenario
    p = sc.plant
    arm = cell.slave if which == "slave" else cell.master
    spec = sc.slave.dynamics if which == "slave" else sc.master.dynamics
    per = sc.plant_periods if period == "control" else 1
    return PhysicsArm(
        arm_dynamics(arm, spec), cell.period_s if period == "control" else sc.plant_period_s, q_home, substeps=p.substeps * per,
        integrator=p.integrator,
        bandwidth_hz=p.bandwidth_hz if p.bandwidth_hz is not None else sc.servo.natural_frequency_hz,
        damping=p.damping if p.damping is not None else sc.servo.damping, friction=p.friction, drive=p.drive,
    )


class CellPhysics:
    """Both arms of a cell in MuJoCo (at rest at their starts), and the master's set-points ``m_target`` and feedforward ``m_ff`` by period.

    The master's set-point over period k is its plan half-way between samples
    k and k+1 (what a set-point held over the period tracks best), with the
    feedforward of the plan's velocity and acceleration there; under the
    computed-torque drive (every joint the kinematic servo) it takes the
    kinematic plant's master commands instead (``Cell.master_feedforward``).
    """

    def __init__(self, cell):
        self.slave = physics_arm(cell, "slave", cell.q_slave_home)
        q = np.asarray(cell.q_master_plan, dtype=float)
        self.master = physics_arm(cell, "master", q[0])
        T = cell.period_s
        if self.master.drive == "computed_torque":  # each joint is the kinematic servo: its commands, as the kinematic plant's
            self.m_target = np.asarray(cell.master_feedforward(), dtype=float)
            self.m_ff = np.zeros_like(self.m_target)
        else:  # the plan's inverse dynamics, once per cell (every controller's run reuses it)
            memo = cell.__dict__.setdefault("_physics_master_ff", {})
            key = (q.tobytes(), self.master.kv.tobytes())
            if key not in memo:
                qd = np.gradient(q, T, axis=0)
                qdd = np.gradient(qd, T, axis=0)
                ff = self.master.feedforward(q, qd, qdd)
                memo.clear()
                memo[key] = (0.5 * (q[:-1] + q[1:]), 0.5 * (ff[:-1] + ff[1:]))
            self.m_target, self.m_ff = memo[key]

    @property
    def torque_limits(self) -> dict:
        """The joints' torque limits (N m), per arm."""
        return {"slave": self.slave.torque_limit.copy(), "master": self.master.torque_limit.copy()}


__all__ = ["CellPhysics", "physics_arm"]
