"""A dense dual active-set QP solver (numba) for QDMC.

The problem, for one block of variables x (n,) and constraint rows C (m, n)::

    min  1/2 x' H x + f' x      s.t.  lo <= C x <= hi

with H symmetric positive definite and H and C constant: only f, lo and hi
change from one solve to the next (a receding-horizon controller).  Units
are those of the caller (QDMC: moves and commands in m, outputs in m).

Algorithm: the dual active-set method of Goldfarb-Idnani in the form of
daqp (Arnstrom, Bemporad, Axehill, IEEE TAC 2022).  A working set W of
linearly independent rows, each at its upper or lower bound, is kept with
the LDL' factorisation of its Gram matrix ``S_WW``; each iteration solves
the equality-constrained problem on W for its multipliers, steps back to
dual feasibility by dropping a blocking row when a multiplier has the wrong
sign, and otherwise adds the most violated row; a row that is linearly
dependent on W gives a direction in the null space along which a blocking
row is dropped (none: the problem is infeasible).  The solution is the
unique minimiser, so it is daqp's up to rounding and tolerances.

What is precomputed, once, because H and C never change:

* the rows of C are normalised to unit H^-1 norm, ``c_i / sqrt(c_i H^-1 c_i')``
  (as daqp does), and their Gram matrix ``S = C H^-1 C'`` (m, m) is stored
  whole: a working-set change is a look-up in S and an O(|W|^2) factor
  update;
* ``G = H^-1 C'`` (rows): the primal point of multipliers lam_W is
  ``x = x_u - G[W]' lam_W``, x_u the unconstrained minimiser;
* C itself as chained sparse rows (:func:`sparse_rows`): a row is an earlier
  row plus a few entries, so the cumulative sums of a command box cost one
  entry each.  The constraint values of a primal point are then either
  ``C x_u - S[:, W] lam_W`` (m |W|) or ``C x`` from x (n |W| + nnz),
  whichever is cheaper.

Warm start: the working set, its factorisation and its multipliers survive
from one solve to the next (the factor depends on W only, since S is
constant).  Multipliers of the right sign are dual feasible whatever f, lo
and hi are, so a solve starts from the last one's and steps from there
towards the new equality-constrained optimum, dropping only the rows that
block on the way.  (daqp starts from zero multipliers, which drops every
wrong-signed row at a zero step: 97 instead of 25 iterations in the worst
sample of the benchmark.)  The working set as it stands is used, not
shifted by one sample: shifting it matched the next active set better (280
instead of 724 changes over the benchmark's start-up) but needs a new
factorisation, O(|W|^3), which cost more than the iterations it saved
(p99 63-70 us instead of 42-50 us).  A failed solve leaves no warm start.

Tolerances, on the normalised rows: a row is violated when it exceeds its
bound by more than ``PRIMAL_TOL`` = 1e-10 (daqp's default is 1e-6: with
soft output limits, many nearly parallel rows along which the cost is
flat, daqp's 1e-6 moves its answer by up to 1e-3 and its own warm and cold
solves of one QP differ by 5e-4; at 1e-10 both solvers agree to 1e-11), a
multiplier has the wrong sign beyond ``DUAL_TOL`` = 1e-12, a new row is
linearly dependent when its Schur complement in the unit-diagonal Gram
matrix is below ``ZERO_TOL`` = 1e-11 (daqp's values).

Exit codes (as daqp's): 1 optimal, -1 infeasible, -4 iteration limit.

:class:`DualQP` solves one such QP (the tests compare it with daqp);
:func:`dualarm.control._qp.qdmc_kernel` runs a whole QDMC sample on it.
"""

from __future__ import annotations

import numpy as np

from dualarm._jitcache import drop_stale
from dualarm.control._qp_factor import (  # noqa: F401 - the factor's names, re-exported: the module's names before the split
    _FM,
    HAVE_NUMBA,
    ZERO_TOL,
    _backsolve,
    _dynamic_row,
    _gram,
    _ldl_add,
    _ldl_remove,
    _row_values,
    _row_values_split,
    _sub_rows,
    _values,
    njit,
)

OPTIMAL = 1
INFEASIBLE = -1
ITERLIMIT = -4

PRIMAL_TOL = 1e-10
DUAL_TOL = 1e-12
PIVOT_TOL = 1e-8
INF = 1e30

# float workspace layout of one block, per active slot (cap = n + 1): L (cap*cap), then these vectors
_V_D, _V_LAM, _V_LST, _V_XL, _V_W, _NV = 0, 1, 2, 3, 4, 6  # _V_W: two rows of scratch
# int workspace: [n_active, W (cap), side (cap), in_W (m)]; side +1 upper, -1 lower bound, +-2 an equality
# row (lo == hi) entered from above / below


# ----------------------------------------------------------------- the solver
@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _remove(L, V, W, side, inW, na, r):  # pragma: no cover - compiled
    """Remove slot r from the working set; returns the new singular index (-1 none)."""
    inW[W[r]] = 0
    sing = _ldl_remove(L, V[_V_D], V[_V_W:].reshape(-1), na, r)
    lam = V[_V_LAM]
    for k in range(r, na - 1):
        W[k] = W[k + 1]
        side[k] = side[k + 1]
        lam[k] = lam[k + 1]
    return sing


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _add(S, L, V, W, side, inW, na, j, sj, lamj, n, Gr, Gm, sig, ms, nc, nu):  # pragma: no cover - compiled
    """Append row j with side sj (see the int workspace); returns True if it made W singular."""
    sing = _ldl_add(S, L, V[_V_D], W, na, j, n, Gr, Gm, sig, ms, nc, nu)
    W[na] = j
    side[na] = sj
    V[_V_LAM, na] = lamj
    inW[j] = 1
    return sing



@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def _blocking(lam, lst, side, n, towards):  # pragma: no cover - compiled
    """The first inequality multiplier among slots 0..n-1 to reach zero along the step, and the step.

    ``towards``: the step goes from lam to lst (ratio -lam / (lst - lam));
    else lst is a direction (ratio -lam / lst).  Only multipliers moving the
    wrong way for their side count.  Returns (slot or -1, step).
    """
    rm = -1
    amin = 1e300
    for i in range(n):
        si = side[i]
        if si == 1:
            if lst[i] > -DUAL_TOL:
                continue
        elif si == -1:
            if lst[i] < DUAL_TOL:
                continue
        else:
            continue
        a = -lam[i] / (lst[i] - lam[i]) if towards else -lam[i] / lst[i]
        if a < amin:
            amin = a
            rm = i
    return rm, amin

@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def dual_solve(S, G, yu, xu, x, raw, chain, rptr, ccol, cval, sig, lo, hi, L, V, IW, y, iter_limit,
               Hinv, Gm, ms, nc, nu):  # pragma: no cover
    """Solve one QP from the working set stored in IW (warm start); see the module docstring.

    ``S`` (m, m): normalised Gram matrix; ``G`` (m, n): row i = H^-1 c_i'
    (normalised); ``xu`` (n,): the unconstrained minimiser -H^-1 f and
    ``yu`` (m,) its normalised C x_u; chain, rptr, ccol, cval: the sparse
    rows of C (see :func:`sparse_rows`), ``sig`` (m,) their normalisation;
    ``lo``, ``hi`` (m,): normalised bounds.  ``L`` (cap, cap) and ``V``
    (_NV, cap): the factor and per-slot vectors; ``IW``: [n_active, W (cap),
    side (cap), in_W (m)]; ``x`` (n,), ``raw``, ``y`` (m,): scratch.  On
    return ``V[_V_LAM, :n_active]`` holds the multipliers of the working set
    (>= 0 at an upper bound, <= 0 at a lower one) and x the minimiser (when
    optimal).  Returns (exit code, iterations).
    """
    m = S.shape[0]
    cap = L.shape[0]
    n = cap - 1
    W = IW[1 : 1 + cap]
    side = IW[1 + cap : 1 + 2 * cap]
    inW = IW[1 + 2 * cap : 1 + 2 * cap + m]
    D = V[_V_D]
    lam = V[_V_LAM]
    lst = V[_V_LST]
    xl = V[_V_XL]
    na = IW[0]
    # warm start: the stored working set with its multipliers of the last solve, which have the
    # right signs and so are dual feasible for any data; refresh the sides of equality rows
    for k in range(na):
        j = W[k]
        if lo[j] == hi[j]:
            if side[k] == 1 or side[k] == -1:
                side[k] *= 2
        elif side[k] == 2 or side[k] == -2:
            side[k] //= 2
    sing = -1
    reuse = 0
    status = ITERLIMIT
    it = 0
    while it < iter_limit:
        it += 1
        if sing < 0:
            # multipliers of the equality-constrained problem on W: S_WW lam* = C_W x_u - b_W
            for i in range(reuse, na):
                j = W[i]
                s = yu[j] - (lo[j] if side[i] < 0 else hi[j])
                Li = L[i]
                for k in range(i):
                    s -= Li[k] * xl[k]
                xl[i] = s
            reuse = na
            for i in range(na):
                lst[i] = xl[i] / D[i]
            _backsolve(L, lst, na)
            # blocking multiplier on the way from lam to lam*
            rm, amin = _blocking(lam, lst, side, na, True)
            if rm < 0:
                # dual feasible: the primal point of lam*, and its most violated row
                yy = yu
                if na > 0:
                    _values(S, G, yu, xu, x, raw, chain, rptr, ccol, cval, sig, W, lst, na, y, ms, Gm, nc, nu)
                    yy = y
                add = -1
                sadd = 0
                vmin = -PRIMAL_TOL
                for j in range(m):
                    if inW[j]:
                        continue
                    v = hi[j] - yy[j]
                    if v < vmin:
                        vmin = v
                        add = j
                        sadd = 1
                    else:
                        v = yy[j] - lo[j]
                        if v < vmin:
                            vmin = v
                            add = j
                            sadd = -1
                for i in range(na):
                    lam[i] = lst[i]
                if add < 0:
                    status = OPTIMAL
                    break
                if lo[add] == hi[add]:
                    sadd *= 2  # an equality row: its multiplier may take either sign
                if add >= ms:
                    _dynamic_row(G, Hinv, Gm, sig, ms, nc, nu, add)
                if _add(S, L, V, W, side, inW, na, add, sadd, 0.0, n, G, Gm, sig, ms, nc, nu):
                    sing = na
                na += 1
                # pivot for better numerics (as daqp): a tiny D just before the new row goes last
                if sing < 0 and na > 1 and D[na - 2] < PIVOT_TOL and D[na - 2] < D[na - 1]:
                    jo = W[na - 2]
                    so = side[na - 2]
                    lo_ = lam[na - 2]
                    sing = _remove(L, V, W, side, inW, na, na - 2)
                    na -= 1
                    reuse = min(reuse, na - 1)
                    if sing < 0:
                        if _add(S, L, V, W, side, inW, na, jo, so, lo_, n, G, Gm, sig, ms, nc, nu):
                            sing = na
                        na += 1
            else:
                for i in range(na):
                    lam[i] += amin * (lst[i] - lam[i])
                sing = _remove(L, V, W, side, inW, na, rm)
                na -= 1
                if rm < reuse:
                    reuse = rm
                if sing >= 0 and sing < reuse:
                    reuse = sing
        else:
            # W is singular at slot sing: a null-space direction p of the rows 0..sing, p[sing] = +-1
            for i in range(sing):
                lst[i] = -L[sing, i]
            _backsolve(L, lst, sing)
            lst[sing] = 1.0
            if side[sing] < 0:
                for i in range(sing + 1):
                    lst[i] = -lst[i]
            for i in range(sing + 1, na):
                lst[i] = 0.0
            rm, amin = _blocking(lam, lst, side, sing + 1, False)
            if rm < 0:
                status = INFEASIBLE
                break
            for i in range(sing + 1):
                lam[i] += amin * lst[i]
            sing = _remove(L, V, W, side, inW, na, rm)
            na -= 1
            if rm < reuse:
                reuse = rm
            if sing >= 0 and sing < reuse:
                reuse = sing
    if status == OPTIMAL:
        IW[0] = na
        for i in range(n):
            x[i] = xu[i]
        _sub_rows(G, W, lam, na, x)
    else:
        # no warm start from a failed solve (its working set may be singular): the next one starts cold
        for k in range(na):
            inW[W[k]] = 0
        IW[0] = 0
    return status, it


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _reset_ws(IW, cap, m):  # pragma: no cover - compiled
    IW[0] = 0
    for i in range(1 + 2 * cap, 1 + 2 * cap + m):
        IW[i] = 0


def sparse_rows(C: np.ndarray, look_back: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """C (m, n) as chained sparse rows: row i = row chain[i] (or nothing, -1) + its sparse part.

    A row is chained to the one among the previous ``look_back`` that leaves
    the fewest nonzeros (a cumulative-sum row of the command box becomes the
    row before it plus one entry).  Returns chain (m,), rptr (m+1,), ccol, cval.
    """
    C = np.asarray(C, dtype=float)
    m = C.shape[0]
    chain = np.full(m, -1, dtype=np.int64)
    cols, vals, rptr = [], [], [0]
    for i in range(m):
        best = C[i]
        nbest = np.count_nonzero(best)
        for j in range(max(0, i - look_back), i):
            d = C[i] - C[j]
            nd = np.count_nonzero(d)
            if nd < nbest:
                best, nbest, chain[i] = d, nd, j
        nz = np.flatnonzero(best)
        cols.append(nz)
        vals.append(best[nz])
        rptr.append(rptr[-1] + nz.size)
    ccol = np.concatenate(cols).astype(np.int64) if m else np.zeros(0, dtype=np.int64)
    cval = np.concatenate(vals).astype(float) if m else np.zeros(0)
    return chain, np.asarray(rptr, dtype=np.int64), ccol, cval


def factor_block(H, C) -> dict:
    """The constant parts of one block: H^-1, the normalised rows, their Gram matrix S, G = H^-1 C', sparse C.

    Raises ValueError for a zero row of C, LinAlgError for an H that is not positive definite.
    """
    H = np.asarray(H, dtype=float)
    n = H.shape[0]
    C = np.asarray(C, dtype=float).reshape(-1, n)
    Lc = np.linalg.cholesky(0.5 * (H + H.T))
    Linv = np.linalg.solve(Lc, np.eye(n))
    Hinv = Linv.T @ Linv
    Z = Linv @ C.T  # (n, m): R^-T C'
    nrm = np.sqrt(np.einsum("ij,ij->j", Z, Z))
    if np.any(nrm <= 1e-300):
        raise ValueError("a constraint row is zero")
    sig_inv = 1.0 / nrm
    Zn = Z * sig_inv[None, :]
    S = Zn.T @ Zn
    np.fill_diagonal(S, 1.0)
    chain, rptr, ccol, cval = sparse_rows(C)
    return {
        "Hinv": np.ascontiguousarray(Hinv),
        "sig_inv": sig_inv,
        "S": np.ascontiguousarray(S),
        "G": np.ascontiguousarray((Linv.T @ Zn).T),  # (m, n): row i = H^-1 c_i' (normalised)
        "chain": chain, "rptr": rptr, "ccol": ccol, "cval": cval,
    }


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def _dense_solve(Hinv, S, G, chain, rptr, ccol, cval, sig, f, lo, hi, L, V, IW, y, yu, raw, lon, hin, xu, x,
                 iter_limit):  # pragma: no cover - compiled
    """One QP with raw data: x_u = -H^-1 f, the normalised bounds, then :func:`dual_solve`."""
    n = x.shape[0]
    m = S.shape[0]
    for i in range(n):
        s = 0.0
        Hi = Hinv[i]
        for k in range(n):
            s -= Hi[k] * f[k]
        xu[i] = s
    _row_values(chain, rptr, ccol, cval, sig, xu, raw, yu)
    for i in range(m):
        lon[i] = lo[i] * sig[i]
        hin[i] = hi[i] * sig[i]
    return dual_solve(S, G, yu, xu, x, raw, chain, rptr, ccol, cval, sig, lon, hin, L, V, IW, y, iter_limit,
                      Hinv, Hinv, m, 1, 1)


class DualQP:
    """``min 1/2 x'Hx + f'x  s.t.  lo <= C x <= hi`` for a constant H (n, n) and C (m, n).

    Simple bounds are rows of the identity in C.  :meth:`solve` warm-starts
    from the working set of the last solve (``warm=False`` or :meth:`reset`:
    from the empty set).  Use ``+-INF`` (1e30) for an absent bound; rows
    with ``lo == hi`` are equalities.
    """

    def __init__(self, H, C, iter_limit: int | None = None):
        d = factor_block(H, C)
        self.n = d["Hinv"].shape[0]
        self.m = d["S"].shape[0]
        self._d = d
        cap = self.n + 1
        self.iter_limit = int(iter_limit) if iter_limit is not None else 10 * (self.n + self.m) + 100
        self._L = np.zeros((cap, cap))
        self._V = np.zeros((_NV, cap))
        self._IW = np.zeros(1 + 2 * cap + self.m, dtype=np.int64)
        self._scratch = [np.zeros(self.m) for _ in range(5)] + [np.zeros(self.n)]
        self.status = 0
        self.iterations = 0
        self.reset()

    def reset(self) -> None:
        """Forget the working set."""
        _reset_ws(self._IW, self.n + 1, self.m)

    def solve(self, f, lo, hi, warm: bool = True) -> np.ndarray:
        """The minimiser x (n,); :attr:`status` is the exit code (1 optimal), :attr:`iterations` the count."""
        if not warm:
            self.reset()
        d = self._d
        f = np.ascontiguousarray(f, dtype=float)
        lo = np.ascontiguousarray(lo, dtype=float)
        hi = np.ascontiguousarray(hi, dtype=float)
        x = np.full(self.n, np.nan)
        if np.any(lo > hi):  # crossed bounds: no point satisfies the row (daqp's exit code)
            self.status, self.iterations = -1, 0
            return x
        y, yu, raw, lon, hin, xu = self._scratch
        st, it = _dense_solve(d["Hinv"], d["S"], d["G"], d["chain"], d["rptr"], d["ccol"], d["cval"], d["sig_inv"], f, lo,
                              hi, self._L, self._V, self._IW, y, yu, raw, lon, hin, xu, x, self.iter_limit)
        self.status, self.iterations = int(st), int(it)
        return x

    @property
    def active(self) -> tuple[np.ndarray, np.ndarray]:
        """The working set of the last solve: (row indices, sides: +1 upper, -1 lower, 0 equality), sorted by row."""
        cap = self.n + 1
        na = int(self._IW[0])
        W = self._IW[1 : 1 + na].copy()
        s = self._IW[1 + cap : 1 + cap + na].copy()
        s[np.abs(s) == 2] = 0
        o = np.argsort(W)
        return W[o], s[o]

    @property
    def multipliers(self) -> np.ndarray:
        """Multipliers of all m rows (unnormalised: of ``C x <= hi`` as >= 0, of ``C x >= lo`` as <= 0)."""
        lam = np.zeros(self.m)
        na = int(self._IW[0])
        W = self._IW[1 : 1 + na]
        lam[W] = self._V[_V_LAM, :na] * self._d["sig_inv"][W]
        return lam


__all__ = ["DualQP", "HAVE_NUMBA", "INF", "INFEASIBLE", "ITERLIMIT", "OPTIMAL", "dual_solve", "factor_block", "sparse_rows"]

# the kernels above call the factor kernels of another file: a change there must recompile them
drop_stale(dual_solve, __file__, ["control/_qp_factor.py"])
