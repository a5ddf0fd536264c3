"""QDMC inside the fused loop: the joint-speed move matrix from the slave's Jacobian, the compiled QP sample, its records.

The move matrix of the joint-speed limit is ``G = J(q)^-1 B`` (joint moves
per task-frame move, rad per m and per rad): J the slave's geometric
Jacobian in the world frame (:func:`dualarm.robot._kin_kernels.jacob0_into`)
at the current joints and B the task frame's rotation on the position (and
rotation) rows.  :func:`joint_move_matrix_into` is the one implementation:
the stepwise loop (``closed_loop.joint_move_matrix``) and the fused loop
both call it, so the two engines give the QP the same G to the bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dualarm._jitcache import drop_stale
from dualarm.control._qp import _H_DUALL, _H_FREE, _H_GM, _H_GNEW, _H_ITER, _H_N, _H_NU, _H_PRED, _H_U, qdmc_kernel
from dualarm.robot._kin_kernels import jacob0_into


@njit(cache=True, nogil=True)
def joint_move_matrix_into(consts, jtype, q, T_w_task, J, out):  # pragma: no cover - compiled
    """out (6, ny) <- J(q)^-1 B: Gaussian elimination with partial pivoting on J (6, 6) (overwritten).

    B (6, ny): the task frame's rotation R (T_w_task[:3, :3]) on rows 0-2 /
    columns 0-2 and, for ny = 6, on rows 3-5 / columns 3-5.  Returns False
    for a singular J (a pivot below 1e-300).
    """
    ny = out.shape[1]
    jacob0_into(consts, jtype, q, J)
    for r in range(6):
        for c in range(ny):
            out[r, c] = 0.0
    for r in range(3):
        for c in range(3):
            out[r, c] = T_w_task[r, c]
            if ny == 6:
                out[3 + r, 3 + c] = T_w_task[r, c]
    for col in range(6):
        p = col
        best = abs(J[col, col])
        for r in range(col + 1, 6):
            if abs(J[r, col]) > best:
                best = abs(J[r, col])
                p = r
        if best < 1e-300:
            return False
        if p != col:
            for c in range(6):
                t = J[col, c]
                J[col, c] = J[p, c]
                J[p, c] = t
            for c in range(ny):
                t = out[col, c]
                out[col, c] = out[p, c]
                out[p, c] = t
        piv = J[col, col]
        for r in range(col + 1, 6):
            f = J[r, col] / piv
            if f != 0.0:
                for c in range(col, 6):
                    J[r, c] -= f * J[col, c]
                for c in range(ny):
                    out[r, c] -= f * out[col, c]
    for col in range(5, -1, -1):
        piv = J[col, col]
        for c in range(ny):
            s = out[col, c]
            for k in range(col + 1, 6):
                s -= J[col, k] * out[k, c]
            out[col, c] = s / piv
    return True


@njit(cache=True, nogil=True)
def qdmc_fused_step(s_consts, s_jtype, q_s, T_w_task, ref, y, qF, qI, J, has_G):  # pragma: no cover - compiled
    """One QDMC sample on its pack (qF, qI): with ``has_G``, G = J(q_s)^-1 B first; returns the kernel's exit code."""
    if has_G:
        nu = qI[_H_NU]
        G = qF[qI[_H_GM] : qI[_H_GM] + 6 * nu].reshape((6, nu))
        joint_move_matrix_into(s_consts, s_jtype, q_s, T_w_task, J, G)
        qI[_H_GNEW] = 1
    return qdmc_kernel(qF, qI, ref, y)


@njit(cache=True, nogil=True)
def qdmc_record(k, qF, qI, u, predicted, iters, snap_free, snap_dU, snap_every):  # pragma: no cover - compiled
    """After a step: u(k) into u, y(k+1|k) into predicted[k+1], the iterations into iters[k], every snap_every samples free and dU."""
    N = qI[_H_N]
    ny = predicted.shape[1]
    F0 = qI[_H_U]
    for c in range(u.shape[0]):
        u[c] = qF[F0 + c]
    P0 = qI[_H_PRED]
    for o in range(ny):
        predicted[k + 1, o] = qF[P0 + o * N]
    iters[k] = qI[_H_ITER]
    if k % snap_every == 0:
        i = k // snap_every
        f0 = qI[_H_FREE]
        for r in range(snap_free.shape[1]):
            snap_free[i, r] = qF[f0 + r]
        d0 = qI[_H_DUALL]
        for r in range(snap_dU.shape[1]):
            snap_dU[i, r] = qF[d0 + r]


def pack_scratch() -> np.ndarray:
    """The Jacobian scratch of :func:`qdmc_fused_step`."""
    return np.zeros((6, 6))


__all__ = ["joint_move_matrix_into", "pack_scratch", "qdmc_fused_step", "qdmc_record"]

drop_stale(qdmc_fused_step, __file__, ["control/_qp.py", "control/_qp_solver.py", "control/_qp_factor.py", "control/_qp_dynamic.py", "robot/_kin_kernels.py", "robot/_kin_fk.py", "robot/_kin_ik.py"])
