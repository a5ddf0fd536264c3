"""Forward kinematics and the base-frame Jacobian, compiled: replicas of the toolbox's ``_c_ETS_fkine`` and ``_c_ETS_jacob0``.

The 4x4 products in Eigen's summation order, :func:`fk_into` and
:func:`jacob0_into`; the table they take, the floating-point order and what
is verified are described in :mod:`dualarm.robot._kin_kernels`.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["fk_into", "jacob0_into"]

_jit = njit(cache=True, nogil=True)


# --------------------------------------------------------------------------- 4x4 helpers
@_jit
def _rmul_const(u, M):
    """U @ M for homogeneous U (the 12-tuple of its top three rows) and M (bottom rows [0 0 0 1]), Eigen's summation order."""
    m00 = M[0, 0]
    m01 = M[0, 1]
    m02 = M[0, 2]
    m03 = M[0, 3]
    m10 = M[1, 0]
    m11 = M[1, 1]
    m12 = M[1, 2]
    m13 = M[1, 3]
    m20 = M[2, 0]
    m21 = M[2, 1]
    m22 = M[2, 2]
    m23 = M[2, 3]
    a0, a1, a2, a3, b0, b1, b2, b3, c0, c1, c2, c3 = u
    return (
        (a0 * m00 + a1 * m10) + a2 * m20, (a0 * m01 + a1 * m11) + a2 * m21, (a0 * m02 + a1 * m12) + a2 * m22,
        ((a0 * m03 + a1 * m13) + a2 * m23) + a3,
        (b0 * m00 + b1 * m10) + b2 * m20, (b0 * m01 + b1 * m11) + b2 * m21, (b0 * m02 + b1 * m12) + b2 * m22,
        ((b0 * m03 + b1 * m13) + b2 * m23) + b3,
        (c0 * m00 + c1 * m10) + c2 * m20, (c0 * m01 + c1 * m11) + c2 * m21, (c0 * m02 + c1 * m12) + c2 * m22,
        ((c0 * m03 + c1 * m13) + c2 * m23) + c3,
    )  # fmt: skip


@_jit
def _rows(C):
    """The top three rows of a 4x4 C as a 12-tuple."""
    return (C[0, 0], C[0, 1], C[0, 2], C[0, 3], C[1, 0], C[1, 1], C[1, 2], C[1, 3], C[2, 0], C[2, 1], C[2, 2], C[2, 3])


@_jit
def _set_rows(u, C):
    """C's top three rows <- the 12-tuple u."""
    for i in range(3):
        for c in range(4):
            C[i, c] = u[4 * i + c]


@_jit
def _mul_const_right(C, M):
    """C <- C @ M for homogeneous C, M (bottom rows [0 0 0 1]), Eigen's summation order (:func:`_rmul_const`)."""
    _set_rows(_rmul_const(_rows(C), M), C)


@_jit
def _lmul_const(M, u):
    """M @ U for homogeneous M, U (U as the 12-tuple of its top three rows), Eigen's summation order."""
    m00 = M[0, 0]
    m01 = M[0, 1]
    m02 = M[0, 2]
    m10 = M[1, 0]
    m11 = M[1, 1]
    m12 = M[1, 2]
    m20 = M[2, 0]
    m21 = M[2, 1]
    m22 = M[2, 2]
    return (
        (m00 * u[0] + m01 * u[4]) + m02 * u[8],
        (m00 * u[1] + m01 * u[5]) + m02 * u[9],
        (m00 * u[2] + m01 * u[6]) + m02 * u[10],
        ((m00 * u[3] + m01 * u[7]) + m02 * u[11]) + M[0, 3],
        (m10 * u[0] + m11 * u[4]) + m12 * u[8],
        (m10 * u[1] + m11 * u[5]) + m12 * u[9],
        (m10 * u[2] + m11 * u[6]) + m12 * u[10],
        ((m10 * u[3] + m11 * u[7]) + m12 * u[11]) + M[1, 3],
        (m20 * u[0] + m21 * u[4]) + m22 * u[8],
        (m20 * u[1] + m21 * u[5]) + m22 * u[9],
        (m20 * u[2] + m21 * u[6]) + m22 * u[10],
        ((m20 * u[3] + m21 * u[7]) + m22 * u[11]) + M[2, 3],
    )


@_jit
def _lmul_joint(code, v, u):
    """E(code, v) @ U, U as a 12-tuple."""
    if code & 8:
        v = -v
    axis = code & 7
    if axis < 3:
        ct = math.cos(v)
        st = math.sin(v)
        if axis == 0:  # rows 1, 2
            return (
                u[0], u[1], u[2], u[3],
                ct * u[4] - st * u[8], ct * u[5] - st * u[9], ct * u[6] - st * u[10], ct * u[7] - st * u[11],
                st * u[4] + ct * u[8], st * u[5] + ct * u[9], st * u[6] + ct * u[10], st * u[7] + ct * u[11],
            )  # fmt: skip
        if axis == 1:  # rows 0, 2
            return (
                ct * u[0] + st * u[8], ct * u[1] + st * u[9], ct * u[2] + st * u[10], ct * u[3] + st * u[11],
                u[4], u[5], u[6], u[7],
                ct * u[8] - st * u[0], ct * u[9] - st * u[1], ct * u[10] - st * u[2], ct * u[11] - st * u[3],
            )  # fmt: skip
        return (  # rows 0, 1
            ct * u[0] - st * u[4], ct * u[1] - st * u[5], ct * u[2] - st * u[6], ct * u[3] - st * u[7],
            st * u[0] + ct * u[4], st * u[1] + ct * u[5], st * u[2] + ct * u[6], st * u[3] + ct * u[7],
            u[8], u[9], u[10], u[11],
        )  # fmt: skip
    if axis == 3:
        return (u[0], u[1], u[2], u[3] + v, u[4], u[5], u[6], u[7], u[8], u[9], u[10], u[11])
    if axis == 4:
        return (u[0], u[1], u[2], u[3], u[4], u[5], u[6], u[7] + v, u[8], u[9], u[10], u[11])
    return (u[0], u[1], u[2], u[3], u[4], u[5], u[6], u[7], u[8], u[9], u[10], u[11] + v)


@_jit
def _rmul_joint(u, code, v):
    """U @ E(code, v), U as a 12-tuple: the elementary transform of the toolbox's fknm (rx/ry/rz/tx/ty/tz)."""
    if code & 8:
        v = -v
    axis = code & 7
    a0, a1, a2, a3, b0, b1, b2, b3, c0, c1, c2, c3 = u
    if axis < 3:
        ct = math.cos(v)
        st = math.sin(v)
        if axis == 0:  # columns 1, 2
            return (a0, a1 * ct + a2 * st, a2 * ct - a1 * st, a3, b0, b1 * ct + b2 * st, b2 * ct - b1 * st, b3,
                    c0, c1 * ct + c2 * st, c2 * ct - c1 * st, c3)  # fmt: skip
        if axis == 1:  # columns 0, 2
            return (a0 * ct - a2 * st, a1, a0 * st + a2 * ct, a3, b0 * ct - b2 * st, b1, b0 * st + b2 * ct, b3,
                    c0 * ct - c2 * st, c1, c0 * st + c2 * ct, c3)  # fmt: skip
        return (a0 * ct + a1 * st, a1 * ct - a0 * st, a2, a3, b0 * ct + b1 * st, b1 * ct - b0 * st, b2, b3,
                c0 * ct + c1 * st, c1 * ct - c0 * st, c2, c3)  # fmt: skip  (columns 0, 1)
    if axis == 3:
        return (a0, a1, a2, a0 * v + a3, b0, b1, b2, b0 * v + b3, c0, c1, c2, c0 * v + c3)
    if axis == 4:
        return (a0, a1, a2, a1 * v + a3, b0, b1, b2, b1 * v + b3, c0, c1, c2, c1 * v + c3)
    return (a0, a1, a2, a2 * v + a3, b0, b1, b2, b2 * v + b3, c0, c1, c2, c2 * v + c3)


@_jit
def _mul_joint_right(C, code, v):
    """C <- C @ E(code, v) (:func:`_rmul_joint`)."""
    _set_rows(_rmul_joint(_rows(C), code, v), C)


@_jit
def _copy44(src, dst):
    for i in range(4):
        for j in range(4):
            dst[i, j] = src[i, j]


@_jit
def _n_joints(jtype):
    n = 0
    for k in range(jtype.shape[0]):
        if jtype[k] >= 0:
            n += 1
    return n


# --------------------------------------------------------------------------- kinematics
@_jit
def fk_into(consts, jtype, q, out):
    """out (4, 4) <- tool pose consts[0] @ E(jtype[0], q[0]) @ consts[1] @ ... @ consts[K]."""
    if q.shape[0] != _n_joints(jtype) or consts.shape[0] != jtype.shape[0] + 1:
        raise ValueError("fk_into: q or consts do not fit the joint table")
    # the product's top rows as a 12-tuple (in registers), the bottom row consts[0]'s ([0 0 0 1])
    u = _rows(consts[0])
    j = 0
    for k in range(jtype.shape[0]):
        code = jtype[k]
        if code >= 0:
            u = _rmul_joint(u, code, q[j])
            j += 1
        u = _rmul_const(u, consts[k + 1])
    _set_rows(u, out)
    for c in range(4):
        out[3, c] = consts[0][3, c]


@_jit
def jacob0_into(consts, jtype, q, out):
    """out (6, n) <- geometric Jacobian in the base (world) frame, rows [v; w], as the toolbox's jacob0.

    As the C++: walk the chain backwards keeping U = (product of the elements after
    the current one); joint j's column comes from U's rows, in U's frame; at
    the end both halves of every column are rotated by U.R (U is then the
    tool pose) into the base frame.
    """
    n = out.shape[1]
    K = jtype.shape[0]
    if n != _n_joints(jtype) or q.shape[0] != n or consts.shape[0] != K + 1:
        raise ValueError("jacob0_into: out, q or consts do not fit the joint table")
    M = consts[K]
    u = (
        M[0, 0], M[0, 1], M[0, 2], M[0, 3],
        M[1, 0], M[1, 1], M[1, 2], M[1, 3],
        M[2, 0], M[2, 1], M[2, 2], M[2, 3],
    )  # fmt: skip
    j = n - 1
    for k in range(K - 1, -1, -1):
        code = jtype[k]
        if code >= 0:
            axis = code & 7
            if axis == 0:
                out[0, j] = u[8] * u[7] - u[4] * u[11]
                out[1, j] = u[9] * u[7] - u[5] * u[11]
                out[2, j] = u[10] * u[7] - u[6] * u[11]
                out[3, j] = u[0]
                out[4, j] = u[1]
                out[5, j] = u[2]
            elif axis == 1:
                out[0, j] = u[0] * u[11] - u[8] * u[3]
                out[1, j] = u[1] * u[11] - u[9] * u[3]
                out[2, j] = u[2] * u[11] - u[10] * u[3]
                out[3, j] = u[4]
                out[4, j] = u[5]
                out[5, j] = u[6]
            elif axis == 2:
                out[0, j] = u[4] * u[3] - u[0] * u[7]
                out[1, j] = u[5] * u[3] - u[1] * u[7]
                out[2, j] = u[6] * u[3] - u[2] * u[7]
                out[3, j] = u[8]
                out[4, j] = u[9]
                out[5, j] = u[10]
            else:
                r = 4 * (axis - 3)
                out[0, j] = u[r]
                out[1, j] = u[r + 1]
                out[2, j] = u[r + 2]
                out[3, j] = 0.0
                out[4, j] = 0.0
                out[5, j] = 0.0
            if code & 8:
                for c in range(6):
                    out[c, j] = -out[c, j]
            u = _lmul_joint(code, q[j], u)
            j -= 1
        u = _lmul_const(consts[k], u)
    # J = diag(R, R) @ tJ, R = the tool orientation
    for j in range(n):
        t0 = out[0, j]
        t1 = out[1, j]
        t2 = out[2, j]
        t3 = out[3, j]
        t4 = out[4, j]
        t5 = out[5, j]
        for i in range(3):
            a = u[4 * i]
            b = u[4 * i + 1]
            c = u[4 * i + 2]
            out[i, j] = (a * t0 + b * t1) + c * t2
            out[3 + i, j] = (a * t3 + b * t4) + c * t5
