"""The Levenberg-Marquardt IK (Chan's damping), compiled: a replica of the toolbox's ``_c_IK_LM_c``.

:func:`angle_axis_into` (the pose error), the Chan step, the C++'s random
restart and normalisation of the solution, :func:`ik_lm_chan` (one call of
the C++) and :func:`arm_ik_into` (``Arm.ik``).  The floating-point order and
the IK semantics copied from the C++ are described in
:mod:`dualarm.robot._kin_kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

from dualarm._jitcache import drop_stale
from dualarm.robot._kin_fk import _n_joints, fk_into, jacob0_into

__all__ = ["angle_axis_into", "ik_lm_chan", "arm_ik_into", "arm_ik_from_into", "arm_ik_warm_ws", "arm_ik_ws", "ik_work_size"]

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
# the allocating kernels that the closed loop's body (compiled without reference counting) calls: numba gives a
# kernel compiled from such a caller the caller's setting unless the kernel sets its own
_jit_nrt = njit(cache=True, nogil=True, _nrt=True)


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
    # A is symmetric to the bit (the same products, J[k, i] J[k, j] = J[k, j] J[k, i], summed in the same
    # order): each pair (i, j), i <= j, computed once and mirrored
    for j in range(n):
        for i in range(j + 1):
            s = J[0, i] * J[0, j]
            for k in range(1, 6):
                s = s + J[k, i] * J[k, j]
            A[i, j] = s
            A[j, i] = s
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
    return _ik_lm_chan(consts, jtype, qlim, T, q0, ilimit, tol_E, lam, out_q, T, False)


@_jit_nrt
def _ik_lm_chan(consts, jtype, qlim, T, q0, ilimit, tol_E, lam, out_q, T0, have_T0):
    """:func:`ik_lm_chan`; with ``have_T0``, ``T0`` (4, 4) is the tool pose at q0 (``fk_into`` of q0, to the bit),
    used instead of computing the first iteration's forward kinematics again."""
    n = out_q.shape[0]
    return _ik_lm_chan_ws(consts, jtype, qlim, T, q0, ilimit, tol_E, lam, out_q, T0, have_T0, np.empty(ik_work_size(n)),
                          np.empty(n, dtype=np.int64))


@_jit
def ik_work_size(n):
    """Floats of the IK's work buffer for n joints: Te (16) | e (6) | J (6n) | A (n^2) | X (n^2) | g (n) | dq (n) | the second seed (n)."""
    return 22 + 9 * n + 2 * n * n


@_jit
def _ik_lm_chan_ws(consts, jtype, qlim, T, q0, ilimit, tol_E, lam, out_q, T0, have_T0, work, piv):
    """:func:`_ik_lm_chan` on the caller's scratch (allocates nothing): ``work`` (>= :func:`ik_work_size` (n),) floats,
    ``piv`` (n,) int64; the same operations, the same answer to the bit."""
    n = out_q.shape[0]
    if n != _n_joints(jtype) or qlim.shape[1] != n:
        raise ValueError("ik_lm_chan: out_q or qlim do not fit the joint table")
    q = out_q
    if q0.shape[0] == n:
        for i in range(n):
            q[i] = q0[i]
    else:
        _rand_q(qlim, q)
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
    E = 0.0
    solution = 0
    it = 0
    search = 1
    it_ = 1
    slimit = 1
    while search <= slimit:
        while it_ <= ilimit:
            if have_T0 and search == 1 and it_ == 1 and q0.shape[0] == n:
                for r in range(4):
                    for c in range(4):
                        Te[r, c] = T0[r, c]
            else:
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
    return arm_ik_from_into(consts, jtype, qlim, T, q0, T, False, tol_m, max_iterations, out_q)


@_jit_nrt
def arm_ik_from_into(consts, jtype, qlim, T, q0, T0, have_T0, tol_m, max_iterations, out_q):
    """:func:`arm_ik_into` given, with ``have_T0``, the tool pose at q0 (``T0`` = ``fk_into`` of q0, 4x4):
    the same answer to the bit, one forward kinematics fewer (the closed loop has it from the measurement)."""
    n = q0.shape[0]
    return arm_ik_ws(consts, jtype, qlim, T, q0, T0, have_T0, tol_m, max_iterations, out_q, np.empty(ik_work_size(n)),
                     np.empty(n, dtype=np.int64))


@_jit
def arm_ik_ws(consts, jtype, qlim, T, q0, T0, have_T0, tol_m, max_iterations, out_q, work, piv):
    """:func:`arm_ik_from_into` on the caller's scratch (allocates nothing; the closed loop's): ``work``
    (:func:`ik_work_size` (n),) floats, ``piv`` (n,) int64.  The same answer to the bit."""
    # = Python's 0.5 * tol_m**2; the exponent is kept opaque (2.0 for finite tol_m) so that
    # LLVM calls pow instead of squaring
    tol_E = 0.5 * _c_pow(tol_m, 2.0 + 0.0 * tol_m)
    # the second seed, taken before out_q is written (q0 may be out_q); the work buffer's last n floats
    n = q0.shape[0]
    q1 = work[ik_work_size(n) - n : ik_work_size(n)]
    for i in range(n):
        q1[i] = q0[i] + 1e-3
    ok, res, _it = _ik_lm_chan_ws(consts, jtype, qlim, T, q0, max_iterations, tol_E, 1.0, out_q, T0, have_T0, work, piv)
    if not ok:
        ok, res, _it = _ik_lm_chan_ws(consts, jtype, qlim, T, q1, 4 * max_iterations, tol_E, 1.0, out_q, T, False, work, piv)
    return ok, res


#: iterations of the warm search at most: a seed ~1e-6 rad from the answer converges in 1-2; one that has not in
#: this many will not soon, and the search from ``q0`` follows, so the worst case stays near the cold IK's
WARM_ITERATIONS = 8


@_jit
def arm_ik_warm_ws(consts, jtype, qlim, T, seed, have_seed, q0, T0, have_T0, tol_m, max_iterations, out_q, work, piv):
    """The IK from a warm ``seed`` (n,) first: one search of at most :data:`WARM_ITERATIONS` (and ``max_iterations``)
    iterations (:func:`ik_lm_chan`'s, the toolbox's acceptance: converged to ``tol_m`` and within the limits); without
    ``have_seed``, or if that search fails, :func:`arm_ik_ws` from ``q0`` (``T0``, ``have_T0`` as there).  Returns
    ``(ok, residual, warm)``, ``warm`` True when the seed's search gave the answer.  A seed near the answer (the closed loop's extrapolation of its last
    two solutions, ~1e-6 rad away) converges in 2 evaluations where the slave's joints take 3-4; the answer is another
    point within ``tol_m`` of T than :func:`arm_ik_ws`'s.  With a seed, ``q0`` must not be ``out_q`` (a failed search
    overwrites it)."""
    if have_seed:
        tol_E = 0.5 * _c_pow(tol_m, 2.0 + 0.0 * tol_m)
        ok, res, _it = _ik_lm_chan_ws(consts, jtype, qlim, T, seed, min(max_iterations, WARM_ITERATIONS), tol_E, 1.0, out_q, T, False, work, piv)
        if ok:
            return True, res, True
    ok, res = arm_ik_ws(consts, jtype, qlim, T, q0, T0, have_T0, tol_m, max_iterations, out_q, work, piv)
    return ok, res, False


# the kernels above call the FK and Jacobian kernels of another file: a change there must recompile them
drop_stale(ik_lm_chan, __file__, ["robot/_kin_fk.py"])
