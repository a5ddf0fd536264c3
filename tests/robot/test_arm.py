"""Kinematics through the one adapter: FK/IK round trips, Jacobian, named errors; servo dynamics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from dualarm.coordination.frames import transform
from dualarm.errors import ConfigError, UnreachableTarget
from dualarm.robot import MODEL_NAMES, Arm, DHJoint, JointServo, servo_discretisation


@pytest.mark.parametrize("model", ["Puma560", "UR5", "IRB140", "KR5", "UR10"])
def test_fk_ik_round_trip(model):
    rng = np.random.default_rng(11)
    base = transform([0.3, -0.2, 0.1], [0.1, -0.2, 0.5])
    arm = Arm(model, base=base, tool=transform([0, 0, 0.05]))
    lo, hi = arm.qlim
    for _ in range(5):
        q = np.clip(rng.uniform(lo, hi) * 0.6, lo, hi)
        if arm.manipulability(q) < 1e-3:
            continue
        T = arm.fk(q)
        # seed near the answer, as in tracking
        q_ik = arm.ik(T, q + rng.normal(0, 0.05, 6))
        np.testing.assert_allclose(arm.fk(q_ik), T, atol=1e-8)
        assert arm.within_limits(q_ik)


def test_jacobian_matches_finite_differences():
    arm = Arm("Puma560", base=transform([1, 0, 0], [0, 0, 0.7]), tool=transform([0.02, 0, 0.1]))
    q = arm.q_nominal + np.array([0.1, -0.2, 0.3, 0.2, 0.1, -0.4])
    J = arm.jacobian(q)
    T0 = arm.fk(q)
    eps = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        Tp, Tm = arm.fk(q + dq), arm.fk(q - dq)
        v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * eps)
        dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * eps) @ T0[:3, :3].T  # skew(w)
        w = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
        np.testing.assert_allclose(J[:3, i], v, atol=1e-7)
        np.testing.assert_allclose(J[3:, i], w, atol=1e-7)


def test_custom_dh_table_matches_named_model():
    import roboticstoolbox as rtb

    puma = rtb.models.DH.Puma560()
    table = [DHJoint(L.d, L.a, L.alpha, L.offset, tuple(L.qlim)) for L in puma.links]
    custom = Arm(dh=table)
    named = Arm("Puma560")
    q = named.q_nominal + 0.1
    np.testing.assert_allclose(custom.fk(q), named.fk(q), atol=1e-14)


def test_unreachable_target_is_a_named_error():
    arm = Arm("Puma560")
    T = arm.fk(arm.q_nominal)
    T[:3, 3] += [3.0, 0.0, 0.0]  # 3 m away: beyond reach
    with pytest.raises(UnreachableTarget, match="no IK solution"):
        arm.ik(T, arm.q_nominal)


def test_unknown_model_and_wrong_dof():
    with pytest.raises(ConfigError, match="unknown robot model"):
        Arm("Puma999")
    assert "Panda" not in MODEL_NAMES


def test_servo_exact_discretisation_matches_scipy():
    wn, z, T = 2 * np.pi * 8, 0.7, 1e-3
    phi, gam = servo_discretisation(wn, z, T)
    A = np.array([[0, 1], [-(wn**2), -2 * z * wn]])
    B = np.array([[0], [wn**2]])
    Ad, Bd, *_ = signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), T, method="zoh")
    np.testing.assert_allclose(phi, Ad, atol=1e-12)
    np.testing.assert_allclose(gam, Bd[:, 0], atol=1e-12)


def test_servo_step_matches_continuous_response_without_limits():
    wn, z, T = 2 * np.pi * 8, 0.7, 1e-3
    s = JointServo(6, 8.0, 0.7, T)
    s.reset(np.zeros(6))
    ys = np.array([s.step(np.full(6, 0.01))[0] for _ in range(300)])
    t = np.arange(0, 301) * T  # scipy starts the response at t[0]
    _, y_ref = signal.step(signal.lti([wn**2], [1, 2 * z * wn, wn**2]), T=t)
    np.testing.assert_allclose(ys, 0.01 * y_ref[1:], atol=1e-9)


def test_servo_respects_velocity_and_acceleration_limits():
    T = 1e-3
    s = JointServo(6, 8.0, 0.7, T, max_velocity_rad_s=1.0, max_acceleration_rad_s2=20.0)
    s.reset(np.zeros(6))
    q_prev, v_prev = s.q.copy(), s.qd.copy()
    vmax = 0.0
    for _ in range(3000):
        s.step(np.full(6, 2.0))
        assert np.all(np.abs(s.qd) <= 1.0 + 1e-12)
        assert np.all(np.abs(s.qd - v_prev) / T <= 20.0 + 1e-9)
        vmax = max(vmax, np.abs(s.qd).max())
        v_prev = s.qd.copy()
    assert vmax == pytest.approx(1.0)
    np.testing.assert_allclose(s.q, 2.0, atol=1e-3)  # still arrives


@pytest.mark.parametrize("field, kwargs", [("period_s", dict(period_s=0.0)), ("damping", dict(damping=-1.0)),
                                           ("max_velocity_rad_s", dict(max_velocity_rad_s=0.0))])
def test_servo_validation(field, kwargs):
    args = dict(n=6, natural_frequency_hz=8.0, damping=0.7, period_s=1e-3) | kwargs
    with pytest.raises(ConfigError, match=field):
        JointServo(**args)


def test_fast_path_equals_the_public_api():
    """The adapter calls the toolbox's C++ kernels directly; they must agree with ets.eval/jacob0/ik_LM."""
    rng = np.random.default_rng(5)
    arm = Arm("UR5", base=transform([0.2, 0.1, 0.0], [0.0, 0.0, 0.4]), tool=transform([0, 0, 0.1]))
    assert arm.fast
    for _ in range(10):
        q = rng.uniform(-2, 2, 6)
        np.testing.assert_allclose(arm.fk(q), arm._ets.eval(q), atol=1e-14)
        np.testing.assert_allclose(arm.jacobian(q), arm._ets.jacob0(q), atol=1e-14)
        T = arm.fk(q)
        q0 = q + rng.normal(0, 0.05, 6)
        fast = arm.ik(T, q0)
        sol = arm._ets.ik_LM(T, q0=q0, ilimit=60, slimit=1, tol=0.5e-18, joint_limits=True)
        assert sol.success
        np.testing.assert_allclose(fast, sol.q, atol=1e-10)
    arm.fast = False
    np.testing.assert_allclose(arm.fk(q), arm._ets.eval(q), atol=0)
