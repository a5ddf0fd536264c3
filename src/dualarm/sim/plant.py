"""An arm under position control: Cartesian pose command -> IK -> joint servos."""

from __future__ import annotations

import numpy as np

from dualarm.errors import UnreachableTarget


class ArmPlant:
    """One arm (an :class:`~dualarm.robot.Arm`) driven through its joint servos.

    :meth:`command_pose` solves IK for the commanded tool pose, seeded from
    the current joint state, and advances the servos one period.
    """

    def __init__(self, arm, servo):
        self.arm = arm
        self.servo = servo
        self.q_cmd = np.zeros(arm.n)

    def reset(self, q) -> None:
        self.servo.reset(q)
        self.q_cmd = np.array(q, dtype=float)

    @property
    def q(self) -> np.ndarray:
        """Joint angles (rad)."""
        return self.servo.q

    def tool_pose(self) -> np.ndarray:
        """Tool pose in the world (4x4, m) from the joint states (encoders)."""
        return self.arm.fk(self.servo.q)

    def solve(self, T_world, sample: int | None = None, period_s: float | None = None) -> np.ndarray:
        try:
            return self.arm.ik(T_world, self.servo.q)
        except UnreachableTarget as exc:
            t = f" at sample {sample} (t={sample * period_s:.3f} s)" if sample is not None and period_s else ""
            raise UnreachableTarget(f"{exc}{t}", sample, None if sample is None or not period_s else sample * period_s) from None

    def command_joints(self, q_cmd) -> np.ndarray:
        """Advance one period towards joint command ``q_cmd`` (rad)."""
        self.q_cmd = np.asarray(q_cmd, dtype=float)
        return self.servo.step(self.q_cmd)

    def command_pose(self, T_world, sample: int | None = None, period_s: float | None = None) -> np.ndarray:
        """IK for the tool pose ``T_world`` then one servo period; returns the new joint angles."""
        return self.command_joints(self.solve(T_world, sample, period_s))
