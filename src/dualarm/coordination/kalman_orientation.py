"""The orientation deviation's Kalman bank (``sensor.kalman_orientation``): where it sits, its forecast now and over the horizon.

The same bank as the position's (:mod:`dualarm.coordination.kalman`), run on
the rotation vector of the orientation deviation (plan^-1 measured, applied on
the left of the planned orientation; small angles, so its three components
vibrate and drift as a position does).  Its block follows the position bank's
in the estimator's state, and its settings follow the position's: the
kernels of :mod:`dualarm.coordination.kalman` run on the two views unchanged.
"""

from __future__ import annotations

from numba import njit

from dualarm._jitcache import drop_stale
from dualarm.coordination import kalman as kb
from dualarm.coordination.frames import exp_so3_into, log_left_rows_into

#: the orientation deviation (3x3, row-major) in the estimator's state (estimator.DEV_R)
DEV_R = 23


@njit(cache=True, nogil=True)
def _rot_offsets(st, cfg):  # pragma: no cover - compiled
    """Where the orientation's bank starts in the state and in the settings (both after the position's); 0, 0 without it."""
    if st[kb.KB] == 0.0:
        return 0, 0
    nc = kb.C0 + kb.C_OMEGA + int(cfg[kb.C0 + kb.C_M])
    if cfg.shape[0] <= nc:
        return 0, 0
    return int(st[kb.KB + kb.K_TB]) + 3 * int(cfg[kb.C0 + kb.C_L]), nc


@njit(cache=True, nogil=True)
def _rot_now(st, sr, R_tmp):  # pragma: no cover - compiled
    """The orientation deviation now (DEV_R) from the orientation bank's trajectory (rotation vector, rad); R_tmp: scratch."""
    kb.traj_at(sr, 0.0, R_tmp[0], 0)
    exp_so3_into(R_tmp[0, 0], R_tmp[0, 1], R_tmp[0, 2], R_tmp)
    for i in range(3):
        for j in range(3):
            st[DEV_R + 3 * i + j] = R_tmp[i, j]


@njit(cache=True, nogil=True)
def orientation_rows_into(st, cfg, Tw, Q, off_plan, k0, T, out, pose, R_a, R_b):  # pragma: no cover - compiled
    """The reference over the horizon from the orientation's bank; False (nothing written) without that bank.

    Each row i of ``out`` (P, 3 or 6) is sample k0 + i, the deviation forecast (i + 1) periods ahead: in task axes
    D_i = Rw^T exp(w) Rw = exp(Rw^T w) (Rw = Tw[:3, :3], the task frame's rotation).  The position (columns 0..2,
    formed with the deviation now, DEV_R) gets the end-torch lever ``off_plan[k0 + i]`` (world, m) turned by D_i instead:
    + (D_i - D_0) Rw^T off; with ``pose`` columns 3..5 become log(D_i Q[k0 + i]).  R_a, R_b: 3x3 scratch.
    """
    so = _rot_offsets(st, cfg)[0]
    if so == 0:
        return False
    sr = st[so:]
    v = R_a[0]
    kb.traj_at(sr, 0.0, v, 0)
    exp_so3_into(Tw[0, 0] * v[0] + Tw[1, 0] * v[1] + Tw[2, 0] * v[2], Tw[0, 1] * v[0] + Tw[1, 1] * v[1] + Tw[2, 1] * v[2],
                 Tw[0, 2] * v[0] + Tw[1, 2] * v[1] + Tw[2, 2] * v[2], R_b)
    for i in range(out.shape[0]):
        kb.traj_at(sr, (i + 1) * T, v, 0)
        exp_so3_into(Tw[0, 0] * v[0] + Tw[1, 0] * v[1] + Tw[2, 0] * v[2], Tw[0, 1] * v[0] + Tw[1, 1] * v[1] + Tw[2, 1] * v[2],
                     Tw[0, 2] * v[0] + Tw[1, 2] * v[1] + Tw[2, 2] * v[2], R_a)
        o = off_plan[k0 + i]
        ox, oy, oz = Tw[0, 0] * o[0] + Tw[1, 0] * o[1] + Tw[2, 0] * o[2], Tw[0, 1] * o[0] + Tw[1, 1] * o[1] + Tw[2, 1] * o[2], \
            Tw[0, 2] * o[0] + Tw[1, 2] * o[1] + Tw[2, 2] * o[2]
        for c in range(3):
            out[i, c] += (R_a[c, 0] - R_b[c, 0]) * ox + (R_a[c, 1] - R_b[c, 1]) * oy + (R_a[c, 2] - R_b[c, 2]) * oz
        if pose:
            log_left_rows_into(R_a, Q, k0 + i, out[i : i + 1], 3)
    return True


__all__ = ["orientation_rows_into"]

# the kernels above call kalman's and frames' kernels: a change there must recompile them
drop_stale(orientation_rows_into, __file__, ["coordination/frames.py", "coordination/kalman.py", "coordination/kalman_model.py"])
