"""Is a joint command safe to send?  Compiled checks of the slave's next joint target (the safety supervisor's).

:func:`command_check` looks at the joint target ``q_new`` the IK found for
the next sample, from the joints' state (``q`` rad, ``qd`` rad/s), and says
whether it must not be sent:

``CHECK_SPEED``
    the target is farther from a joint than that joint covers at its speed
    limit in ``lead_s``: a jump the drive cannot follow (a flipped IK
    branch, a reference that leapt);
``CHECK_LIMIT``
    the target, or the point where a joint would come to rest if the
    protective stop braked now (:func:`dualarm.coordination.supervisor.brake_step`:
    every joint together, the slowest at its acceleration limit), lies
    within ``margin`` (rad) of a joint limit: past that, braking could no
    longer stop it inside the limit at its acceleration limit;
``CHECK_SINGULAR``
    the Yoshikawa manipulability sqrt(det(J J^T)) (:func:`manipulability6`)
    at the target, or at the target carried ``look_s`` ahead at the joints'
    present speed, is below ``min_w``: a singularity ahead.

The first failed check is returned with the joint (or -1) and the value that
failed it.  :func:`manipulability6` is also the cell's reach check's
(:func:`dualarm.sim._fast_loop.ik_path_kernel`).
"""

from __future__ import annotations

import math

from numba import njit

from dualarm._jitcache import drop_stale
from dualarm.robot._kin_fk import jacob0_into

#: what :func:`command_check` found
CHECK_OK, CHECK_SINGULAR, CHECK_LIMIT, CHECK_SPEED = 0, 1, 2, 3


@njit(cache=True, nogil=True)
def _det6(A):  # pragma: no cover - compiled
    """Determinant of a 6x6 matrix by Gaussian elimination with partial pivoting (A is overwritten)."""
    n = A.shape[0]
    det = 1.0
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if A[p, c] == 0.0:
            return 0.0
        if p != c:
            for j in range(n):
                A[c, j], A[p, j] = A[p, j], A[c, j]
            det = -det
        det *= A[c, c]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            for j in range(c, n):
                A[r, j] -= f * A[c, j]
    return det


@njit(cache=True, nogil=True)
def manipulability6(consts, jtype, q, J, JJ):  # pragma: no cover - compiled
    """Yoshikawa manipulability sqrt(det(J J^T)) of the 6 x n geometric Jacobian at q (``J`` (6, n), ``JJ`` (6, 6) scratch)."""
    n = q.shape[0]
    jacob0_into(consts, jtype, q, J)
    for i in range(6):
        for j in range(6):
            s = 0.0
            for m in range(n):
                s += J[i, m] * J[j, m]
            JJ[i, j] = s
    return math.sqrt(max(_det6(JJ), 0.0))


@njit(cache=True, nogil=True)
def command_check(consts, jtype, qlim, q, qd, q_new, amax, vmax, min_w, look_s, margin, lead_s, J, JJ, q_tmp):  # pragma: no cover - compiled
    """(code, joint, value) of the first failed check of the joint target ``q_new`` (see the module docstring), or (CHECK_OK, -1, 0.0).

    ``qlim`` (2, n) rad, ``amax`` rad/s^2, ``vmax`` rad/s per joint;
    ``min_w`` <= 0 skips the singularity check; ``J`` (6, n), ``JJ`` (6, 6),
    ``q_tmp`` (n,) scratch.
    """
    n = q.shape[0]
    for i in range(n):
        need = abs(q_new[i] - q[i]) / vmax[i]
        if need > lead_s:
            return CHECK_SPEED, i, need
    t = 0.0  # the protective stop's time to rest from now
    for i in range(n):
        t = max(t, abs(qd[i]) / amax[i])
    for i in range(n):
        lo, hi = qlim[0, i] + margin, qlim[1, i] - margin
        if q_new[i] < lo or q_new[i] > hi:
            return CHECK_LIMIT, i, q_new[i]
        rest = q[i] + 0.5 * qd[i] * t
        if rest < lo or rest > hi:
            return CHECK_LIMIT, i, rest
    if min_w > 0.0:
        w = manipulability6(consts, jtype, q_new, J, JJ)
        if w < min_w:
            return CHECK_SINGULAR, -1, w
        if look_s > 0.0:
            for i in range(n):
                q_tmp[i] = q_new[i] + qd[i] * look_s
            w = manipulability6(consts, jtype, q_tmp, J, JJ)
            if w < min_w:
                return CHECK_SINGULAR, -1, w
    return CHECK_OK, -1, 0.0


__all__ = ["CHECK_LIMIT", "CHECK_OK", "CHECK_SINGULAR", "CHECK_SPEED", "command_check", "manipulability6"]

# the kernels above call the kinematics kernels: a change there must recompile them
drop_stale(command_check, __file__, ["robot/_kin_fk.py"])
