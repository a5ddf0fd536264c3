"""The robot-interface contract of the real-time loop, and its in-process implementations.

A robot is anything with

* ``read_state() -> (q, qd, t)``: joint angles (rad), joint speeds (rad/s)
  and the robot's own clock (s), the newest the robot has sent;
* ``command(q_target)``: the joint target (rad) for the next period;
* ``close()``: stop and let go; safe to call twice;
* optionally ``stop()``: stop the arm at once, without letting go (the
  protective stop calls it on every robot still there, ``close`` later).

:class:`InProcessRobot` is today's kinematic plant (the joint servos of the
simulation, one servo period per command); :class:`~dualarm.realtime.ur.URRobot`
drives a Universal Robots controller over RTDE through ``ur_rtde``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from dualarm.robot.servo import servo_period


class RobotLost(ConnectionError):
    """A robot's connection or data stream was lost (the loop's protective stop follows)."""


@runtime_checkable
class RobotInterface(Protocol):
    """What the real-time loop needs of an arm (see the module docstring)."""

    def read_state(self) -> tuple[np.ndarray, np.ndarray, float]: ...

    def command(self, q_target) -> None: ...

    def close(self) -> None: ...


class KinematicJoints:
    """Six joint servos, one command period ``period_s`` a step (:func:`~dualarm.robot.servo.servo_period`): ``reset(q)``, ``step(q_target)``, ``q``, ``qd``.

    ``servo`` is a :class:`~dualarm.robot.servo.JointServo` (its constants are used, not its state).
    """

    def __init__(self, servo, q0):
        self.phi, self.gam = servo.phi, servo.gamma
        self.vmax = np.ascontiguousarray(servo.max_velocity, dtype=float)
        self.amax = np.ascontiguousarray(servo.max_acceleration, dtype=float)
        self.period_s = servo.period_s
        self.plant_period_s, self.substeps = servo.plant_period_s, servo.substeps  # plant periods per step, the target held
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros_like(self.q)
        self._limited = np.zeros(self.q.shape[0], dtype=np.bool_)

    def reset(self, q) -> None:
        self.q[:] = q
        self.qd[:] = 0.0

    def step(self, q_target) -> None:
        servo_period(self.q, self.qd, np.ascontiguousarray(q_target, dtype=float), self.phi, self.gam, self.vmax, self.amax,
                     self.plant_period_s, self.substeps, self._limited)


class InProcessRobot:
    """The kinematic plant as a robot: each :meth:`command` advances the servos one period (the robot's clock with it).

    Driven by the real-time loop it reproduces the simulation's stepwise run
    bit for bit (the same kernel on the same numbers).
    """

    def __init__(self, servo, q0):
        self.joints = KinematicJoints(servo, q0)
        self.t = 0.0
        self.closed = False

    def read_state(self):
        if self.closed:
            raise RobotLost("in-process robot: closed")
        return self.joints.q.copy(), self.joints.qd.copy(), self.t

    def command(self, q_target) -> None:
        if self.closed:
            raise RobotLost("in-process robot: closed")
        self.joints.step(q_target)
        self.t += self.joints.period_s

    def close(self) -> None:
        self.closed = True
