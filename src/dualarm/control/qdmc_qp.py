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
from dualarm.control.dmc import dmc_gain
from dualarm.errors import ConfigError

_INF = 1e30


def set_blocks(ctrl, move_blocks) -> None:
    """Move blocking on ``ctrl``: the horizon's M moves in blocks of equal moves (``move_blocks``: lengths, sum M; None: none).

    The QP is the full one restricted to ``dU = T z``: one move variable per
    block and input (z), each repeated over its block.  The move weight of
    a block is its length times R (the cost of its moves), the move limit
    and the joint-speed rows hold once per block (its moves are equal), the
    command box at every block's last move (the command is monotone within
    a block), the output rows are ``A T``.  So every limit holds on every
    move of the horizon as without blocking; only fewer move sequences are
    open to the optimisation.  Sets ``_T`` ((M*nu, nb*nu) or None),
    ``_nv`` (variables per input), ``_Av`` (A T), ``_Rv`` (the variables'
    move weights), ``_block_len``, ``_block_start`` and ``_move_block``, and
    with blocking the unconstrained gains K and _K1 of the blocked problem.
    """
    M, nu = ctrl.M, ctrl.nu
    if move_blocks is None:
        ctrl._T = None
        ctrl._nv = M
        ctrl._Av = ctrl.A
        ctrl._Rv = ctrl.R_diag
        ctrl._block_len = np.ones(M, dtype=np.int64)
        ctrl._block_start = np.arange(M, dtype=np.int64)
        ctrl._move_block = np.arange(M, dtype=np.int64)
        ctrl.move_blocks = None
        return
    try:
        lens = [int(b) for b in move_blocks]
        ok = all(float(b) == int(b) and not isinstance(b, bool) for b in move_blocks)
    except (TypeError, ValueError):
        ok = False
    if not ok or not lens or min(lens) < 1 or sum(lens) != M:
        raise ConfigError(f"must be positive integers (block lengths) that sum to M={M}, got {move_blocks!r}", "move_blocks")
    nb = len(lens)
    ctrl.move_blocks = tuple(lens)
    ctrl._block_len = np.asarray(lens, dtype=np.int64)
    ctrl._block_start = np.r_[0, np.cumsum(lens)[:-1]].astype(np.int64)
    ctrl._move_block = np.repeat(np.arange(nb), lens).astype(np.int64)
    Tb = np.zeros((M, nb))
    Tb[np.arange(M), ctrl._move_block] = 1.0
    ctrl._T = np.kron(Tb, np.eye(nu))
    ctrl._nv = nb
    ctrl._Av = np.ascontiguousarray(ctrl.A @ ctrl._T)
    ctrl._Rv = ctrl._T.T @ ctrl.R_diag
    Kv = dmc_gain(ctrl._Av, ctrl.Q_diag, ctrl._Rv)
    ctrl.K = ctrl._T @ Kv  # the unconstrained law of the blocked problem, on the horizon's moves
    ctrl._K1 = np.ascontiguousarray(Kv[:nu])


def _move_matrix_blocks(ctrl) -> int:
    """Variables (blocks) with joint-speed rows: every block that holds one of the first ``move_matrix_moves`` moves."""
    return int(np.count_nonzero(ctrl._block_start < ctrl.move_matrix_moves))


def build_qp(ctrl) -> None:
    """The whole-horizon QP of the daqp path on ``ctrl``: Hessian, constraint rows, simple bounds, the bounds' constant parts."""
    M, P, nu, ny = ctrl._nv, ctrl.P, ctrl.nu, ctrl.ny  # M: the move variables per input (the blocks)
    nx = M * nu
    A = ctrl._Av
    ctrl._has_ylim = ctrl.y_min is not None or ctrl.y_max is not None
    ns = ny if ctrl._has_ylim else 0
    ctrl._n = nx + ns
    Hd = A.T @ (ctrl.Q_diag[:, None] * A) + np.diag(ctrl._Rv)
    H = np.zeros((ctrl._n, ctrl._n))
    H[:nx, :nx] = Hd
    if ns:
        H[nx:, nx:] = np.eye(ns) * ctrl.slack_weight
    ctrl._H = np.ascontiguousarray(H)
    ctrl._AtQ = A.T * ctrl.Q_diag[None, :]
    rows = []
    # command box rows: cumulative sums of the moves, per input (at each block's last move: its length per variable)
    ctrl._has_box = ctrl.u_min is not None or ctrl.u_max is not None
    if ctrl._has_box:
        L = np.kron(np.tril(np.ones((M, M))) * ctrl._block_len[None, :], np.eye(nu))
        rows.append(np.hstack([L, np.zeros((nx, ns))]))
    if ns:
        S = np.kron(np.ones((P, 1)), np.eye(ny))
        rows.append(np.hstack([A, -S]))  # y <= y_max + s
        rows.append(np.hstack([A, S]))  # y >= y_min - s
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
    ctrl._g_tiled = None if ctrl._G is None else np.tile(ctrl._g, _move_matrix_blocks(ctrl))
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
    M, P, nu, ny = ctrl._nv, ctrl.P, ctrl.nu, ctrl.ny  # M: the move variables per input (the blocks)
    blen = ctrl._block_len
    out = []
    for outs, ins in ctrl._components():
        ni = len(ins)
        cols = np.array([i * nu + j for i in range(M) for j in ins], dtype=np.int64)
        rows = np.array([i * ny + o for i in range(P) for o in outs], dtype=np.int64)
        Ab = ctrl._Av[np.ix_(rows, cols)]
        qb = ctrl.Q_diag[rows]
        ndu = cols.size
        ns = len(outs) if ctrl._has_ylim else 0
        n = ndu + ns
        Hd = Ab.T @ (qb[:, None] * Ab) + np.diag(ctrl._Rv[cols])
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
                    # u(k+i) - u(k-1) = du(k) + ... + du(k+i) (blocked: at block i's last move, the blocks' lengths)
                    c[jj : (i + 1) * ni : ni] = blen[: i + 1]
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
        # where variable (block b, input j) goes in the horizon's moves: the block's first move (the kernel repeats it)
        xidx = np.array([ctrl._block_start[i] * nu + j for i in range(M) for j in ins], dtype=np.int64)
        out.append({
            "ncm": _move_matrix_blocks(ctrl) if ctrl._G is not None else 0,
            "H": H, "C": np.array(C).reshape(-1, n), "K": K, "eidx": rows,
            "xidx": np.r_[xidx, np.full(ns, -1, dtype=np.int64)],
            "lo0": np.array(lo0, dtype=float), "hi0": np.array(hi0, dtype=float),
            "rkind": np.array(rk, dtype=np.int64), "ridx": np.array(ri, dtype=np.int64),
        })
    return out


def assemble(ctrl) -> np.ndarray:
    if ctrl._G is None:
        return np.ascontiguousarray(ctrl._C_fixed)
    mm = _move_matrix_blocks(ctrl)
    GG = np.zeros((mm * ctrl._G.shape[0], ctrl._n))
    GG[:, : mm * ctrl.nu] = np.kron(np.eye(mm), ctrl._G)
    return np.ascontiguousarray(np.vstack([ctrl._C_fixed, GG]))


__all__ = ["assemble", "blocks", "build_qp", "components", "set_blocks"]
