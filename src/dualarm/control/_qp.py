"""The per-sample QDMC kernel on the dual active-set solver of :mod:`dualarm.control._qp_solver`.

:func:`qdmc_kernel` does a whole QDMC sample in one compiled call on a
:class:`QDMCPack`: the DMC feedback correction and shift of the
prediction, the error against the reference, one QP per independent block
of inputs and outputs (with the joint-speed move matrix's rows updated when
it changes), the prediction update with the first move, and on a failed QP
the safe move instead (its array kernels, the dynamic rows' refresh, K e and
the prediction update, are in :mod:`dualarm.control._qp_dynamic`).  The
solver's names are re-exported here.
"""

from __future__ import annotations

import numpy as np

from dualarm._jitcache import drop_stale
from dualarm.control._qp_dynamic import gemv, move_update, sym_blocks, update_dynamic
from dualarm.control._qp_solver import (  # noqa: F401 - the solver's names, re-exported for the controller and the tests
    _FM,
    _NV,
    HAVE_NUMBA,
    INF,
    INFEASIBLE,
    ITERLIMIT,
    OPTIMAL,
    PRIMAL_TOL,
    DualQP,
    _remove,
    _reset_ws,
    _row_values_split,
    dual_solve,
    factor_block,
    njit,
    sparse_rows,
)

# ------------------------------------------------------- QDMC: independent blocks, packed for one kernel
#: how a row's bounds move with the sample: 0 constant, 1 minus u(k-1)[idx], 2 minus the free response[idx]
ROW_CONST, ROW_U, ROW_FREE = 0, 1, 2
#: exit code of the kernel for a reference or measurement of the wrong shape (nothing was changed)
BAD_INPUT = -100
#: exit code of the kernel for a reference or measurement with a NaN or inf (nothing was changed)
NON_FINITE = -101

# int header of the pack: sizes and flags, outputs, then float offsets of the DMC state and constants
(_H_N, _H_NY, _H_NU, _H_P, _H_M, _H_NB, _H_SOFT, _H_ITLIM, _H_ITER, _H_HASDU, _H_HASLO, _H_HASHI,
 _H_PRED, _H_FREE, _H_ERR, _H_DUALL, _H_DU, _H_U, _H_CORR, _H_AT, _H_HF, _H_APOW, _H_K1, _H_DUMAX,
 _H_UMIN, _H_UMAX, _H_ANZ, _H_GM, _H_GL, _H_NGC, _H_GNEW, _H_MSRC) = range(32)
_HEAD = 32

# block table (one row per block, at I[_HEAD:]): sizes, then float offsets, then int offsets
(_T_N, _T_M, _T_CAP, _T_R, _T_NNZ, _T_NV,
 _T_S, _T_G, _T_KT, _T_LO0, _T_HI0, _T_SIG, _T_CVAL, _T_L, _T_V, _T_Y, _T_YU, _T_RAW, _T_LO, _T_HI, _T_XU, _T_X,
 _T_E, _T_XI, _T_VR, _T_RK, _T_RI, _T_CH, _T_RP, _T_CC, _T_IW, _T_EG,
 _T_MS, _T_HINV, _T_NCM, _T_HB) = range(36)
_T_COLS = 36


class QDMCPack:
    """A QDMC problem as one float and one int array for :func:`qdmc_kernel`.

    The DMC part: horizons, the step response as ``a_flat`` (N*ny, nu), the
    correction vector ``h_flat`` (N*ny,), the softening powers ``alpha_pow``
    (P*ny,) or empty, the first-move gain ``K1`` (nu, P*ny) of the
    unconstrained law (for the safe move), the move limit and command box
    (None: none).  The QP part: ``blocks``, independent QPs, each a dict
    with H (n, n), C (m, n), K (n, r): its unconstrained minimiser is
    ``x_u = K err[eidx]``, eidx (r,); lo0, hi0 (m,) and rkind, ridx (m,):
    the bounds of row i are ``lo0[i] - v``, ``hi0[i] - v`` with v = 0,
    ``u(k-1)[ridx[i]]`` or ``free[ridx[i]]`` by rkind (ROW_CONST, ROW_U,
    ROW_FREE); xidx (n,): where variable i goes in the stacked moves dU (-1:
    nowhere, e.g. a slack).  ``move_source`` (M,), with move blocking: the
    move whose value move i repeats (its block's first, where xidx puts the
    block's variable); None: every move is a variable.

    The state lives in the float array; :attr:`pred` (output-major:
    ``pred[o * N + i]`` is y(k+i+1|k) of output o), :attr:`free`, :attr:`err`
    (time-major), :attr:`dU`, :attr:`du`, :attr:`u`, :attr:`corr` are views.
    """

    def __init__(self, N, ny, nu, P, M, a_flat, h_flat, alpha_pow, K1, du_max, u_min, u_max, blocks: list[dict],
                 move_limit=None, move_source=None):
        PN = P * ny
        g_lim = np.zeros(0) if move_limit is None else np.asarray(move_limit, dtype=float).reshape(-1)
        nc = g_lim.size
        fparts: list[np.ndarray] = []
        iparts: list[np.ndarray] = []
        fo = [0]
        io = [_HEAD + _T_COLS * len(blocks)]

        def fput(a):
            a = np.ascontiguousarray(a, dtype=float).reshape(-1)
            fparts.append(a)
            fo[0] += a.size
            return fo[0] - a.size

        def iput(a):
            a = np.ascontiguousarray(a, dtype=np.int64).reshape(-1)
            iparts.append(a)
            io[0] += a.size
            return io[0] - a.size

        head = np.zeros(_HEAD, dtype=np.int64)
        head[_H_N], head[_H_NY], head[_H_NU], head[_H_P], head[_H_M], head[_H_NB] = N, ny, nu, P, M, len(blocks)
        apow = np.asarray(alpha_pow, dtype=float)
        head[_H_SOFT] = 1 if apow.size else 0
        head[_H_HASDU] = du_max is not None
        head[_H_HASLO] = u_min is not None
        head[_H_HASHI] = u_max is not None
        head[_H_PRED] = fput(np.zeros(N * ny))
        head[_H_FREE] = fput(np.zeros(PN))
        head[_H_ERR] = fput(np.zeros(PN))
        head[_H_DUALL] = fput(np.zeros(M * nu))
        head[_H_DU] = fput(np.zeros(nu))
        head[_H_U] = fput(np.zeros(nu))
        head[_H_CORR] = fput(np.zeros(ny))
        # output-major (pred[o * N + i]): the correction, shift and move update are contiguous loops
        head[_H_AT] = fput(np.asarray(a_flat, dtype=float).reshape(N, ny, nu).transpose(2, 1, 0))
        head[_H_HF] = fput(np.asarray(h_flat, dtype=float).reshape(N, ny).T)
        head[_H_APOW] = fput(apow if apow.size else np.zeros(PN))
        head[_H_K1] = fput(np.asarray(K1, dtype=float).reshape(nu, PN))
        head[_H_DUMAX] = fput(np.zeros(nu) if du_max is None else du_max)
        head[_H_UMIN] = fput(np.zeros(nu) if u_min is None else u_min)
        head[_H_UMAX] = fput(np.zeros(nu) if u_max is None else u_max)
        # which (input, output) pairs of the step response are not all zero: the move update skips the others
        head[_H_ANZ] = iput(np.any(np.asarray(a_flat, dtype=float).reshape(N, ny, nu) != 0.0, axis=0).T)
        # the move matrix G (nc, nu) of |G du(k+i)| <= g, written by the caller (flag _H_GNEW) or the fused loop
        head[_H_GM] = fput(np.zeros(max(nc, 1) * nu))
        head[_H_GL] = fput(g_lim if nc else np.zeros(1))
        head[_H_NGC] = nc
        # move blocking: the move each move repeats (0: no blocking; an offset is never 0, the header comes first)
        head[_H_MSRC] = 0 if move_source is None else iput(np.asarray(move_source, dtype=np.int64).reshape(M))
        tab = np.zeros((len(blocks), _T_COLS), dtype=np.int64)
        self.sizes = []
        for b, blk in enumerate(blocks):
            H = np.asarray(blk["H"], dtype=float)
            n = H.shape[0]
            C = np.asarray(blk["C"], dtype=float).reshape(-1, n)
            m = C.shape[0]
            K = np.asarray(blk["K"], dtype=float)
            cap = n + 1
            ncm = int(blk.get("ncm", 0)) if nc else 0  # moves with rows |G du| <= g (this block holds every input)
            md = ncm * nc
            if md and len({int(v) % nu for v in np.asarray(blk["xidx"]) if v >= 0}) < nu:
                raise ValueError("the block with the move matrix's rows must hold every input")
            if m:
                d = factor_block(H, C)
            else:
                z = np.zeros(0, dtype=np.int64)
                d = {"S": np.zeros(0), "G": np.zeros(0), "sig_inv": np.zeros(0), "chain": z,
                     "rptr": np.zeros(1, dtype=np.int64),
                     "ccol": z, "cval": np.zeros(0), "Hinv": None}
            ms = m
            lo_raw = np.asarray(blk["lo0"], dtype=float)
            hi_raw = np.asarray(blk["hi0"], dtype=float)
            if md:
                # the dynamic rows, ms.. (move i, row r of G at ms + i * nc + r): nu entries each at their move's
                # columns, read from the pack's G; their normalisation and bounds are written when G changes, their
                # H^-1 rows and Gram entries when they enter the working set
                m = ms + md
                S = np.eye(m)
                S[:ms, :ms] = d["S"].reshape(ms, ms)
                Gd = np.zeros((m, n))
                Gd[:ms] = d["G"].reshape(ms, n)
                Hinv = d["Hinv"] if d["Hinv"] is not None else np.linalg.inv(0.5 * (H + H.T))
                dyn_cols = np.array([i * nu + j for i in range(ncm) for _ in range(nc) for j in range(nu)], dtype=np.int64)
                d = {"S": S, "G": Gd, "Hinv": np.ascontiguousarray(Hinv), "sig_inv": np.r_[d["sig_inv"], np.zeros(md)],
                     "chain": np.r_[d["chain"], np.full(md, -1)].astype(np.int64),
                     "rptr": np.r_[d["rptr"], d["rptr"][-1] + nu * np.arange(1, md + 1)].astype(np.int64),
                     "ccol": np.r_[d["ccol"], dyn_cols].astype(np.int64), "cval": np.r_[d["cval"], np.zeros(md * nu)]}
                lo_raw = np.r_[lo_raw, np.zeros(md)]
                hi_raw = np.r_[hi_raw, np.zeros(md)]
            t = tab[b]
            t[_T_N], t[_T_M], t[_T_CAP], t[_T_R], t[_T_NNZ] = n, m, cap, K.shape[1], d["ccol"].size
            t[_T_MS], t[_T_NCM] = ms, ncm
            t[_T_HINV] = fput(d["Hinv"] if md else np.zeros(1))
            # the diagonal nu x nu blocks of H^-1 of the moves with dynamic rows (their norms, every G), upper triangles
            t[_T_HB] = fput(sym_blocks(d["Hinv"], nu, ncm) if md else np.zeros(1))
            t[_T_S] = fput(d["S"])
            t[_T_G] = fput(d["G"])
            t[_T_KT] = fput(K)  # (n, r): rows dotted with the gathered error (vectorised reductions)
            t[_T_EG] = fput(np.zeros(K.shape[1]))
            lo0 = lo_raw * d["sig_inv"]
            hi0 = hi_raw * d["sig_inv"]
            lo0[ms:] = -INF  # a dynamic row is inert until G is set
            hi0[ms:] = INF
            t[_T_LO0] = fput(lo0)
            t[_T_HI0] = fput(hi0)
            t[_T_SIG] = fput(d["sig_inv"])
            t[_T_CVAL] = fput(d["cval"])
            t[_T_L] = fput(np.zeros(cap * cap))
            t[_T_V] = fput(np.zeros(_NV * cap))
            for col in (_T_Y, _T_YU, _T_RAW):
                # Y is also update_dynamic's scratch: nu (nu + 1) / 2 floats more
                t[col] = fput(np.zeros(m + (nu * (nu + 1) // 2 if col == _T_Y else 0)))
            t[_T_LO] = fput(lo0)  # the rows that move with the sample are overwritten every sample
            t[_T_HI] = fput(hi0)
            t[_T_XU] = fput(np.zeros(n))
            t[_T_X] = fput(np.zeros(n))
            t[_T_E] = iput(blk["eidx"])
            t[_T_XI] = iput(blk["xidx"])
            rk = np.asarray(blk["rkind"], dtype=np.int64)
            vr = np.flatnonzero(rk != ROW_CONST)
            t[_T_NV] = vr.size
            t[_T_VR] = iput(vr)
            t[_T_RK] = iput(rk[vr])
            t[_T_RI] = iput(np.asarray(blk["ridx"], dtype=np.int64)[vr])
            t[_T_CH] = iput(d["chain"])
            t[_T_RP] = iput(d["rptr"])
            t[_T_CC] = iput(d["ccol"])
            t[_T_IW] = iput(np.zeros(1 + 2 * cap + m))
            self.sizes.append((n, m))
        head[_H_ITLIM] = 10 * max((n + m for n, m in self.sizes), default=0) + 100
        self.F = np.concatenate(fparts)
        self.I = np.concatenate([head, tab.reshape(-1)] + iparts)
        self._bind()

    def _bind(self) -> None:
        """The views into F and I (after construction, and again after a copy or unpickling)."""
        F, I = self.F, self.I
        N, ny, nu, P, M, nb = (int(I[k]) for k in (_H_N, _H_NY, _H_NU, _H_P, _H_M, _H_NB))
        PN = P * ny
        self.tab = I[_HEAD : _HEAD + _T_COLS * nb].reshape(nb, _T_COLS)

        def view(key, size):
            return F[I[key] : I[key] + size]

        self.pred, self.free, self.err = view(_H_PRED, N * ny), view(_H_FREE, PN), view(_H_ERR, PN)
        self.dU, self.du, self.u, self.corr = view(_H_DUALL, M * nu), view(_H_DU, nu), view(_H_U, nu), view(_H_CORR, ny)
        nc = int(I[_H_NGC])
        self.move_matrix = view(_H_GM, nc * nu).reshape(nc, nu)  # G of |G du| <= g; write it, then set_move_matrix()

    def set_move_matrix(self, G) -> None:
        """G (nc, nu) of ``|G du(k+i)| <= g``, used from the next kernel call on (the rows' Gram entries are rebuilt there)."""
        self.move_matrix[:] = G
        self.I[_H_GNEW] = 1

    def __setstate__(self, state) -> None:
        self.__dict__.update(state)
        self._bind()

    @property
    def iterations(self) -> int:
        """Iterations of the last kernel call, all blocks."""
        return int(self.I[_H_ITER])

    def reset(self) -> None:
        """Forget every block's working set."""
        for t in self.tab:
            _reset_ws(self.I[t[_T_IW] :], int(t[_T_CAP]), int(t[_T_M]))

    def active_sets(self) -> list[np.ndarray]:
        """Per block, the rows of the last working set (sorted)."""
        out = []
        for t in self.tab:
            o = int(t[_T_IW])
            na = int(self.I[o])
            out.append(np.sort(self.I[o + 1 : o + 1 + na]))
        return out


@njit("int64(float64[::1], int64[::1], float64[:, ::1], float64[::1])", cache=True, nogil=True, boundscheck=False,
      error_model="numpy", fastmath=_FM)
def qdmc_kernel(F, I, w2, y):  # pragma: no cover - compiled
    """One QDMC sample on a :class:`QDMCPack` (F, I); returns the exit code (1: the QP's first move applied).

    ``w2`` (P, ny): the reference y_r(k+1..k+P); ``y`` (ny,): y(k).  Wrong
    shapes return BAD_INPUT, a NaN or inf in either returns NON_FINITE, and
    neither changes anything (the working set of the warm start stays as it
    was).  Otherwise: the correction
    e(k) = y(k) - y(k|k-1) and shift of the prediction (eq. 9-10, last value
    held), the (softened) reference minus the free response, one QP per
    block, and the move applied to the command and the prediction.  On a
    non-optimal exit the move is the safe one: the unconstrained first move
    clipped to the move limit, then the command to its box.
    """
    N = I[_H_N]
    ny = I[_H_NY]
    nu = I[_H_NU]
    P = I[_H_P]
    M = I[_H_M]
    if w2.shape[0] != P or w2.shape[1] != ny or y.shape[0] != ny:
        return BAD_INPUT
    PN = P * ny
    # refused before anything changes: x - x is 0 only for finite x (no nnan/ninf in the fast-math flags)
    bad = False
    for o in range(ny):
        bad |= (y[o] - y[o]) != 0.0
    for v in w2.flat:
        bad |= (v - v) != 0.0
    if bad:
        return NON_FINITE
    NY = N * ny
    pred = F[I[_H_PRED] : I[_H_PRED] + NY]
    free = F[I[_H_FREE] : I[_H_FREE] + PN]
    err = F[I[_H_ERR] : I[_H_ERR] + PN]
    dU = F[I[_H_DUALL] : I[_H_DUALL] + M * nu]
    du = F[I[_H_DU] : I[_H_DU] + nu]
    u = F[I[_H_U] : I[_H_U] + nu]
    corr = F[I[_H_CORR] : I[_H_CORR] + ny]
    h = F[I[_H_HF] : I[_H_HF] + NY]
    w_in = w2.reshape(PN)
    for o in range(ny):
        po = pred[o * N : (o + 1) * N]
        ho = h[o * N : (o + 1) * N]
        e = y[o] - po[0]
        corr[o] = e
        for i in range(N - 1):
            po[i] = po[i + 1] + ho[i + 1] * e
        po[N - 1] = po[N - 1] + ho[N - 1] * e
        for i in range(P):
            free[i * ny + o] = po[i]
    if I[_H_SOFT]:
        apow = F[I[_H_APOW] : I[_H_APOW] + PN]
        for r in range(PN):
            o = r % ny
            w_now = 2.0 * w_in[o] - w_in[ny + o] if P > 1 else w_in[o]
            err[r] = w_in[r] - apow[r] * (w_now - y[o]) - free[r]
    else:
        for r in range(PN):
            err[r] = w_in[r] - free[r]
    for i in range(M * nu):
        dU[i] = 0.0
    status = OPTIMAL
    iters = 0
    itlim = I[_H_ITLIM]
    for b in range(I[_H_NB]):
        t = I[_HEAD + b * _T_COLS : _HEAD + (b + 1) * _T_COLS]
        n = t[_T_N]
        m = t[_T_M]
        cap = t[_T_CAP]
        nr = t[_T_R]
        K = F[t[_T_KT] : t[_T_KT] + n * nr].reshape((n, nr))
        xu = F[t[_T_XU] : t[_T_XU] + n]
        x = F[t[_T_X] : t[_T_X] + n]
        eidx = I[t[_T_E] : t[_T_E] + nr]
        eg = F[t[_T_EG] : t[_T_EG] + nr]
        for q in range(nr):
            eg[q] = err[eidx[q]]
        # the unconstrained minimiser x_u = K e
        gemv(K, eg, xu)
        if m > 0:
            lo0 = F[t[_T_LO0] : t[_T_LO0] + m]
            hi0 = F[t[_T_HI0] : t[_T_HI0] + m]
            sig = F[t[_T_SIG] : t[_T_SIG] + m]
            nv = t[_T_NV]
            vr = I[t[_T_VR] : t[_T_VR] + nv]
            lo = F[t[_T_LO] : t[_T_LO] + m]
            hi = F[t[_T_HI] : t[_T_HI] + m]
            yu = F[t[_T_YU] : t[_T_YU] + m]
            raw = F[t[_T_RAW] : t[_T_RAW] + m]
            yv = F[t[_T_Y] : t[_T_Y] + m]
            cval = F[t[_T_CVAL] : t[_T_CVAL] + t[_T_NNZ]]
            rk = I[t[_T_RK] : t[_T_RK] + nv]
            ri = I[t[_T_RI] : t[_T_RI] + nv]
            chain = I[t[_T_CH] : t[_T_CH] + m]
            rptr = I[t[_T_RP] : t[_T_RP] + m + 1]
            ccol = I[t[_T_CC] : t[_T_CC] + t[_T_NNZ]]
            # the bounds that move with the sample (lo0, hi0: normalised constant parts)
            for q in range(nv):
                i = vr[q]
                v = (u[ri[q]] if rk[q] == ROW_U else free[ri[q]]) * sig[i]
                lo[i] = lo0[i] - v
                hi[i] = hi0[i] - v
            S = F[t[_T_S] : t[_T_S] + m * m].reshape((m, m))
            G = F[t[_T_G] : t[_T_G] + m * n].reshape((m, n))
            L = F[t[_T_L] : t[_T_L] + cap * cap].reshape((cap, cap))
            V = F[t[_T_V] : t[_T_V] + _NV * cap].reshape((_NV, cap))
            IW = I[t[_T_IW] : t[_T_IW] + 1 + 2 * cap + m]
            ms = t[_T_MS]
            Hinv = F[t[_T_HINV] : t[_T_HINV] + (n * n if ms < m else 1)].reshape((n, n) if ms < m else (1, 1))
            nc = max(I[_H_NGC], 1)
            Gm = F[I[_H_GM] : I[_H_GM] + nc * nu].reshape((nc, nu))
            if ms < m and I[_H_GNEW]:
                ncm = t[_T_NCM]
                nsym = nu * (nu + 1) // 2
                HS = F[t[_T_HB] : t[_T_HB] + nsym * ncm].reshape((ncm, nsym))
                update_dynamic(L, V, IW, lo, hi, sig, F[t[_T_Y] : t[_T_Y] + m + nsym], HS, Gm, F[I[_H_GL] : I[_H_GL] + nc], ms)
            _row_values_split(chain, rptr, ccol, cval, sig, xu, raw, yu, ms, Gm, nc, nu)
            st, it = dual_solve(S, G, yu, xu, x, raw, chain, rptr, ccol, cval, sig, lo, hi, L, V, IW, yv, itlim,
                                Hinv, Gm, ms, nc, nu)
            iters += it
            if st != OPTIMAL:
                status = st
                break
        else:
            iters += 1
            for i in range(n):
                x[i] = xu[i]
        xidx = I[t[_T_XI] : t[_T_XI] + n]
        for i in range(n):
            if xidx[i] >= 0:
                dU[xidx[i]] = x[i]
    msrc = I[_H_MSRC]
    if msrc > 0:  # move blocking: each move repeats its block's first
        for i in range(M):
            s = I[msrc + i]
            if s != i:
                for j in range(nu):
                    dU[i * nu + j] = dU[s * nu + j]
    I[_H_ITER] = iters
    if status != OPTIMAL:
        # the safe move: unconstrained first move, clipped to the move limit, command clipped to the box
        K1 = F[I[_H_K1] : I[_H_K1] + nu * PN].reshape((nu, PN))
        dmax = F[I[_H_DUMAX] : I[_H_DUMAX] + nu]
        umin = F[I[_H_UMIN] : I[_H_UMIN] + nu]
        umax = F[I[_H_UMAX] : I[_H_UMAX] + nu]
        for i in range(M * nu):
            dU[i] = 0.0
        for j in range(nu):
            s = 0.0
            Kj = K1[j]
            for r in range(PN):
                s += Kj[r] * err[r]
            if I[_H_HASDU]:
                s = min(max(s, -dmax[j]), dmax[j])
            un = u[j] + s
            if I[_H_HASLO]:
                un = max(un, umin[j])
            if I[_H_HASHI]:
                un = min(un, umax[j])
            dU[j] = un - u[j]
        nc = I[_H_NGC]
        if nc > 0:
            # scale the move down until |G du| <= g holds (the command box is kept: the scale is towards u(k-1))
            Gm = F[I[_H_GM] : I[_H_GM] + nc * nu].reshape((nc, nu))
            gl = F[I[_H_GL] : I[_H_GL] + nc]
            rmax = 1.0
            for r in range(nc):
                a = 0.0
                for j in range(nu):
                    a += Gm[r, j] * dU[j]
                rmax = max(rmax, abs(a) / gl[r])
            for j in range(nu):
                dU[j] /= rmax
    I[_H_GNEW] = 0
    aT = F[I[_H_AT] : I[_H_AT] + nu * NY].reshape((nu, NY))  # aT[j, o * N + i] = a[i, o, j]
    anz = I[I[_H_ANZ] : I[_H_ANZ] + nu * ny]
    for j in range(nu):
        d = dU[j]
        du[j] = d
        u[j] += d
    move_update(pred, aT, anz, du, ny, N)
    return status


__all__ = ["BAD_INPUT", "DualQP", "HAVE_NUMBA", "INF", "INFEASIBLE", "ITERLIMIT", "NON_FINITE", "OPTIMAL", "QDMCPack", "ROW_CONST",
           "ROW_FREE", "ROW_U", "dual_solve", "factor_block", "qdmc_kernel", "sparse_rows"]

# the kernel above calls the solver's and the dynamic rows' kernels: a change there must recompile it
drop_stale(qdmc_kernel, __file__, ["control/_qp_solver.py", "control/_qp_factor.py", "control/_qp_dynamic.py"])
