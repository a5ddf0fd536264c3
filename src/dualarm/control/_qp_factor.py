"""The small linear-algebra kernels of the dual active-set QP solver (numba): the LDL' factor updates and the constraint values.

The working set's Gram matrix ``S_WW`` is kept as its LDL' factorisation:
:func:`_ldl_add` appends a row (and reports a dependent one), :func:`_ldl_remove`
drops one, :func:`_backsolve` applies ``L'^-1``; :func:`_sub_rows`,
:func:`_row_values` and :func:`_values` give the primal point and its
constraint values, :func:`_dynamic_row` the H^-1 row of a dynamic
constraint row.  The iteration that uses them is in
:mod:`dualarm.control._qp_solver` (its docstring describes the method and the
tolerances).
"""

from __future__ import annotations

try:
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a pinned dependency; this is the safety net (plain Python, slow)
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        def wrap(f):
            return f

        return wrap(args[0]) if args and callable(args[0]) else wrap

#: a new row is linearly dependent when its Schur complement in the unit-diagonal Gram matrix is below this
ZERO_TOL = 1e-11

# reassociation lets LLVM vectorise the dot products; no nnan/ninf (the bounds use 1e30, not inf)
_FM = {"nsz", "arcp", "contract", "reassoc"}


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


# ----------------------------------------------------------------- constraint values, dynamic rows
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
def _row_values_split(chain, rptr, ccol, cval, sig, x, raw, y, ms, Gm, nc, nu):  # pragma: no cover - compiled
    """y = normalised C x: the static rows 0..ms-1 as :func:`_row_values`, the dynamic rows ms.. dense.

    Dynamic row ``ms + i * nc + r`` is row r of the move matrix Gm (nc, nu)
    on the moves ``x[i * nu : (i + 1) * nu]`` (its sparse entries hold the
    same values; read densely it skips the column look-ups and the chain).
    """
    m = y.shape[0]
    for i in range(ms):
        c = chain[i]
        s = raw[c] if c >= 0 else 0.0
        for p in range(rptr[i], rptr[i + 1]):
            s += cval[p] * x[ccol[p]]
        raw[i] = s
        y[i] = s * sig[i]
    d = ms
    c0 = 0
    while d < m:
        for r in range(nc):
            g = Gm[r]
            s = 0.0
            for j in range(nu):
                s += g[j] * x[c0 + j]
            raw[d] = s
            y[d] = s * sig[d]
            d += 1
        c0 += nu


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def _values(S, G, yu, xu, x, raw, chain, rptr, ccol, cval, sig, W, coef, na, y, ms, Gm, nc, nu):  # pragma: no cover - compiled
    """Normalised C x at ``x = x_u - sum_k coef[k] G[W[k]]``, the cheaper way round.

    Either ``yu - sum_k coef[k] S[W[k], :]`` (m per row of W) or x itself (n
    per row of W) and then the rows of C (always, with dynamic rows from
    ``ms`` on: S holds no entries for them).
    """
    m = y.shape[0]
    n = x.shape[0]
    if ms < m or n * na + 2 * rptr[m] < m * na:
        for i in range(n):
            x[i] = xu[i]
        _sub_rows(G, W, coef, na, x)
        _row_values_split(chain, rptr, ccol, cval, sig, x, raw, y, ms, Gm, nc, nu)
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
