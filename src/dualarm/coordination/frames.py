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
from numba import njit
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


# ------------------------------------------------------------ compiled kernels
# The one implementation of the per-sample frame arithmetic: the public
# functions below and the closed loop (dualarm.sim.loop) call these.
@njit(cache=True, nogil=True)
def mul3_into(A, B, out):  # pragma: no cover - compiled
    """out = A @ B for 3x3 matrices (out must not alias A or B)."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for m in range(3):
                s += A[i, m] * B[m, j]
            out[i, j] = s


@njit(cache=True, nogil=True)
def mul3t_into(A, B, out):  # pragma: no cover - compiled
    """out = A @ B.T for 3x3 matrices (out must not alias A or B)."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for m in range(3):
                s += A[i, m] * B[j, m]
            out[i, j] = s


@njit(cache=True, nogil=True)
def mul4_into(A, B, out):  # pragma: no cover - compiled
    """out = A @ B for 4x4 transforms (out must not alias A or B)."""
    for i in range(4):
        for j in range(4):
            s = 0.0
            for m in range(4):
                s += A[i, m] * B[m, j]
            out[i, j] = s


@njit(cache=True, nogil=True)
def to_task_into(p, T_w_task, out, o):  # pragma: no cover - compiled
    """out[o:o+3] = R^T (p - t): a world point (m) in the task frame ``T_w_task`` = [R t]."""
    d0 = p[0] - T_w_task[0, 3]
    d1 = p[1] - T_w_task[1, 3]
    d2 = p[2] - T_w_task[2, 3]
    for c in range(3):
        out[o + c] = d0 * T_w_task[0, c] + d1 * T_w_task[1, c] + d2 * T_w_task[2, c]


@njit(cache=True, nogil=True)
def exp_so3_into(x, y, z, out):  # pragma: no cover - compiled
    """Rotation matrix of the rotation vector (x, y, z) (rad) into ``out`` (3x3), Rodrigues.

    Below 1e-8 rad the first order ``I + [w]x`` (exact to rounding there).
    """
    th = math.sqrt(x * x + y * y + z * z)
    if th < 1e-8:
        out[0, 0], out[0, 1], out[0, 2] = 1.0, -z, y
        out[1, 0], out[1, 1], out[1, 2] = z, 1.0, -x
        out[2, 0], out[2, 1], out[2, 2] = -y, x, 1.0
        return
    kx, ky, kz = x / th, y / th, z / th
    s, c = math.sin(th), 1.0 - math.cos(th)
    out[0, 0] = 1.0 - c * (ky * ky + kz * kz)
    out[0, 1] = -s * kz + c * kx * ky
    out[0, 2] = s * ky + c * kx * kz
    out[1, 0] = s * kz + c * kx * ky
    out[1, 1] = 1.0 - c * (kx * kx + kz * kz)
    out[1, 2] = -s * kx + c * ky * kz
    out[2, 0] = -s * ky + c * kx * kz
    out[2, 1] = s * kx + c * ky * kz
    out[2, 2] = 1.0 - c * (kx * kx + ky * ky)


@njit(cache=True, nogil=True)
def log_so3_into(R, out):  # pragma: no cover - compiled
    """Rotation vector (rad) of the rotation matrix R into ``out`` (3,).

    Closed form ``theta / (2 sin theta) * vee(R - R^T)``; within 1e-3 rad
    of pi, where it loses accuracy, the axis comes from the symmetric part
    and the angle from both parts (atan2): agrees with scipy's ``Rotation``
    (the tests' reference) to ~1e-12 at every angle.  The arithmetic is
    :func:`log_so3_of`'s (on the nine entries).
    """
    out[0], out[1], out[2] = log_so3_of(R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2])


@njit(cache=True, nogil=True)
def log_so3_of(r00, r01, r02, r10, r11, r12, r20, r21, r22):  # pragma: no cover - compiled
    """The rotation vector (rad) of R = [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]] as a tuple: the one
    implementation of :func:`log_so3_into`, on scalars, for a caller that forms R in registers."""
    vx, vy, vz = r21 - r12, r02 - r20, r10 - r01
    c = min(1.0, max(-1.0, (r00 + r11 + r22 - 1.0) * 0.5))
    th = math.acos(c)
    if th > math.pi - 1e-3:
        # R + R^T = 2 cos(th) I + 2 (1 - cos(th)) k k^T: the largest diagonal gives the best column
        omc = 1.0 - c
        i, rii = 0, r00
        if r11 > rii:
            i, rii = 1, r11
        if r22 > rii:
            i, rii = 2, r22
        kk = math.sqrt(max((rii - c) / omc, 0.0))
        d = 2.0 * omc * kk
        if i == 0:
            k0, k1, k2 = kk, (r10 + r01) / d, (r20 + r02) / d
        elif i == 1:
            k0, k1, k2 = (r01 + r10) / d, kk, (r21 + r12) / d
        else:
            k0, k1, k2 = (r02 + r20) / d, (r12 + r21) / d, kk
        n = math.sqrt(k0 * k0 + k1 * k1 + k2 * k2)
        k0, k1, k2 = k0 / n, k1 / n, k2 / n
        if k0 * vx + k1 * vy + k2 * vz < 0.0:  # the skew part carries the sign (2 sin(th) k)
            k0, k1, k2 = -k0, -k1, -k2
        s = 0.5 * (k0 * vx + k1 * vy + k2 * vz)
        th = math.atan2(s, c)
        return th * k0, th * k1, th * k2
    f = 0.5 + th * th / 12.0 if th < 1e-6 else th / (2.0 * math.sin(th))
    return f * vx, f * vy, f * vz


@njit(cache=True, nogil=True)
def log_left_rows_into(D, Q, k0, out, o):  # pragma: no cover - compiled
    """out[i, o:o+3] = the rotation vector (rad) of D @ Q[k0 + i] for every row i of ``out``: D (3, 3), Q (m, 3, 3).

    The same numbers as :func:`mul3_into` then :func:`log_so3_into` (the products summed in the same order),
    with D's entries and each product in registers (the pose reference's horizon: 50 rotations a sample).
    """
    d00, d01, d02, d10, d11, d12, d20, d21, d22 = D[0, 0], D[0, 1], D[0, 2], D[1, 0], D[1, 1], D[1, 2], D[2, 0], D[2, 1], D[2, 2]
    for i in range(out.shape[0]):
        q = Q[k0 + i]
        q00, q01, q02, q10, q11, q12, q20, q21, q22 = q[0, 0], q[0, 1], q[0, 2], q[1, 0], q[1, 1], q[1, 2], q[2, 0], q[2, 1], q[2, 2]
        # as mul3_into: ((0 + a0 b0) + a1 b1) + a2 b2 (the 0 keeps its signed zeros)
        x, y, z = log_so3_of(
            ((0.0 + d00 * q00) + d01 * q10) + d02 * q20, ((0.0 + d00 * q01) + d01 * q11) + d02 * q21, ((0.0 + d00 * q02) + d01 * q12) + d02 * q22,
            ((0.0 + d10 * q00) + d11 * q10) + d12 * q20, ((0.0 + d10 * q01) + d11 * q11) + d12 * q21, ((0.0 + d10 * q02) + d11 * q12) + d12 * q22,
            ((0.0 + d20 * q00) + d21 * q10) + d22 * q20, ((0.0 + d20 * q01) + d21 * q11) + d22 * q21, ((0.0 + d20 * q02) + d21 * q12) + d22 * q22,
        )
        out[i, o] = x
        out[i, o + 1] = y
        out[i, o + 2] = z


@njit(cache=True, nogil=True)
def _exp_many(w, out):  # pragma: no cover - compiled
    for i in range(w.shape[0]):
        exp_so3_into(w[i, 0], w[i, 1], w[i, 2], out[i])


@njit(cache=True, nogil=True)
def _log_many(R, out):  # pragma: no cover - compiled
    for i in range(R.shape[0]):
        log_so3_into(R[i], out[i])


def exp_so3(w) -> np.ndarray:
    """Rotation matrix of a rotation vector (rad), or a stack (n, 3) -> (n, 3, 3) (Rodrigues, :func:`exp_so3_into`)."""
    w = np.asarray(w, dtype=float)
    if w.shape == (3,):
        out = np.empty((3, 3))
        exp_so3_into(float(w[0]), float(w[1]), float(w[2]), out)
        return out
    if w.ndim != 2 or w.shape[1] != 3:
        raise ValueError(f"rotation vectors must have shape (3,) or (n, 3), got {w.shape}")
    out = np.empty((w.shape[0], 3, 3))
    _exp_many(np.ascontiguousarray(w), out)
    return out


def log_so3(R) -> np.ndarray:
    """Rotation vector (rad) of a rotation matrix, or a stack (n, 3, 3) -> (n, 3) (:func:`log_so3_into`)."""
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        out = np.empty(3)
        log_so3_into(np.ascontiguousarray(R), out)
        return out
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f"rotation matrices must have shape (3, 3) or (n, 3, 3), got {R.shape}")
    out = np.empty((R.shape[0], 3))
    _log_many(np.ascontiguousarray(R), out)
    return out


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


__all__ = ["FrameChain", "exp_so3", "exp_so3_into", "inv", "is_rigid", "log_left_rows_into", "log_so3", "log_so3_into", "log_so3_of", "rotation_angle", "rotation_error", "rpy", "transform"]
