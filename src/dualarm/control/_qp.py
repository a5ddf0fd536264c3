"""A dense dual active-set QP solver (numba) for QDMC, and the per-sample QDMC kernel built on it.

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

Two entry points:

* :class:`DualQP` solves one such QP (the tests compare it with daqp);
* :func:`qdmc_kernel` does a whole QDMC sample in one compiled call on a
  :class:`QDMCPack`: the DMC feedback correction and shift of the
  prediction, the error against the reference, one QP per independent block
  of inputs and outputs, the prediction update with the first move, and on
  a failed QP the safe move instead.
"""

from __future__ import annotations

import math

import numpy as np

try:
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a pinned dependency; this is the safety net (plain Python, slow)
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        def wrap(f):
            return f

        return wrap(args[0]) if args and callable(args[0]) else wrap

OPTIMAL = 1
INFEASIBLE = -1
ITERLIMIT = -4

PRIMAL_TOL = 1e-10
DUAL_TOL = 1e-12
ZERO_TOL = 1e-11
PIVOT_TOL = 1e-8
INF = 1e30

# reassociation lets LLVM vectorise the dot products; no nnan/ninf (the bounds use 1e30, not inf)
_FM = {"nsz", "arcp", "contract", "reassoc"}

# float workspace layout of one block, per active slot (cap = n + 1): L (cap*cap), then these vectors
_V_D, _V_LAM, _V_LST, _V_XL, _V_W, _NV = 0, 1, 2, 3, 4, 6  # _V_W: two rows of scratch
# int workspace: [n_active, W (cap), side (cap), in_W (m)]; side +1 upper, -1 lower bound, +-2 an equality
# row (lo == hi) entered from above / below


# ----------------------------------------------------------------- factor updates
@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM, inline="always")
def _gram(S, Gr, Gm, sig, ms, nc, nu, a, b):  # pragma: no cover - compiled
    """S[a, b]: stored for two static rows (< ms); with a dynamic row b (move mv, row r of G) it is
    (sig_a H^-1 c_a') . c_b sig_b from a's current H^-1 row."""
    if a < ms and b < ms:
        return S[a, b]
    if b < ms:
        t = a
        a = b
        b = t
    dd = b - ms
    mv = dd // nc
    r = dd - mv * nc
    c0 = mv * nu
    Ga = Gr[a]
    g = Gm[r]
    s = 0.0
    for j in range(nu):
        s += g[j] * Ga[c0 + j]
    return s * sig[b]


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def _ldl_add(S, L, D, W, na, j, n, Gr, Gm, sig, ms, nc, nu):  # pragma: no cover - compiled
    """Append row j to the LDL' of S_WW (na rows so far).  Returns True if j is (numerically) dependent.

    Rows from ``ms`` on are dynamic (their Gram entries are formed here, see :func:`_gram`).
    """
    # the new row of L: solve L l = S[W, j] (unit lower triangular), then l / D
    Sj = S[j]
    dyn = j >= ms
    for i in range(na):
        w = W[i]
        s = _gram(S, Gr, Gm, sig, ms, nc, nu, j, w) if (dyn or w >= ms) else Sj[w]
        Li = L[i]
        for k in range(i):
            s -= Li[k] * L[na, k]
        L[na, i] = s
    d = 1.0 if dyn else Sj[j]
    for i in range(na):
        l = L[na, i]
        L[na, i] = l / D[i]
        d -= l * L[na, i]
    L[na, na] = 1.0
    if d < ZERO_TOL or na >= n:
        D[na] = 0.0
        return True
    D[na] = d
    return False


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def _ldl_remove(L, D, w, na, r):  # pragma: no cover - compiled
    """Drop row/column r of the LDL' of na rows (Gill et al. 1974, method C1), row by row.

    The rows after r move up one and lose column r, and the trailing block
    takes the rank-one update ``D_r l l'`` (l: the old column r) in the same
    pass over contiguous rows.  Returns the first index whose new D is below
    ZERO_TOL (-1: none).  ``w`` is scratch of length >= 2 * na.
    """
    sing = -1
    nu = na - r - 1  # rows after r
    if nu <= 0:
        return sing
    alpha = D[r]
    # p_t, beta_t of the update of column r + t, known once row r + t is done
    for s in range(nu):
        src = L[r + 1 + s]
        dst = L[r + s]
        ws = src[r]  # this row's entry of the removed column
        for k in range(r):
            dst[k] = src[k]
        for t in range(s):
            c = r + t
            v = src[c + 1]
            ws -= w[t] * v
            dst[c] = v + w[nu + t] * ws
        dst[r + s] = 1.0
        dnew = D[r + 1 + s] + alpha * ws * ws
        w[s] = ws
        if dnew > 0.0:
            w[nu + s] = ws * alpha / dnew
            alpha = D[r + 1 + s] * alpha / dnew
        else:  # a dependent row stays dependent: it leaves the rows after it as they are
            w[nu + s] = 0.0
            alpha = 0.0
        D[r + s] = dnew
        if dnew < ZERO_TOL and sing < 0:
            sing = r + s
    return sing


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def _backsolve(L, v, na):  # pragma: no cover - compiled
    """v <- L'^-1 v for the unit lower triangular L (na rows), four rows at a time."""
    i = na - 1
    while i >= 3:
        R0 = L[i]
        R1 = L[i - 1]
        R2 = L[i - 2]
        R3 = L[i - 3]
        l0 = v[i]
        l1 = v[i - 1] - R0[i - 1] * l0
        l2 = v[i - 2] - R0[i - 2] * l0 - R1[i - 2] * l1
        l3 = v[i - 3] - R0[i - 3] * l0 - R1[i - 3] * l1 - R2[i - 3] * l2
        v[i - 1] = l1
        v[i - 2] = l2
        v[i - 3] = l3
        for k in range(i - 3):
            v[k] -= R0[k] * l0 + R1[k] * l1 + R2[k] * l2 + R3[k] * l3
        i -= 4
    while i >= 1:
        li = v[i]
        Li = L[i]
        for k in range(i):
            v[k] -= Li[k] * li
        i -= 1


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def _sub_rows(A, W, coef, na, y):  # pragma: no cover - compiled
    """y -= sum_k coef[k] A[W[k], :], four rows at a time."""
    m = y.shape[0]
    k = 0
    while k + 4 <= na:
        c0 = coef[k]
        c1 = coef[k + 1]
        c2 = coef[k + 2]
        c3 = coef[k + 3]
        A0 = A[W[k]]
        A1 = A[W[k + 1]]
        A2 = A[W[k + 2]]
        A3 = A[W[k + 3]]
        for i in range(m):
            y[i] -= c0 * A0[i] + c1 * A1[i] + c2 * A2[i] + c3 * A3[i]
        k += 4
    while k < na:
        c = coef[k]
        Ak = A[W[k]]
        for i in range(m):
            y[i] -= c * Ak[i]
        k += 1


# ----------------------------------------------------------------- the solver
@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def _row_values(chain, rptr, ccol, cval, sig, x, raw, y):  # pragma: no cover - compiled
    """y = normalised C x from the sparse rows: raw_i = raw_chain[i] + sum_p cval[p] x[ccol[p]]."""
    m = y.shape[0]
    for i in range(m):
        c = chain[i]
        s = raw[c] if c >= 0 else 0.0
        for p in range(rptr[i], rptr[i + 1]):
            s += cval[p] * x[ccol[p]]
        raw[i] = s
        y[i] = s * sig[i]


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def _values(S, G, yu, xu, x, raw, chain, rptr, ccol, cval, sig, W, coef, na, y, dyn):  # pragma: no cover - compiled
    """Normalised C x at ``x = x_u - sum_k coef[k] G[W[k]]``, the cheaper way round.

    Either ``yu - sum_k coef[k] S[W[k], :]`` (m per row of W) or x itself (n
    per row of W) and then the sparse rows of C.
    """
    m = y.shape[0]
    n = x.shape[0]
    if dyn or n * na + 2 * rptr[m] < m * na:
        for i in range(n):
            x[i] = xu[i]
        _sub_rows(G, W, coef, na, x)
        _row_values(chain, rptr, ccol, cval, sig, x, raw, y)
    else:
        for i in range(m):
            y[i] = yu[i]
        _sub_rows(S, W, coef, na, y)


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def _dynamic_row(Gr, Hinv, Gm, sig, ms, nc, nu, d):  # pragma: no cover - compiled
    """Gr[d] = sig_d H^-1 c_d' for dynamic row d (move mv, row r of G), formed when d enters the working set."""
    dd = d - ms
    mv = dd // nc
    r = dd - mv * nc
    c0 = mv * nu
    g = Gm[r]
    h = Gr[d]
    n = h.shape[0]
    sg = sig[d]
    H0 = Hinv[c0]
    a = g[0] * sg
    for q in range(n):
        h[q] = a * H0[q]
    for j in range(1, nu):
        Hj = Hinv[c0 + j]
        a = g[j] * sg
        for q in range(n):
            h[q] += a * Hj[q]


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
                    _values(S, G, yu, xu, x, raw, chain, rptr, ccol, cval, sig, W, lst, na, y, ms < m)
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
 _H_UMIN, _H_UMAX, _H_ANZ, _H_GM, _H_GL, _H_NGC, _H_GNEW) = range(31)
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
    nowhere, e.g. a slack).

    The state lives in the float array; :attr:`pred` (output-major:
    ``pred[o * N + i]`` is y(k+i+1|k) of output o), :attr:`free`, :attr:`err`
    (time-major), :attr:`dU`, :attr:`du`, :attr:`u`, :attr:`corr` are views.
    """

    def __init__(self, N, ny, nu, P, M, a_flat, h_flat, alpha_pow, K1, du_max, u_min, u_max, blocks: list[dict],
                 move_limit=None):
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
            if md and n < M * nu:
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
                # columns; their values, normalisation, Gram rows and bounds are written when G changes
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
            t[_T_HB] = fput(np.zeros(n))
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
                t[col] = fput(np.zeros(m))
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


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def _update_dynamic(F, I, t, L, V, IW, lo, hi, sig, cval, rptr):  # pragma: no cover - compiled
    """The rows ``|G du(k+i)| <= g`` of one block after G changed: their values, normalisation and bounds.

    The working set first loses its dynamic rows (the factor of the others
    does not change); the solve adds back those that bind, forming their
    H^-1 rows and Gram entries then (:func:`_dynamic_row`, :func:`_gram`).
    Cost: nu^2 + nu per row (the diagonal blocks of H^-1).
    """
    n = t[_T_N]
    m = t[_T_M]
    ms = t[_T_MS]
    ncm = t[_T_NCM]
    nu = I[_H_NU]
    nc = I[_H_NGC]
    cap = t[_T_CAP]
    W = IW[1 : 1 + cap]
    side = IW[1 + cap : 1 + 2 * cap]
    inW = IW[1 + 2 * cap : 1 + 2 * cap + m]
    na = IW[0]
    k = na - 1
    while k >= 0:
        if W[k] >= ms:
            _remove(L, V, W, side, inW, na, k)
            na -= 1
        k -= 1
    IW[0] = na
    Gm = F[I[_H_GM] : I[_H_GM] + nc * nu].reshape((nc, nu))
    gl = F[I[_H_GL] : I[_H_GL] + nc]
    Hinv = F[t[_T_HINV] : t[_T_HINV] + n * n].reshape((n, n))
    for i in range(ncm):
        c0 = i * nu
        for r in range(nc):
            d = ms + i * nc + r
            g = Gm[r]
            p0 = rptr[d]
            nn = 0.0
            for j in range(nu):
                cval[p0 + j] = g[j]
                Hj = Hinv[c0 + j]
                a = 0.0
                for l in range(nu):
                    a += Hj[c0 + l] * g[l]
                nn += g[j] * a
            if nn > 1e-300:
                sg = 1.0 / math.sqrt(nn)
                sig[d] = sg
                lo[d] = -gl[r] * sg
                hi[d] = gl[r] * sg
            else:  # a zero row constrains nothing
                sig[d] = 0.0
                lo[d] = -INF
                hi[d] = INF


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
        for i in range(n):
            Ki = K[i]
            s = 0.0
            for q in range(nr):
                s += Ki[q] * eg[q]
            xu[i] = s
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
            _row_values(chain, rptr, ccol, cval, sig, xu, raw, yu)
            S = F[t[_T_S] : t[_T_S] + m * m].reshape((m, m))
            G = F[t[_T_G] : t[_T_G] + m * n].reshape((m, n))
            L = F[t[_T_L] : t[_T_L] + cap * cap].reshape((cap, cap))
            V = F[t[_T_V] : t[_T_V] + _NV * cap].reshape((_NV, cap))
            IW = I[t[_T_IW] : t[_T_IW] + 1 + 2 * cap + m]
            if t[_T_MS] < m and I[_H_GNEW]:
                _update_dynamic(F, I, t, L, V, IW, lo, hi, sig, cval, rptr)
                _row_values(chain, rptr, ccol, cval, sig, xu, raw, yu)
            ms = t[_T_MS]
            Hinv = F[t[_T_HINV] : t[_T_HINV] + (n * n if ms < m else 1)].reshape((n, n) if ms < m else (1, 1))
            nc = max(I[_H_NGC], 1)
            Gm = F[I[_H_GM] : I[_H_GM] + nc * nu].reshape((nc, nu))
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
        if d != 0.0:
            aj = aT[j]
            for o in range(ny):
                if anz[j * ny + o]:
                    for r in range(o * N, (o + 1) * N):
                        pred[r] += aj[r] * d
    return status


__all__ = ["BAD_INPUT", "DualQP", "HAVE_NUMBA", "INF", "INFEASIBLE", "ITERLIMIT", "NON_FINITE", "OPTIMAL", "QDMCPack", "ROW_CONST",
           "ROW_FREE", "ROW_U", "dual_solve", "factor_block", "qdmc_kernel", "sparse_rows"]
