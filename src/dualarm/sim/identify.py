"""Step-response identification of the slave's Cartesian position loop.

The routine (documented in the README): from the home pose at rest, command a
small step of ``step_m`` on one Cartesian axis of the tool position (the
orientation held), record the tool position of every axis for N samples,
subtract the home position and divide by the step.  Repeating it for x, y and
z gives ``a[i, o, j]``: the response of axis o at sample i+1 to a unit step
on command axis j, the (N, 3, 3) model the DMC uses.  The command goes
through the same IK and joint servos as in closed loop, so the model is a
property of the arm at its home pose (including any cross-coupling).
"""

from __future__ import annotations

import numpy as np

from dualarm.errors import ConfigError


def identify_step_response(
    plant, q_home, N: int, step_m: float = 1e-3, R_task=None, outputs: str = "position", step_rad: float = np.radians(0.1)
) -> np.ndarray:
    """Identify the Cartesian step response of ``plant`` around ``q_home``.

    ``outputs = "position"`` gives (N, 3, 3); ``"pose"`` gives (N, 6, 6) with
    three more inputs and outputs: the tool orientation as a rotation vector
    (rad, task axes) relative to its orientation at ``q_home``; the rotation
    steps are ``step_rad`` about each task axis.  ``R_task`` (3x3) is the task
    frame's rotation in the world (identity = world axes).
    """
    from dualarm.coordination.frames import exp_so3, log_so3

    if step_m <= 0:
        raise ConfigError(f"must be > 0, got {step_m}", "dmc.identification_step_mm")
    if step_rad <= 0:
        raise ConfigError(f"must be > 0, got {step_rad}", "dmc.identification_step_deg")
    R = np.eye(3) if R_task is None else np.asarray(R_task, dtype=float)
    n = 6 if outputs == "pose" else 3
    q_home = np.asarray(q_home, dtype=float)
    a = np.zeros((N, n, n))
    T0 = plant.arm.fk(q_home)
    p0 = R.T @ T0[:3, 3]
    R0 = T0[:3, :3]
    for j in range(n):
        plant.reset(q_home)
        T = T0.copy()
        if j < 3:
            T[:3, 3] = T0[:3, 3] + R[:, j] * step_m
            size = step_m
        else:
            T[:3, :3] = exp_so3(R[:, j - 3] * step_rad) @ R0
            size = step_rad
        q_cmd = plant.solve(T)
        for i in range(N):
            plant.command_joints(q_cmd)
            Tk = plant.tool_pose()
            a[i, :3, j] = (R.T @ Tk[:3, 3] - p0) / size
            if n == 6:
                a[i, 3:, j] = R.T @ log_so3(Tk[:3, :3] @ R0.T) / size
    plant.reset(q_home)
    return a


def settling_index(a: np.ndarray, tol: float = 0.02) -> int:
    """First sample index after which every diagonal response stays within ``tol`` of its final value."""
    a = np.asarray(a)
    d = np.stack([a[:, i, i] for i in range(a.shape[1])], axis=1)
    final = d[-1]
    bad = np.any(np.abs(d - final) > tol * np.maximum(np.abs(final), 1e-12), axis=1)
    idx = np.nonzero(bad)[0]
    return 0 if idx.size == 0 else int(idx[-1] + 1)
