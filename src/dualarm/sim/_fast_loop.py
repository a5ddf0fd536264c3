"""IK along a planned pose path, compiled (the cell's master plan and reach checks).

What remains here of the former compiled loop: the closed loop itself is
:mod:`dualarm.sim.loop`, written once.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dualarm._jitcache import drop_stale
from dualarm.robot._kin_kernels import arm_ik_into, jacob0_into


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
def ik_path_kernel(consts, jtype, qlim, poses, q0, check_upto, min_manipulability, out):  # pragma: no cover - compiled
    """IK along a pose path, each sample seeded from the last (``Arm.ik``), with a manipulability floor.

    Returns (status, sample, value): status 0 ok, 1 unreachable at sample,
    2 manipulability ``value`` below the floor at sample (checked up to
    ``check_upto``).
    """
    n = q0.shape[0]
    q = q0.copy()
    qn = np.empty(n)
    J = np.empty((6, n))
    JJ = np.empty((6, 6))
    for k in range(poses.shape[0]):
        ok, _res = arm_ik_into(consts, jtype, qlim, poses[k], q, 1e-9, 60, qn)
        if not ok:
            return 1, k, 0.0
        q[:] = qn
        if k <= check_upto:
            jacob0_into(consts, jtype, q, J)
            for i in range(6):
                for j in range(6):
                    s = 0.0
                    for m in range(n):
                        s += J[i, m] * J[j, m]
                    JJ[i, j] = s
            w = math.sqrt(max(_det6(JJ), 0.0))
            if w < min_manipulability:
                return 2, k, w
        out[k] = q
    return 0, poses.shape[0], 0.0


# the kernel above calls the kinematics kernels: a change there must recompile it
drop_stale(ik_path_kernel, __file__, ["robot/_kin_kernels.py", "robot/_kin_fk.py", "robot/_kin_ik.py"])
