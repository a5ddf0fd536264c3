"""Compiled (numba) copy of the arm kinematics that :class:`~dualarm.robot.arm.Arm` gets from the toolbox.

The functions here reproduce, operation for operation, the Robotics Toolbox's
C++ kernels behind ``Arm.fk`` / ``Arm.jacobian`` / ``Arm.ik``
(``_c_ETS_fkine``, ``_c_ETS_jacob0`` and
``_c_IK_LM_c(fknm, T, q0, ilimit, 1, tol, True, None, lam, "chan")``), so
that a whole closed-loop simulation can run inside one ``@njit`` function.
Every kernel is ``@njit(cache=True, nogil=True)``, takes float64 C-contiguous
arrays (other layouts work but compile another specialisation) and can be
called from other njit code.  No fastmath: it would change the rounding.

Kinematic table (built once, in Python, by :func:`kin_table`)
-------------------------------------------------------------
``consts`` (K+1, 4, 4), ``jtype`` (K,) int64, ``qlim`` (2, n)::

    T(q) = consts[0] @ E(jtype[0], .) @ consts[1] @ ... @ E(jtype[K-1], .) @ consts[K]

``jtype`` codes: 0 Rx, 1 Ry, 2 Rz, 3 tx, 4 ty, 5 tz, plus 8 if the joint is
flipped (its variable negated); the joints take q[0], q[1], ... in order.
The default table merges each run of constant elements into one matrix, so
K = n.  ``kin_table(arm, exact=True)`` keeps every constant element of the
toolbox's sequence on its own (code -1 = "no joint after this constant"),
K >= n (9 to 16 for the arms tested): the kernels then perform exactly the
floating-point operations of the toolbox's C++ and agree with it bit for bit
(FK, Jacobian, every IK iterate, residual, iteration count).  With merged
constants the products are associated differently: FK and Jacobian move by up
to ~4e-16, and IK makes the same decisions (success, iteration count, in all
cases measured) but lands on a q that differs by typically < 1e-12, up to 2e-11
after long searches, and its residual (E at convergence, i.e. rounding noise)
differs completely.  Use ``exact=True`` to
reproduce the toolbox; the kernels take n from q / out / qlim, never from
the table's length, and check that they fit.

Floating-point order
--------------------
The toolbox (Eigen 3.4, built for SSE2 without FMA) does not sum in textbook
order everywhere; the orders below were read from Eigen's sources and checked
against the toolbox's compiled module:

* 4x4 products: ((a0 b0 + a1 b1) + a2 b2) + a3 b3, structural zeros dropped
  (adding an exact zero does not change a sum).
* angle-axis error: rows 0, 1 of Tep.R @ Te.R^T sequential, row 2 as
  a0 + (a1 + a2); trace as R00 + (R11 + R22); |li| as sqrt((l0^2 + l1^2) + l2^2);
  below |li| 1e-6 Eigen's AngleAxisd(Quaternion(R)), including stableNorm.
* E = 0.5 e'We e (We = I) as (x0 + (x2 + x4)) + (x1 + (x3 + x5)).
* the Chan step (J'J + lam E I)^-1 J'e: J'e and J'J sequential over the 6
  rows of J, the inverse from Eigen's unblocked partial-pivot LU followed by
  its blocked triangular solves of the identity (panels of 4, multiplication by
  the reciprocal of the pivots in the upper solve), then the inverse times J'e.

Bit-for-bit agreement is verified for 6-joint arms (the only ones ``Arm``
builds); other n are computed the same way but are not checked.

IK semantics copied from the C++ (where it differs from the Python ``IK_LM``,
which also inverts with LAPACK, evaluates E after every step and returns the
last iterate on failure)
-----------------------------------------------------------------------------
* the iteration counter starts at 1 and counts evaluations: an already
  converged seed returns 1 iteration; a search that runs out returns
  ``ilimit + 1`` (the ``ilimit``-th step is taken but never evaluated);
* the residual returned is the E of the last evaluation;
* on convergence revolute joints outside their limits are moved by whole
  turns (``_normalise_q``), then the limits are checked;
* on failure (iteration limit or a solution outside the limits) the C++ draws
  a fresh random configuration before giving up and returns *that* as q: we do
  the same with the same generator (the C library's ``rand()``, through Eigen's
  ``VectorXd::Random`` formula), so ``out_q`` matches the toolbox even then
  (given the same ``srand`` state) and is meaningless in both.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

__all__ = [
    "fk_into",
    "jacob0_into",
    "angle_axis_into",
    "ik_lm_chan",
    "arm_ik_into",
    "kin_table",
    "JOINT_CODES",
    "FLIP",
    "NO_JOINT",
]

#: jtype codes of the elementary joint transforms
JOINT_CODES = {"Rx": 0, "Ry": 1, "Rz": 2, "tx": 3, "ty": 4, "tz": 5}
#: added to a jtype code when the joint variable is negated
FLIP = 8
#: jtype of a slot without a joint (exact tables only)
NO_JOINT = -1

_PI = 3.14159265358979323846264338327950288  # the C++ PI (== math.pi)
_PI_X2 = 6.283185307179586  # the C++ PI_x2
_EPS = 2.220446049250313e-16  # NumTraits<double>::epsilon()
_HIGHEST = 1.7976931348623157e308  # NumTraits<double>::highest()
_RAND_MAX = 2147483647.0  # glibc RAND_MAX

# the C library's rand(), the generator behind Eigen's VectorXd::Random in the toolbox
_c_rand = types.ExternalFunction("rand", types.int32())
# the C library's pow(), which Python's float ** calls (LLVM rewrites pow(x, 2.0) as x * x,
# which differs from glibc's pow in the last bit for ~0.1 % of x)
_c_pow = types.ExternalFunction("pow", types.float64(types.float64, types.float64))

_jit = njit(cache=True, nogil=True)


# --------------------------------------------------------------------------- 4x4 helpers
@_jit
def _mul_const_right(C, M):
    """C <- C @ M for homogeneous C, M (bottom rows [0 0 0 1]), Eigen's summation order."""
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
    for i in range(3):
        a0 = C[i, 0]
        a1 = C[i, 1]
        a2 = C[i, 2]
        a3 = C[i, 3]
        C[i, 0] = (a0 * m00 + a1 * m10) + a2 * m20
        C[i, 1] = (a0 * m01 + a1 * m11) + a2 * m21
        C[i, 2] = (a0 * m02 + a1 * m12) + a2 * m22
        C[i, 3] = ((a0 * m03 + a1 * m13) + a2 * m23) + a3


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
def _mul_joint_right(C, code, v):
    """C <- C @ E(code, v): the elementary transform of the toolbox's fknm (rx/ry/rz/tx/ty/tz)."""
    if code & 8:
        v = -v
    axis = code & 7
    if axis < 3:
        ct = math.cos(v)
        st = math.sin(v)
        if axis == 0:  # columns 1, 2
            for i in range(3):
                a1 = C[i, 1]
                a2 = C[i, 2]
                C[i, 1] = a1 * ct + a2 * st
                C[i, 2] = a2 * ct - a1 * st
        elif axis == 1:  # columns 0, 2
            for i in range(3):
                a0 = C[i, 0]
                a2 = C[i, 2]
                C[i, 0] = a0 * ct - a2 * st
                C[i, 2] = a0 * st + a2 * ct
        else:  # columns 0, 1
            for i in range(3):
                a0 = C[i, 0]
                a1 = C[i, 1]
                C[i, 0] = a0 * ct + a1 * st
                C[i, 1] = a1 * ct - a0 * st
    else:
        k = axis - 3
        for i in range(3):
            C[i, 3] = C[i, k] * v + C[i, 3]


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
    _copy44(consts[0], out)
    j = 0
    for k in range(jtype.shape[0]):
        code = jtype[k]
        if code >= 0:
            _mul_joint_right(out, code, q[j])
            j += 1
        _mul_const_right(out, consts[k + 1])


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


# --------------------------------------------------------------------------- IK
@_jit
def angle_axis_into(Te, Tep, e):
    """e (6,) <- [Tep.t - Te.t; angle-axis of Tep.R @ Te.R^T], the toolbox's ``_angle_axis``."""
    e[0] = Tep[0, 3] - Te[0, 3]
    e[1] = Tep[1, 3] - Te[1, 3]
    e[2] = Tep[2, 3] - Te[2, 3]
    # R = Tep.R @ Te.R^T: rows 0-1 come from Eigen's packet path, row 2 from its coefficient path
    r00 = (Tep[0, 0] * Te[0, 0] + Tep[0, 1] * Te[0, 1]) + Tep[0, 2] * Te[0, 2]
    r01 = (Tep[0, 0] * Te[1, 0] + Tep[0, 1] * Te[1, 1]) + Tep[0, 2] * Te[1, 2]
    r02 = (Tep[0, 0] * Te[2, 0] + Tep[0, 1] * Te[2, 1]) + Tep[0, 2] * Te[2, 2]
    r10 = (Tep[1, 0] * Te[0, 0] + Tep[1, 1] * Te[0, 1]) + Tep[1, 2] * Te[0, 2]
    r11 = (Tep[1, 0] * Te[1, 0] + Tep[1, 1] * Te[1, 1]) + Tep[1, 2] * Te[1, 2]
    r12 = (Tep[1, 0] * Te[2, 0] + Tep[1, 1] * Te[2, 1]) + Tep[1, 2] * Te[2, 2]
    r20 = Tep[2, 0] * Te[0, 0] + (Tep[2, 1] * Te[0, 1] + Tep[2, 2] * Te[0, 2])
    r21 = Tep[2, 0] * Te[1, 0] + (Tep[2, 1] * Te[1, 1] + Tep[2, 2] * Te[1, 2])
    r22 = Tep[2, 0] * Te[2, 0] + (Tep[2, 1] * Te[2, 1] + Tep[2, 2] * Te[2, 2])
    l0 = r21 - r12
    l1 = r02 - r20
    l2 = r10 - r01
    li_norm = math.sqrt((l0 * l0 + l1 * l1) + l2 * l2)
    trace = r00 + (r11 + r22)
    if li_norm < 1e-6:
        # near 0 and near pi: Eigen's AngleAxisd(R), via Quaternion(R) (Shoemake)
        if trace > 0.0:
            t = math.sqrt(trace + 1.0)
            w = 0.5 * t
            t = 0.5 / t
            x = (r21 - r12) * t
            y = (r02 - r20) * t
            z = (r10 - r01) * t
        else:
            i = 0
            if r11 > r00:
                i = 1
            dii = r00 if i == 0 else r11
            if r22 > dii:
                i = 2
            # (i, j, k) cyclic; m(a, b) picked from the locals
            if i == 0:
                t = math.sqrt(r00 - r11 - r22 + 1.0)
                x = 0.5 * t
                t = 0.5 / t
                w = (r21 - r12) * t
                y = (r10 + r01) * t
                z = (r20 + r02) * t
            elif i == 1:
                t = math.sqrt(r11 - r22 - r00 + 1.0)
                y = 0.5 * t
                t = 0.5 / t
                w = (r02 - r20) * t
                z = (r21 + r12) * t
                x = (r01 + r10) * t
            else:
                t = math.sqrt(r22 - r00 - r11 + 1.0)
                z = 0.5 * t
                t = 0.5 / t
                w = (r10 - r01) * t
                x = (r02 + r20) * t
                y = (r12 + r21) * t
        nrm = math.sqrt((x * x + y * y) + z * z)
        if nrm < _EPS:
            # q.vec().stableNorm()
            m = max(abs(x), max(abs(y), abs(z)))
            if m > 0.0:
                tmp = 1.0 / m
                if tmp > _HIGHEST:
                    inv = _HIGHEST
                    scale = 1.0 / inv
                elif m > _HIGHEST:
                    inv = 1.0
                    scale = m
                else:
                    inv = tmp
                    scale = m
                xs = x * inv
                ys = y * inv
                zs = z * inv
                nrm = scale * math.sqrt((xs * xs + ys * ys) + zs * zs)
            elif m != m:
                nrm = m
            else:
                nrm = 0.0
        if nrm != 0.0:
            angle = 2.0 * math.atan2(nrm, abs(w))
            if w < 0.0:
                nrm = -nrm
            e[3] = angle * (x / nrm)
            e[4] = angle * (y / nrm)
            e[5] = angle * (z / nrm)
        else:
            e[3] = 0.0  # angle 0 times axis (1, 0, 0)
            e[4] = 0.0
            e[5] = 0.0
    else:
        ang = math.atan2(li_norm, trace - 1.0)
        e[3] = (ang * l0) / li_norm
        e[4] = (ang * l1) / li_norm
        e[5] = (ang * l2) / li_norm


@_jit
def _half_sq_err(e):
    """E = 0.5 e' e in Eigen's (vectorised, unrolled) order."""
    x0 = (0.5 * e[0]) * e[0]
    x1 = (0.5 * e[1]) * e[1]
    x2 = (0.5 * e[2]) * e[2]
    x3 = (0.5 * e[3]) * e[3]
    x4 = (0.5 * e[4]) * e[4]
    x5 = (0.5 * e[5]) * e[5]
    return (x0 + (x2 + x4)) + (x1 + (x3 + x5))


@_jit
def _chan_step(J, e, wn, A, X, g, piv, dq):
    """dq <- (J'J + wn I)^-1 J'e exactly as Eigen's ``(J.T*We*J + Wn).inverse() * g`` (We = I)."""
    n = J.shape[1]
    # g = J' e and A = J'J + wn I (sequential over the 6 rows of J)
    for i in range(n):
        s = J[0, i] * e[0]
        for k in range(1, 6):
            s = s + J[k, i] * e[k]
        g[i] = s
    for j in range(n):
        for i in range(n):
            s = J[0, i] * J[0, j]
            for k in range(1, 6):
                s = s + J[k, i] * J[k, j]
            A[i, j] = s
    for i in range(n):
        A[i, i] = A[i, i] + wn
    # unblocked LU with partial pivoting (first largest |pivot|), A <- L\U
    for k in range(n):
        p = k
        best = abs(A[k, k])
        for i in range(k + 1, n):
            a = abs(A[i, k])
            if a > best:
                best = a
                p = i
        piv[k] = p
        if best != 0.0:
            if p != k:
                for c in range(n):
                    tmp = A[k, c]
                    A[k, c] = A[p, c]
                    A[p, c] = tmp
            d = A[k, k]
            for i in range(k + 1, n):
                A[i, k] = A[i, k] / d
        for c in range(k + 1, n):
            akc = A[k, c]
            for i in range(k + 1, n):
                A[i, c] = A[i, c] - A[i, k] * akc
    # X = P @ I
    for i in range(n):
        for c in range(n):
            X[i, c] = 0.0
        X[i, i] = 1.0
    for k in range(n):
        p = piv[k]
        if p != k:
            for c in range(n):
                tmp = X[k, c]
                X[k, c] = X[p, c]
                X[p, c] = tmp
    # X <- L^-1 X: panels of 4 solved column by column, the rows below updated by a GEBP product
    pw = 4
    for k1 in range(0, n, pw):
        w = min(n - k1, pw)
        for k in range(w):
            i = k1 + k
            for c in range(n):
                b = X[i, c]
                for r in range(i + 1, k1 + w):
                    X[r, c] = X[r, c] - b * A[r, i]
        for r in range(k1 + w, n):
            for c in range(n):
                s = A[r, k1] * X[k1, c]
                for kk in range(k1 + 1, k1 + w):
                    s = s + A[r, kk] * X[kk, c]
                X[r, c] = X[r, c] - s
    # X <- U^-1 X, from the bottom, multiplying by the reciprocal of each pivot
    for k1 in range(0, n, pw):
        w = min(n - k1, pw)
        for k in range(w):
            i = n - k1 - k - 1
            rs = w - k - 1
            s0 = i - rs
            a = 1.0 / A[i, i]
            for c in range(n):
                b = X[i, c] * a
                X[i, c] = b
                for r in range(s0, s0 + rs):
                    X[r, c] = X[r, c] - b * A[r, i]
        start = n - k1 - w
        for r in range(0, n - k1 - w):
            for c in range(n):
                s = A[r, start] * X[start, c]
                for kk in range(start + 1, start + w):
                    s = s + A[r, kk] * X[kk, c]
                X[r, c] = X[r, c] - s
    # dq = X @ g
    for i in range(n):
        s = X[i, 0] * g[0]
        for c in range(1, n):
            s = s + X[i, c] * g[c]
        dq[i] = s


@_jit
def _rand_q(qlim, q):
    """The C++ ``_rand_q``: Eigen's VectorXd::Random (C ``rand()``) scaled into the joint limits."""
    n = q.shape[0]
    for i in range(n):
        lo = qlim[0, i]
        r2 = (qlim[1, i] - qlim[0, i]) / 2.0
        if not (math.isfinite(lo) and math.isfinite(r2)):
            raise ValueError(
                "Joint limit(s) are not finite -- can't generate a "
                "random configuration within an infinite/undefined range."
            )
    for i in range(n):
        q[i] = -1.0 + (2.0 * float(_c_rand())) / _RAND_MAX
    for i in range(n):
        r2 = (qlim[1, i] - qlim[0, i]) / 2.0
        q[i] = (q[i] + 1.0) * r2
        q[i] = q[i] + qlim[0, i]


@_jit
def _cpp_round(x):
    """std::round: half away from zero."""
    t = math.trunc(x)
    if abs(x - t) >= 0.5:
        t += math.copysign(1.0, x)
    return t


@_jit
def _normalise_and_check(jtype, qlim, q):
    """Move out-of-limit revolute coordinates by whole turns (as the C++), then 1 if q is within limits."""
    j = 0
    for k in range(jtype.shape[0]):
        code = jtype[k]
        if code < 0:
            continue
        lower = qlim[0, j]
        upper = qlim[1, j]
        v = q[j]
        if (code & 7) < 3 and not (lower <= v and v <= upper):
            angle = v
            if not (angle >= -_PI and angle < _PI):
                angle = np.fmod(angle + _PI, _PI_X2)  # exact, as std::fmod
                if angle < 0.0:
                    angle += _PI_X2
                angle -= _PI
            if angle < lower:
                angle += _PI_X2 * math.ceil((lower - angle) / _PI_X2)
            elif angle > upper:
                angle -= _PI_X2 * math.ceil((angle - upper) / _PI_X2)
            if not (lower <= angle and angle <= upper):
                for b in range(2):
                    bound = lower if b == 0 else upper
                    turns = _cpp_round((v - bound) / _PI_X2)
                    if turns != 0.0 and bound + turns * _PI_X2 == v:
                        angle = bound
                        break
            q[j] = angle
        j += 1
    for i in range(q.shape[0]):
        if q[i] < qlim[0, i] or q[i] > qlim[1, i]:
            return 0
    return 1


@_jit
def ik_lm_chan(consts, jtype, qlim, T, q0, ilimit, tol_E, lam, out_q):
    """Replica of ``_c_IK_LM_c(fknm, T, q0, ilimit, 1, tol_E, True, None, lam, "chan")``.

    Returns ``(ok, residual, iterations)`` with the C++ meanings (see the
    module docstring); ``out_q`` (n,) receives the returned q.
    """
    n = out_q.shape[0]
    if n != _n_joints(jtype) or qlim.shape[1] != n:
        raise ValueError("ik_lm_chan: out_q or qlim do not fit the joint table")
    q = out_q
    if q0.shape[0] == n:
        for i in range(n):
            q[i] = q0[i]
    else:
        _rand_q(qlim, q)
    # one work buffer: Te (16) | e (6) | J (6n) | A (n^2) | X (n^2) | g (n) | dq (n)
    work = np.empty(22 + 8 * n + 2 * n * n)
    Te = work[0:16].reshape((4, 4))
    e = work[16:22]
    o = 22
    J = work[o : o + 6 * n].reshape((6, n))
    o += 6 * n
    A = work[o : o + n * n].reshape((n, n))
    o += n * n
    X = work[o : o + n * n].reshape((n, n))
    o += n * n
    g = work[o : o + n]
    dq = work[o + n : o + 2 * n]
    piv = np.empty(n, dtype=np.int64)
    E = 0.0
    solution = 0
    it = 0
    search = 1
    it_ = 1
    slimit = 1
    while search <= slimit:
        while it_ <= ilimit:
            fk_into(consts, jtype, q, Te)
            angle_axis_into(Te, T, e)
            E = _half_sq_err(e)
            if E < tol_E:
                solution = _normalise_and_check(jtype, qlim, q)
                break
            jacob0_into(consts, jtype, q, J)
            _chan_step(J, e, lam * E, A, X, g, piv, dq)
            for i in range(n):
                q[i] = q[i] + dq[i]
            it_ += 1
        if solution:
            it += it_
            break
        it += it_
        it_ = 0
        search += 1
        _rand_q(qlim, q)
    return solution == 1, E, it


@_jit
def arm_ik_into(consts, jtype, qlim, T, q0, tol_m, max_iterations, out_q):
    """``Arm.ik`` without the exception: ``(ok, residual)``, q in ``out_q``.

    One search from q0 with ``max_iterations``, then, if that fails, one from
    ``q0 + 1e-3`` with ``4 * max_iterations``; tolerance ``0.5 * tol_m**2`` on E.
    ``q0`` and ``out_q`` may be the same array.  On failure ``out_q`` holds the
    toolbox's random restart (see :func:`ik_lm_chan`), not a useful q.
    """
    # = Python's 0.5 * tol_m**2; the exponent is kept opaque (2.0 for finite tol_m) so that
    # LLVM calls pow instead of squaring
    tol_E = 0.5 * _c_pow(tol_m, 2.0 + 0.0 * tol_m)
    # the second seed, taken before out_q is written (q0 may be out_q)
    q1 = np.empty(q0.shape[0])
    for i in range(q0.shape[0]):
        q1[i] = q0[i] + 1e-3
    ok, res, _it = ik_lm_chan(consts, jtype, qlim, T, q0, max_iterations, tol_E, 1.0, out_q)
    if not ok:
        ok, res, _it = ik_lm_chan(consts, jtype, qlim, T, q1, 4 * max_iterations, tol_E, 1.0, out_q)
    return ok, res


# --------------------------------------------------------------------------- table (Python)
def _merge(mats) -> np.ndarray:
    out = np.eye(4)
    for M in mats:
        _mul_const_right(out, M)
    return out


def kin_table(arm, exact: bool = False):
    """``(consts, jtype, qlim)`` for the kernels, from ``arm._ets`` (the toolbox ETS with base and tool).

    ``exact=False`` (default): ``consts`` (n+1, 4, 4), each run of constant
    elements multiplied into one matrix, ``jtype`` (n,).  ``exact=True``: one
    slot per constant element (``jtype`` -1 where no joint follows it), so the
    kernels reproduce the toolbox's C++ bit for bit; shapes (K+1, 4, 4), (K,).
    ``qlim`` (2, n) is what the C++ uses: each joint's limits, [-pi, pi] (revolute)
    or [0, 1] (prismatic) where the toolbox has none; for the models
    and custom DH tables of :class:`~dualarm.robot.arm.Arm` this is ``arm.qlim``.

    Raises NotImplementedError for what the kernels do not handle: symbolic
    elements, joints with an ET offset (the toolbox does not use its C++ for
    them either), joints out of index order, kinds other than Rx..tz / SE3,
    constants that are not finite homogeneous transforms.
    """
    ets = arm._ets
    name = getattr(arm, "name", "arm")
    runs: list[list[np.ndarray]] = [[]]  # constant elements before each joint, and after the last
    codes: list[int] = []
    qlim_cols: list[tuple[float, float]] = []
    for idx, et in enumerate(ets):
        if getattr(et, "_isstaticsym", False):
            raise NotImplementedError(f"{name}: element {idx} ({et}) is symbolic; the compiled kinematics are numeric only")
        if et.isjoint:
            kind = et.kind
            if kind not in JOINT_CODES:
                raise NotImplementedError(
                    f"{name}: joint element {idx} has kind {kind!r}; only {sorted(JOINT_CODES)} are supported"
                )
            if getattr(et, "_offset", 0) != 0:
                raise NotImplementedError(
                    f"{name}: joint element {idx} has an ET offset, which the toolbox's C++ path does not support"
                )
            if et.jindex != len(codes):
                raise NotImplementedError(
                    f"{name}: joint element {idx} has jindex {et.jindex}, expected {len(codes)} (joints must be in index order)"
                )
            codes.append(JOINT_CODES[kind] + (FLIP if et.isflip else 0))
            if et.qlim is None:
                lim = (-np.pi, np.pi) if kind[0] == "R" else (0.0, 1.0)
            else:
                lim = tuple(float(v) for v in np.asarray(et.qlim, dtype=float).ravel()[:2])
            qlim_cols.append(lim)
            runs.append([])
        else:
            M = np.array(et.A(), dtype=float, order="C")
            if M.shape != (4, 4) or not np.all(np.isfinite(M)) or not np.array_equal(M[3], [0.0, 0.0, 0.0, 1.0]):
                raise NotImplementedError(f"{name}: constant element {idx} ({et}) is not a finite 4x4 homogeneous transform")
            runs[-1].append(M)
    n = len(codes)
    if n == 0:
        raise NotImplementedError(f"{name}: the ETS has no joints")
    if exact:
        consts_l: list[np.ndarray] = []
        jtype_l: list[int] = []
        for k, run in enumerate(runs):
            mats = run if run else [np.eye(4)]
            for i, M in enumerate(mats):
                consts_l.append(M)
                last = i == len(mats) - 1
                if k < n and last:
                    jtype_l.append(codes[k])
                else:
                    jtype_l.append(NO_JOINT)
        jtype_l.pop()  # the very last constant closes the chain
        consts = np.ascontiguousarray(np.array(consts_l, dtype=float))
        jtype = np.array(jtype_l, dtype=np.int64)
    else:
        consts = np.ascontiguousarray(np.array([_merge(run) for run in runs], dtype=float))
        jtype = np.array(codes, dtype=np.int64)
    qlim = np.ascontiguousarray(np.array(qlim_cols, dtype=float).T)
    return consts, jtype, qlim
