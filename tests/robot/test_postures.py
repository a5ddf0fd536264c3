"""Every named model loads with a documented, well-conditioned home posture; reach failures say how far and why."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualarm.robot import MODEL_NAMES, Arm, DHJoint
from dualarm.robot.models import HOME_POSTURES_DEG
from dualarm.robot.postures import reach_diagnosis, well_conditioned_posture


def test_every_model_has_a_home_posture():
    assert set(HOME_POSTURES_DEG) == set(MODEL_NAMES)


@pytest.mark.parametrize("model", MODEL_NAMES)
def test_model_loads_and_its_home_is_a_welding_posture(model):
    from dualarm.robot._kin_kernels import kin_table

    arm = Arm(model)
    kin_table(arm, exact=True)  # the compiled kinematics take every model
    q = arm.q_home
    np.testing.assert_allclose(arm.posture_to_edge(q), HOME_POSTURES_DEG[model], atol=1e-12)
    # well inside the limits: >= 40 deg (revolute), >= 100 mm (prismatic)
    margin = arm.limit_margin(q)
    assert np.all(margin >= np.where(arm.prismatic, 0.1, math.radians(40))), np.degrees(margin)
    # dexterous: manipulability, scaled by reach^3 (it grows with the arm's size), of at least 0.05
    # (a stretched arm, q = 0 on most of these, has 0)
    assert arm.manipulability(q) / arm.reach_m**3 > 0.05
    T = arm.fk(q)
    radial = T[:2, 3] / np.linalg.norm(T[:2, 3])
    assert T[:2, 2] @ radial > 0.9 and abs(T[2, 2]) < 0.2  # the flange looks away from the base, level
    assert T[2, 0] < -0.95  # its x axis down: two such arms face each other with a half turn about x
    pts = arm.link_points(q)
    assert pts[-1, 2] > 0.0  # the tool above the base's floor
    if model != "Stanford":  # elbow up: the elbow above the line from shoulder to wrist
        wrist = pts[3] if model.startswith("UR") else pts[4]
        assert pts[2, 2] > 0.5 * (pts[1, 2] + wrist[2]) + 0.1


def test_prismatic_joint_values_are_mm_at_the_edge():
    arm = Arm("Stanford")
    assert arm.prismatic.tolist() == [False, False, True, False, False, False]
    q = arm.posture_from_edge([10.0, 20.0, 500.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(q, [math.radians(10), math.radians(20), 0.5, 0, 0, 0])
    np.testing.assert_allclose(arm.posture_to_edge(q), [10.0, 20.0, 500.0, 0.0, 0.0, 0.0])


def test_custom_arm_home_is_the_best_conditioned_posture_inside_its_ranges():
    import roboticstoolbox as rtb

    puma = rtb.models.DH.Puma560()
    arm = Arm(dh=[DHJoint(L.d, L.a, L.alpha, L.offset, tuple(L.qlim)) for L in puma.links])
    q = arm.q_home
    lo, hi = arm.qlim
    span = np.minimum(hi - lo, 2 * np.pi)
    assert np.all(q >= lo + 0.2 * span - 1e-9) and np.all(q <= hi - 0.2 * span + 1e-9)
    # better than every one of 500 seeded random postures of the same box
    rng = np.random.default_rng(5)
    box = rng.uniform(lo + 0.2 * span, hi - 0.2 * span, (500, 6))
    best_random = max(arm.manipulability(x) for x in box)
    assert arm.manipulability(q) >= best_random
    np.testing.assert_array_equal(q, well_conditioned_posture(arm))  # deterministic


def test_reach_is_the_stretched_arm():
    # Puma 560 stretched: shoulder to wrist is the upper arm plus the forearm, with the 0.15 m offset beside them
    arm = Arm("Puma560")
    expected = math.hypot(0.4318 + math.hypot(0.4318, 0.0203), 0.15005)
    assert arm.reach_m == pytest.approx(expected, rel=2e-3)


def test_beyond_reach_says_how_far_and_the_reach():
    arm = Arm("Puma560")
    q = arm.q_home
    T = arm.fk(q)
    sh = arm.shoulder(q)
    T[:3, 3] = sh + np.array([1.5, 0.0, 0.0])  # 1.5 m straight out from the shoulder
    msg = reach_diagnosis(arm, T, q)
    assert "beyond the arm's reach: 1.50 m from the shoulder, reach 0.88 m" in msg, msg
    off_mm = float(msg.split("closest pose is ")[1].split(" mm")[0])
    # the best the arm can do is its reach, straight towards the target
    assert off_mm == pytest.approx((1.5 - arm.reach_m) * 1e3, abs=5.0)


def test_joint_limit_is_named():
    import roboticstoolbox as rtb

    puma = rtb.models.DH.Puma560()
    rows = [DHJoint(L.d, L.a, L.alpha, L.offset, tuple(L.qlim)) for L in puma.links]
    rows[0] = DHJoint(rows[0].d_m, rows[0].a_m, rows[0].alpha_rad, 0.0, (math.radians(-10), math.radians(10)))
    arm = Arm(dh=rows)
    q = np.radians([0, 45, -180, 0, 45, 0])
    T = Arm("Puma560").fk(q + np.radians([60, 0, 0, 0, 0, 0]))  # 60 deg round: joint 1 stops at 10
    msg = reach_diagnosis(arm, T, q)
    assert "joint 1 at its limit 10.0 deg" in msg, msg
    off_mm = float(msg.split("closest pose is ")[1].split(" mm")[0])
    assert 50.0 < off_mm < 2 * 0.70 * math.sin(math.radians(25)) * 1e3 + 1.0  # less than the 50 deg chord


def test_singularity_is_named():
    # an arm of two 0.5 m links on a yaw joint (shoulder at the base), a point wrist; stretched along x
    # it is singular, and a target 0.3 m nearer along the arm is a pure radial error the search cannot start on
    rows = [
        DHJoint(0.0, 0.0, math.pi / 2, 0.0, (-math.pi, math.pi)),
        DHJoint(0.0, 0.5, 0.0, 0.0, (-math.pi, math.pi)),
        DHJoint(0.0, 0.5, math.pi / 2, 0.0, (-math.pi, math.pi)),
        DHJoint(0.0, 0.0, -math.pi / 2, 0.0, (-math.pi, math.pi)),
        DHJoint(0.0, 0.0, math.pi / 2, 0.0, (-math.pi, math.pi)),
        DHJoint(0.0, 0.0, 0.0, 0.0, (-math.pi, math.pi)),
    ]
    arm = Arm(dh=rows)
    q0 = np.zeros(6)
    T = arm.fk(q0)
    assert T[:3, 3] == pytest.approx([1.0, 0.0, 0.0], abs=1e-12)
    T[:3, 3] = [0.7, 0.0, 0.0]
    msg = reach_diagnosis(arm, T, q0)
    assert "near a singularity (manipulability" in msg, msg
    off_mm = float(msg.split("closest pose is ")[1].split(" mm")[0])
    assert off_mm == pytest.approx(300.0, abs=1.0)
