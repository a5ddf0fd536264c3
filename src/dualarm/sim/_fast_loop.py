"""IK along a planned pose path, compiled (the cell's master plan and reach checks).

What remains here of the former compiled loop: the closed loop itself is
:mod:`dualarm.sim.loop`, written once.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dualarm._jitcache import drop_stale
from dualarm.robot._command_check import _det6, manipulability6  # noqa: F401 - _det6 re-exported (it lived here)
from dualarm.robot._kin_kernels import arm_ik_into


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
            w = manipulability6(consts, jtype, q, J, JJ)
            if w < min_manipulability:
                return 2, k, w
        out[k] = q
    return 0, poses.shape[0], 0.0


# the kernel above calls the kinematics kernels: a change there must recompile it
drop_stale(ik_path_kernel, __file__, ["robot/_kin_kernels.py", "robot/_kin_fk.py", "robot/_kin_ik.py", "robot/_command_check.py"])
