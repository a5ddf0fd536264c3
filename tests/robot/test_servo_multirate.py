"""The multi-rate servo (servo_period: several plant periods per command period, the command held) against independent formulations.

* one plant period (servo_step) is the rule in Python floats, bit for bit (the single-rate plant is unchanged);
* linear (no limit reached): n plant periods of scipy's c2d (zero-order hold) at T/n equal one exact step at T;
* saturating: the clipped rule at the plant period, n times, as a NumPy reference (test_servo's rule).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.signal import cont2discrete

from dualarm.robot import JointServo
from dualarm.robot.servo import servo_step

WN, ZETA = 2 * np.pi * 8.0, 0.7


def _c2d(T):
    A = np.array([[0.0, 1.0], [-WN**2, -2.0 * ZETA * WN]])
    B = np.array([[0.0], [WN**2]])
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), T, method="zoh")
    return Ad, Bd[:, 0]


def _exact(T):
    """The exact ZOH step at period T as one 3x3 matrix exponential (scipy's expm) of [A B; 0 0]: [q, qd, u] -> [q, qd]."""
    aug = np.zeros((3, 3))
    aug[:2, :2] = [[0.0, 1.0], [-WN**2, -2.0 * ZETA * WN]]
    aug[1, 2] = WN**2
    return expm(aug * T)[:2]


def _clipped_step(q, qd, u, E, T, vmax, amax):
    """test_servo's rule (_reference_step) with the exponential computed once: the exact step, or the clipped acceleration integrated."""
    qn, vn = E[0, 0] * q + E[0, 1] * qd + E[0, 2] * u, E[1, 0] * q + E[1, 1] * qd + E[1, 2] * u
    acc = (vn - qd) / T
    lim = (np.abs(acc) > amax) | (np.abs(vn) > vmax)
    v = np.clip(qd + np.clip(acc, -amax, amax) * T, -vmax, vmax)
    return np.where(lim, q + 0.5 * (qd + v) * T, qn), np.where(lim, v, vn), lim


def _scalar_period(q, qd, u, phi, gam, vmax, amax, T):
    """One plant period of the servo's rule in plain Python floats, in the kernel's order of operations."""
    q, qd = list(q), list(qd)
    lim = [False] * len(q)
    for i in range(len(q)):
        qn = phi[i, 0, 0] * q[i] + phi[i, 0, 1] * qd[i] + gam[i, 0] * u[i]
        vn = phi[i, 1, 0] * q[i] + phi[i, 1, 1] * qd[i] + gam[i, 1] * u[i]
        acc = (vn - qd[i]) / T
        if abs(acc) > amax[i] or abs(vn) > vmax[i]:
            a = min(max(acc, -amax[i]), amax[i])
            v = min(max(qd[i] + a * T, -vmax[i]), vmax[i])
            qn, vn, lim[i] = q[i] + 0.5 * (qd[i] + v) * T, v, True
        q[i], qd[i] = qn, vn
    return np.array(q), np.array(qd), np.array(lim)


def test_servo_step_is_one_plant_period_of_the_rule_bit_for_bit_with_and_without_limits():
    """The compiled kernel (servo_step = servo_period of one plant period) against the rule in Python floats: equal bit for bit."""
    rng = np.random.default_rng(7)
    sv = JointServo(6, 8.0, 0.7, 2e-3, max_velocity_rad_s=1.0, max_acceleration_rad_s2=20.0)
    q1, qd1 = rng.normal(size=6), np.zeros(6)
    q2, qd2 = q1.copy(), qd1.copy()
    l1 = np.zeros(6, dtype=bool)
    hits = 0
    for k in range(400):
        u = q1 + rng.normal(scale=0.3 if k % 50 < 5 else 0.01, size=6)
        servo_step(q1, qd1, u, sv.phi, sv.gamma, sv.max_velocity, sv.max_acceleration, 2e-3, l1)
        q2, qd2, l2 = _scalar_period(q2, qd2, u, sv.phi, sv.gamma, sv.max_velocity, sv.max_acceleration, 2e-3)
        assert np.array_equal(q1, q2) and np.array_equal(qd1, qd2) and np.array_equal(l1, l2)
        hits += int(l1.any())
    assert 10 < hits < 390  # both rules taken


@pytest.mark.parametrize("n", [2, 4, 10])
def test_linear_servo_substeps_are_c2d_at_the_plant_period_n_times_and_the_exact_step_at_the_control_period(n):
    T = 2e-3
    sv = JointServo(6, 8.0, 0.7, T, substeps=n)
    assert sv.plant_period_s == pytest.approx(T / n, rel=1e-15) and sv.substeps == n
    Ad, Bd = _c2d(T / n)
    A1, B1 = _c2d(T)
    rng = np.random.default_rng(n)
    x = np.stack([rng.normal(size=6), np.zeros(6)], axis=1)  # (6, 2): q, qd per joint
    x1 = x.copy()
    sv.reset(x[:, 0])
    for _ in range(200):
        u = rng.normal(scale=0.01, size=6) + x[:, 0]
        sv.step(u)
        for _ in range(n):  # c2d at the plant period, the command held
            x = x @ Ad.T + np.outer(u, Bd)
        x1 = x1 @ A1.T + np.outer(u, B1)  # one exact step at the control period
        assert not sv.limited.any()
        np.testing.assert_allclose(sv.q, x[:, 0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(sv.qd, x[:, 1], rtol=0, atol=1e-10)
        np.testing.assert_allclose(sv.q, x1[:, 0], rtol=0, atol=1e-12)  # ZOH is exact: sub-stepping a held command changes nothing


def test_saturating_substeps_against_a_numpy_reference_and_unlike_the_single_rate_servo():
    T, n, vmax, amax = 2e-3, 4, 1.0, 20.0
    sv = JointServo(6, 8.0, 0.7, T, max_velocity_rad_s=vmax, max_acceleration_rad_s2=amax, substeps=n)
    one = JointServo(6, 8.0, 0.7, T, max_velocity_rad_s=vmax, max_acceleration_rad_s2=amax)
    rng = np.random.default_rng(3)
    q0 = rng.normal(size=6)
    sv.reset(q0)
    one.reset(q0)
    q, qd = q0.copy(), np.zeros(6)
    E = _exact(T / n)
    limited, gap = 0, 0.0
    for k in range(750):
        cmd = q0 + (0.5 if k < 75 else -0.5) * np.sin(np.arange(6) + 1.0)
        sv.step(cmd)
        one.step(cmd)
        lim_any = np.zeros(6, dtype=bool)
        for _ in range(n):
            q, qd, lim = _clipped_step(q, qd, cmd, E, T / n, vmax, amax)
            lim_any |= lim
        np.testing.assert_allclose(sv.q, q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sv.qd, qd, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(sv.limited, lim_any)  # a joint is limited if any of its plant periods was
        limited += int(lim_any.any())
        gap = max(gap, float(np.abs(sv.q - one.q).max()))
    assert 20 < limited < 700
    assert gap > 1e-6  # at a limit the plant period matters (the clipped rule is not exact)


def test_bad_substeps_are_refused():
    from dualarm.errors import ConfigError

    for bad in (0, 1.5):
        with pytest.raises(ConfigError, match="substeps"):
            JointServo(6, 8.0, 0.7, 2e-3, substeps=bad)
