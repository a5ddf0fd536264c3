"""The transform chain of eq. (1)-(2) with random transforms, both ways."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm.coordination.frames import FrameChain, inv, is_rigid, rotation_error, rpy, transform


def random_T(rng) -> np.ndarray:
    return transform(rng.uniform(-1, 1, 3), rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi]))


@pytest.fixture
def rng():
    return np.random.default_rng(2024)


def test_inverse_and_rpy_round_trip(rng):
    for _ in range(20):
        T = random_T(rng)
        assert is_rigid(T)
        np.testing.assert_allclose(inv(T) @ T, np.eye(4), atol=1e-12)
        np.testing.assert_allclose(inv(T), np.linalg.inv(T), atol=1e-12)
        np.testing.assert_allclose(transform(T[:3, 3], rpy(T)), T, atol=1e-12)


def test_chain_both_ways(rng):
    for _ in range(20):
        chain = FrameChain(random_T(rng), random_T(rng), random_T(rng))
        T_mb_me = random_T(rng)
        T_w_me = chain.T_w_mb @ T_mb_me
        # world form and slave-base form of the relative-pose law agree
        T_w_st = chain.slave_tool_desired(T_w_me)
        T_sb_st = chain.slave_tool_desired_in_slave_base(T_mb_me)
        np.testing.assert_allclose(chain.T_w_sb @ T_sb_st, T_w_st, atol=1e-12)
        # and the inverse law recovers the master end
        np.testing.assert_allclose(chain.master_end_from_slave_tool(T_w_st), T_w_me, atol=1e-12)
        # the relative pose between the two ends is the fixed one, wherever the master is
        np.testing.assert_allclose(inv(T_w_me) @ T_w_st, chain.T_me_st, atol=1e-12)


def test_rotation_error_is_the_rotation_vector(rng):
    R = transform(rpy_rad=[0.2, -0.1, 0.4])[:3, :3]
    axis = np.array([1.0, 2.0, -0.5])
    axis /= np.linalg.norm(axis)
    from spatialmath import base as smb

    Rd = smb.angvec2r(0.3, axis) @ R
    np.testing.assert_allclose(rotation_error(R, Rd), 0.3 * axis, atol=1e-12)
    np.testing.assert_array_equal(rotation_error(R, R), np.zeros(3))


def test_is_rigid_rejects_non_rigid():
    T = np.eye(4)
    T[0, 0] = 1.1
    assert not is_rigid(T)
    assert not is_rigid(np.diag([1, 1, -1, 1.0]))


def test_log_so3_matches_scipy_everywhere():
    from scipy.spatial.transform import Rotation

    from dualarm.coordination.frames import exp_so3, log_so3

    rng = np.random.default_rng(9)
    rots = Rotation.random(500, random_state=3)
    ref = rots.as_rotvec()
    np.testing.assert_allclose(log_so3(rots.as_matrix()), ref, atol=1e-9)
    # tiny angles and angles near pi
    for th in (0.0, 1e-9, 1e-5, 0.3, np.pi - 1e-2, np.pi - 1e-4):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        np.testing.assert_allclose(log_so3(exp_so3(th * axis)), th * axis, atol=1e-9)


def test_exp_so3_matches_scipy():
    from scipy.spatial.transform import Rotation

    from dualarm.coordination.frames import exp_so3

    w = np.random.default_rng(2).normal(size=(200, 3))
    w[0] = 0.0
    w[1] = [1e-10, 0, 0]
    np.testing.assert_allclose(exp_so3(w), Rotation.from_rotvec(w).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(exp_so3(w[5]), Rotation.from_rotvec(w[5]).as_matrix(), atol=1e-12)


@pytest.mark.parametrize("angle", [1e-9, 1e-7, 1e-4, 0.3, 2.0, np.pi - 1e-6])
def test_rotation_angle_is_accurate_at_every_angle(angle):
    """The angle between two orientations equals the rotation vector's norm, also far below arccos' resolution (~1.5e-8 rad)."""
    from dualarm.coordination.frames import exp_so3, rotation_angle

    rng = np.random.default_rng(3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R0 = exp_so3(rng.normal(size=3))
    R1 = R0 @ exp_so3(angle * axis)
    assert rotation_angle(R0, R1) == pytest.approx(angle, rel=1e-9, abs=2e-15)
    stack = rotation_angle(np.stack([R0, R1]), np.stack([R1, R0]))
    np.testing.assert_allclose(stack, angle, rtol=1e-9, atol=2e-15)
