"""The joint servo's one kernel (servo_step, what JointServo and the closed loop run) against references written here."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from dualarm.robot import JointServo
from dualarm.robot.servo import servo_step


def _reference_step(q, qd, u, wn, zeta, T, vmax, amax):
    """One period of every joint, as a plain NumPy formulation: exact ZOH step (scipy's expm), then the limit rule.

    A joint whose exact step would exceed the acceleration or velocity limit
    takes the clipped acceleration and integrates it (velocity clipped, trapezoidal position).
    """
    qn, vn = np.empty_like(q), np.empty_like(q)
    for i in range(q.size):
        A = np.array([[0.0, 1.0], [-wn**2, -2.0 * zeta * wn]])
        aug = np.zeros((3, 3))
        aug[:2, :2], aug[:2, 2] = A, [0.0, wn**2]
        E = expm(aug * T)
        qn[i], vn[i] = E[:2, :2] @ [q[i], qd[i]] + E[:2, 2] * u[i]
    acc = (vn - qd) / T
    lim = (np.abs(acc) > amax) | (np.abs(vn) > vmax)
    a = np.clip(acc, -amax, amax)
    v = np.clip(qd + a * T, -vmax, vmax)
    return np.where(lim, q + 0.5 * (qd + v) * T, qn), np.where(lim, v, vn), lim


def test_joint_servo_against_a_numpy_reference_with_the_limits_active():
    rng = np.random.default_rng(4)
    T, vmax, amax = 1e-3, 1.0, 20.0
    sv = JointServo(6, 8.0, 0.7, T, max_velocity_rad_s=vmax, max_acceleration_rad_s2=amax)
    q0 = rng.normal(size=6)
    sv.reset(q0)
    q, qd = q0.copy(), np.zeros(6)
    limited = 0
    for k in range(1500):
        cmd = q0 + (0.5 if k < 150 else -0.5) * np.sin(np.arange(6) + 1.0)
        out = sv.step(cmd)
        q, qd, lim = _reference_step(q, qd, cmd, 2 * np.pi * 8.0, 0.7, T, vmax, amax)
        np.testing.assert_allclose(sv.q, q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sv.qd, qd, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(sv.limited, lim)
        np.testing.assert_array_equal(out, sv.q)
        limited += int(lim.any())
    assert 20 < limited < 1400  # the limits were really exercised, and released again


def test_the_face_owns_its_state_and_calls_the_kernel():
    """JointServo.step is servo_step on the servo's own arrays; the arrays it hands out are copies."""
    sv = JointServo(6, 8.0, 0.7, 1e-3, max_velocity_rad_s=0.5, max_acceleration_rad_s2=10.0)
    sv.reset(np.zeros(6))
    q, qd, lim = np.zeros(6), np.zeros(6), np.zeros(6, dtype=bool)
    held = sv.q
    for _ in range(50):
        sv.step(np.full(6, 0.3))
        servo_step(q, qd, np.full(6, 0.3), sv.phi, sv.gamma, sv.max_velocity, sv.max_acceleration, 1e-3, lim)
        np.testing.assert_array_equal(sv.q, q)
        np.testing.assert_array_equal(sv.qd, qd)
        np.testing.assert_array_equal(sv.limited, lim)
    assert np.all(held == 0.0)  # a copy handed out before is not changed by later steps
