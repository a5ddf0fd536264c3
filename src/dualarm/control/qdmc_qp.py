"""QDMC's quadratic programs, built once from the controller's model, weights and limits.

:func:`build_qp` forms the whole-horizon QP of the daqp path (Hessian,
constraint rows of the command box and the soft output limits, simple
bounds, the bounds' constant parts); :func:`components` splits the inputs and
outputs into independent blocks, and :func:`blocks` forms one QP per block
for the compiled dual solver (:class:`dualarm.control._qp.BlockQP`), with the
same rows; :func:`assemble` adds the move matrix's rows.  Each takes the
:class:`~dualarm.control.qdmc.QDMC` being built (its methods ``_build_qp``,
``_components``, ``_blocks`` and ``_assemble`` call these).  See
:mod:`dualarm.control.qdmc` for the problem.
"""

from __future__ import annotations

import numpy as np

from dualarm.control import _qp

_INF = 1e30


def build_qp(ctrl) -> None:
    """The whole-horizon QP of the daqp path on ``ctrl``: Hessian, constraint rows, simple bounds, the bounds' constant parts."""
    M, P, nu, ny = ctrl.M, ctrl.P, ctrl.nu, ctrl.ny
    nx = M * nu
    ctrl._has_ylim = ctrl.y_min is not None or ctrl.y_max is not None
    ns = ny if ctrl._has_ylim else 0
    ctrl._n = nx + ns
    Hd = ctrl.A.T @ (ctrl.Q_diag[:, None] * ctrl.A) + np.diag(ctrl.R_diag)
    H = np.zeros((ctrl._n, ctrl._n))
    H[:nx, :nx] = Hd
    if ns:
        H[nx:, nx:] = np.eye(ns) * ctrl.slack_weight
    ctrl._H = np.ascontiguousarray(H)
    ctrl._AtQ = ctrl.A.T * ctrl.Q_diag[None, :]
    rows = []
    # command box rows: cumulative sums of the moves, per input
    ctrl._has_box = ctrl.u_min is not None or ctrl.u_max is not None
    if ctrl._has_box:
        L = np.kron(np.tril(np.ones((M, M))), np.eye(nu))
        rows.append(np.hstack([L, np.zeros((nx, ns))]))
    if ns:
        S = np.kron(np.ones((P, 1)), np.eye(ny))
        rows.append(np.hstack([ctrl.A, -S]))  # y <= y_max + s
        rows.append(np.hstack([ctrl.A, S]))  # y >= y_min - s
    ctrl._C_fixed = np.vstack(rows) if rows else np.zeros((0, ctrl._n))
    ctrl._C = ctrl._assemble()
    # simple bounds on [dU; s]
    lb = np.full(ctrl._n, -_INF)
    ub = np.full(ctrl._n, _INF)
    if ctrl.du_max is not None:
        ub[:nx] = np.tile(ctrl.du_max, M)
        lb[:nx] = -ub[:nx]
    if ns:
        lb[nx:] = 0.0
    ctrl._lb_simple, ctrl._ub_simple = lb, ub
    # the parts of the bounds that never change
    ctrl._inf_y = np.full(P * ny, _INF)
    ctrl._g_tiled = None if ctrl._G is None else np.tile(ctrl._g, ctrl.move_matrix_moves)
    ctrl._umin_off = np.full(nu, -_INF) if ctrl.u_min is None else None
    ctrl._umax_off = np.full(nu, _INF) if ctrl.u_max is None else None
    ctrl._active = ctrl.du_max is not None or ctrl._has_box or ctrl._has_ylim or ctrl._G is not None
    ctrl._sense = np.zeros(ctrl._n + ctrl._C.shape[0], dtype=np.int32)


def components(ctrl) -> list[tuple[list[int], list[int]]]:
    """Independent blocks (outputs, inputs): connected components of the model's input-output coupling.

    Weights are diagonal and the limits act per input or per output, so
    without a move matrix the QP splits into one QP per component.  A
    component without inputs has nothing to decide and is left out.
    """
    ny, nu = ctrl.ny, ctrl.nu
    coupled = np.any(ctrl.a != 0.0, axis=0)  # (ny, nu)
    parent = list(range(ny + nu))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for o, j in zip(*np.nonzero(coupled)):
        parent[find(int(o))] = find(ny + int(j))
    if ctrl._G is not None:  # the move matrix couples every input (it changes, so its zeros do not count)
        for j in range(1, nu):
            parent[find(ny + j)] = find(ny)
    groups: dict[int, tuple[list[int], list[int]]] = {}
    for i in range(ny + nu):
        g = groups.setdefault(find(i), ([], []))
        (g[0] if i < ny else g[1]).append(i if i < ny else i - ny)
    return [g for g in sorted(groups.values(), key=lambda g: g[1][:1]) if g[1]]


def blocks(ctrl) -> list[dict]:
    """One QP per independent block (see :class:`dualarm.control._qp.BlockQP`), the same rows as :func:`build_qp`."""
    M, P, nu, ny = ctrl.M, ctrl.P, ctrl.nu, ctrl.ny
    out = []
    for outs, ins in ctrl._components():
        ni = len(ins)
        cols = np.array([i * nu + j for i in range(M) for j in ins], dtype=np.int64)
        rows = np.array([i * ny + o for i in range(P) for o in outs], dtype=np.int64)
        Ab = ctrl.A[np.ix_(rows, cols)]
        qb = ctrl.Q_diag[rows]
        ndu = cols.size
        ns = len(outs) if ctrl._has_ylim else 0
        n = ndu + ns
        Hd = Ab.T @ (qb[:, None] * Ab) + np.diag(ctrl.R_diag[cols])
        H = np.zeros((n, n))
        H[:ndu, :ndu] = Hd
        if ns:
            H[ndu:, ndu:] = np.eye(ns) * ctrl.slack_weight
        K = np.zeros((n, rows.size))
        K[:ndu] = np.linalg.solve(Hd, Ab.T * qb[None, :])
        C, lo0, hi0, rk, ri = [], [], [], [], []

        def row(c, lo, hi, kind=_qp.ROW_CONST, idx=0):
            C.append(c)
            lo0.append(lo)
            hi0.append(hi)
            rk.append(kind)
            ri.append(idx)

        eye = np.eye(n)
        if ctrl.du_max is not None:
            for v in range(ndu):
                d = ctrl.du_max[ins[v % ni]]
                row(eye[v], -d, d)
        for s in range(ns):
            row(eye[ndu + s], 0.0, _INF)
        if ctrl._has_box:
            for i in range(M):
                for jj, j in enumerate(ins):
                    c = np.zeros(n)
                    c[jj : (i + 1) * ni : ni] = 1.0  # u(k+i) - u(k-1) = du(k) + ... + du(k+i)
                    lo = -_INF if ctrl.u_min is None else ctrl.u_min[j]
                    hi = _INF if ctrl.u_max is None else ctrl.u_max[j]
                    row(c, lo, hi, _qp.ROW_U, j)
        if ns:
            for lim, sgn in ((ctrl.y_max, -1.0), (ctrl.y_min, 1.0)):
                if lim is None:
                    continue
                for q, r in enumerate(rows):
                    c = np.zeros(n)
                    c[:ndu] = Ab[q]
                    c[ndu + q % ns] = sgn  # y <= y_max + s  /  y >= y_min - s
                    o = outs[q % ns]
                    lo, hi = (-_INF, lim[o]) if sgn < 0 else (lim[o], _INF)
                    row(c, lo, hi, _qp.ROW_FREE, int(r))
        out.append({
            "ncm": ctrl.move_matrix_moves if ctrl._G is not None else 0,
            "H": H, "C": np.array(C).reshape(-1, n), "K": K, "eidx": rows,
            "xidx": np.r_[cols, np.full(ns, -1, dtype=np.int64)],
            "lo0": np.array(lo0, dtype=float), "hi0": np.array(hi0, dtype=float),
            "rkind": np.array(rk, dtype=np.int64), "ridx": np.array(ri, dtype=np.int64),
        })
    return out


def assemble(ctrl) -> np.ndarray:
    if ctrl._G is None:
        return np.ascontiguousarray(ctrl._C_fixed)
    nx = ctrl.M * ctrl.nu
    mm = ctrl.move_matrix_moves
    GG = np.zeros((mm * ctrl._G.shape[0], ctrl._n))
    GG[:, : mm * ctrl.nu] = np.kron(np.eye(mm), ctrl._G)
    return np.ascontiguousarray(np.vstack([ctrl._C_fixed, GG]))


__all__ = ["assemble", "blocks", "build_qp", "components"]
