"""The transform chain of the paper's eq. (1)-(2) and the relative-pose law.

Frames (all 4x4 homogeneous transforms, metres):

``T_w_mb``   world <- master base (eq. 1)
``T_mb_sb``  master base <- slave base (eq. 2, the calibration result)
``T_me_st``  master end (the workpiece point) <- slave tool (the torch): the
             fixed relative pose the coordination must hold.

The relative-pose law: the slave tool's desired pose is the master's end pose
followed by ``T_me_st``.  In the slave's base frame::

    T_sb_st* = inv(T_mb_sb) @ T_mb_me(q_m) @ T_me_st

Pure functions on arrays; :class:`FrameChain` bundles one cell's transforms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation
from spatialmath import base as smb


def transform(xyz_m=(0.0, 0.0, 0.0), rpy_rad=(0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 transform from a translation (m) and roll-pitch-yaw angles (rad, XYZ order: Rz(y) Ry(p) Rx(r))."""
    T = np.eye(4)
    T[:3, :3] = smb.rpy2r(np.asarray(rpy_rad, dtype=float), order="zyx")
    T[:3, 3] = np.asarray(xyz_m, dtype=float)
    return T


def rpy(T) -> np.ndarray:
    """Roll-pitch-yaw angles (rad) of a transform's rotation, inverse of :func:`transform`."""
    return np.asarray(smb.tr2rpy(np.asarray(T)[:3, :3], order="zyx"), dtype=float)


def inv(T) -> np.ndarray:
    """Inverse of a rigid transform (uses R^T, no general matrix inverse)."""
    T = np.asarray(T, dtype=float)
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def is_rigid(T, tol: float = 1e-9) -> bool:
    """True if T is a 4x4 rigid transform (orthonormal rotation with det +1, last row 0 0 0 1)."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return bool(
        np.allclose(R.T @ R, np.eye(3), atol=tol)
        and abs(np.linalg.det(R) - 1.0) < tol
        and np.allclose(T[3], [0, 0, 0, 1], atol=tol)
    )


def rotation_error(R_actual, R_desired) -> np.ndarray:
    """Rotation vector (rad) of R_desired relative to R_actual, expressed in the world frame."""
    R = np.asarray(R_desired) @ np.asarray(R_actual).T
    return np.asarray(smb.trlog(R, twist=True), dtype=float) if not np.allclose(R, np.eye(3)) else np.zeros(3)


def _exp_one(x: float, y: float, z: float) -> np.ndarray:
    th = math.sqrt(x * x + y * y + z * z)
    if th < 1e-8:
        return np.array([[1.0, -z, y], [z, 1.0, -x], [-y, x, 1.0]])
    kx, ky, kz = x / th, y / th, z / th
    s, c = math.sin(th), 1.0 - math.cos(th)
    return np.array(
        [
            [1.0 - c * (ky * ky + kz * kz), -s * kz + c * kx * ky, s * ky + c * kx * kz],
            [s * kz + c * kx * ky, 1.0 - c * (kx * kx + kz * kz), -s * kx + c * ky * kz],
            [-s * ky + c * kx * kz, s * kx + c * ky * kz, 1.0 - c * (kx * kx + ky * ky)],
        ]
    )


def exp_so3(w) -> np.ndarray:
    """Rotation matrix of a rotation vector (rad), or a stack (n, 3) -> (n, 3, 3) (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    if w.shape == (3,):  # the closed loop's case: plain floats are ~20x faster than array ops here
        return _exp_one(float(w[0]), float(w[1]), float(w[2]))
    single = w.ndim == 1
    ws = w[None] if single else w
    th = np.linalg.norm(ws, axis=1)
    small = th < 1e-8
    k = ws / np.where(small, 1.0, th)[:, None]
    K = np.zeros((len(ws), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s = np.where(small, 0.0, np.sin(th))[:, None, None]
    c = np.where(small, 0.0, 1.0 - np.cos(th))[:, None, None]
    R = np.eye(3)[None] + s * K + c * (K @ K)
    if np.any(small):  # first order: I + [w]x
        W = np.zeros((int(small.sum()), 3, 3))
        wsm = ws[small]
        W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -wsm[:, 2], wsm[:, 1], -wsm[:, 0]
        W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = wsm[:, 2], -wsm[:, 1], wsm[:, 0]
        R[small] = np.eye(3)[None] + W
    return R[0] if single else R


def log_so3(R) -> np.ndarray:
    """Rotation vector (rad) of a rotation matrix, or a stack (n, 3, 3) -> (n, 3).

    Closed form ``theta / (2 sin theta) * vee(R - R^T)`` (the closed loop
    calls this every sample: about 5x faster than scipy's ``Rotation``, which
    the tests use as the reference); angles within 1e-3 rad of pi, where the
    closed form loses accuracy, go to scipy.
    """
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        vx, vy, vz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
        c = min(1.0, max(-1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) * 0.5))
        th = math.acos(c)
        if th > math.pi - 1e-3:
            return Rotation.from_matrix(R).as_rotvec()
        f = 0.5 + th * th / 12.0 if th < 1e-6 else th / (2.0 * math.sin(th))
        return np.array([f * vx, f * vy, f * vz])
    single = R.ndim == 2
    Rs = R[None] if single else R
    v = np.stack([Rs[:, 2, 1] - Rs[:, 1, 2], Rs[:, 0, 2] - Rs[:, 2, 0], Rs[:, 1, 0] - Rs[:, 0, 1]], axis=1)
    c = np.clip((Rs[:, 0, 0] + Rs[:, 1, 1] + Rs[:, 2, 2] - 1.0) * 0.5, -1.0, 1.0)
    th = np.arccos(c)
    s = np.sin(th)
    small = th < 1e-6
    f = np.where(small, 0.5 + th * th / 12.0, th / (2.0 * np.where(small, 1.0, s)))
    w = f[:, None] * v
    near_pi = th > np.pi - 1e-3
    if np.any(near_pi):
        w[near_pi] = Rotation.from_matrix(Rs[near_pi]).as_rotvec()
    return w[0] if single else w


def rotation_angle(R_a, R_b) -> np.ndarray:
    """Angle (rad) of the rotation between orientations R_a and R_b (stacks allowed).

    atan2 of the rotation's sine (from its skew part) and cosine (from its
    trace): accurate at every angle.  ``arccos`` of the trace alone resolves
    small angles only to about 1.5e-8 rad (the spacing of doubles near 1).
    """
    Ra = np.asarray(R_a, dtype=float)
    Rb = np.asarray(R_b, dtype=float)
    rel = np.swapaxes(Ra, -1, -2) @ Rb
    c = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    w = np.stack([rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0], rel[..., 1, 0] - rel[..., 0, 1]], axis=-1)
    return np.arctan2(0.5 * np.linalg.norm(w, axis=-1), c)


@dataclass(frozen=True)
class FrameChain:
    """The transforms of one dual-arm cell (see the module docstring)."""

    T_w_mb: np.ndarray
    T_mb_sb: np.ndarray
    T_me_st: np.ndarray

    @property
    def T_w_sb(self) -> np.ndarray:
        """World <- slave base."""
        return self.T_w_mb @ self.T_mb_sb

    def slave_tool_desired(self, T_w_me) -> np.ndarray:
        """Desired slave-tool pose in the world from the master's end pose in the world."""
        return np.asarray(T_w_me) @ self.T_me_st

    def slave_tool_desired_in_slave_base(self, T_mb_me) -> np.ndarray:
        """Eq. (2) chain: desired slave tool in the slave base from the master end in the master base."""
        return inv(self.T_mb_sb) @ np.asarray(T_mb_me) @ self.T_me_st

    def master_end_from_slave_tool(self, T_w_st) -> np.ndarray:
        """The master-end pose that makes ``T_w_st`` the desired slave-tool pose (inverse law)."""
        return np.asarray(T_w_st) @ inv(self.T_me_st)


__all__ = ["FrameChain", "exp_so3", "inv", "is_rigid", "log_so3", "rotation_angle", "rotation_error", "rpy", "transform"]
