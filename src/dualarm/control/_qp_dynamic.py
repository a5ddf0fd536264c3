"""The per-sample array kernels of the QDMC sample (numba): the dynamic rows' refresh, K e, the prediction update.

:func:`update_dynamic` renormalises the joint-speed move matrix's rows
``|G du(k+i)| <= g`` when G changes, :func:`gemv` forms the unconstrained
minimiser ``x_u = K e``, :func:`move_update` applies the move to the
prediction.  Each is a kernel of its own on plain arrays, so that LLVM sees
separate, contiguous loops (inline in the sample kernel the prediction
update ran scalar).  Called from :func:`dualarm.control._qp.qdmc_kernel`.
"""

from __future__ import annotations

import math

from dualarm._jitcache import drop_stale
from dualarm.control._qp_factor import _FM, njit
from dualarm.control._qp_solver import INF, _remove


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def update_dynamic(L, V, IW, lo, hi, sig, scratch, HS, Gm, g_lim, ms):  # pragma: no cover - compiled
    """The rows ``|G du(k+i)| <= g`` of one block after G changed: their normalisation and bounds.

    Row ``ms + i * nc + r`` is row r of G (``Gm``, (nc, nu)) on move
    variable i, limit ``g_lim[r]``.  Their values are G's own, read from
    there by :func:`~dualarm.control._qp_factor._row_values_split`, ``_gram``
    and ``_dynamic_row``; their sparse entries (cval) are not used.

    The working set (L, V, IW as in :func:`~dualarm.control._qp_solver.dual_solve`)
    first loses its dynamic rows (the factor of the others does not change);
    the solve adds back those that bind, forming their H^-1 rows and Gram
    entries then.  A row's squared H^-1 norm ``g' H^-1_ii g`` is one dot
    product of the nu (nu + 1) / 2 products ``g_j g_l`` (j <= l) with
    ``HS`` (moves, nu (nu + 1) / 2): the upper triangles of H^-1's diagonal
    blocks, off-diagonal entries doubled (:func:`sym_blocks`).  ``scratch``:
    at least nu (nu + 1) / 2 floats.
    """
    m = lo.shape[0]
    ncm, nsym = HS.shape
    nc, nu = Gm.shape
    cap = L.shape[0]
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
    gg = scratch[:nsym]
    for r in range(nc):
        g = Gm[r]
        p = 0
        for j in range(nu):
            gj = g[j]
            for l in range(j, nu):
                gg[p] = gj * g[l]
                p += 1
        lim = g_lim[r]
        for i in range(ncm):
            Hi = HS[i]
            nn = 0.0
            for q in range(nsym):
                nn += Hi[q] * gg[q]
            d = ms + i * nc + r
            if nn > 1e-300:  # 1 / sqrt(nn); a zero row constrains nothing
                sg = 1.0 / math.sqrt(nn)
                sig[d] = sg
                lo[d] = -lim * sg
                hi[d] = lim * sg
            else:
                sig[d] = 0.0
                lo[d] = -INF
                hi[d] = INF


def sym_blocks(Hinv, nu: int, ncm: int):
    """HS (ncm, nu (nu + 1) / 2) for :func:`update_dynamic`: the upper triangle of each diagonal nu x nu block of H^-1, off-diagonal entries doubled."""
    import numpy as np

    iu, ju = np.triu_indices(nu)
    w = np.where(iu == ju, 1.0, 2.0)
    return np.array([Hinv[i * nu : (i + 1) * nu, i * nu : (i + 1) * nu][iu, ju] * w for i in range(ncm)])


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def gemv(K, e, x):  # pragma: no cover - compiled
    """x = K e for K (n, r), four rows at a time (each element of e loaded once per four rows).

    The 6D pose's K is 300 x 300: 11 us instead of 16 us one row at a time (hot cache, measured).
    """
    n, nr = K.shape
    i = 0
    while i + 4 <= n:
        K0 = K[i]
        K1 = K[i + 1]
        K2 = K[i + 2]
        K3 = K[i + 3]
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        for q in range(nr):
            v = e[q]
            s0 += K0[q] * v
            s1 += K1[q] * v
            s2 += K2[q] * v
            s3 += K3[q] * v
        x[i] = s0
        x[i + 1] = s1
        x[i + 2] = s2
        x[i + 3] = s3
        i += 4
    while i < n:
        Ki = K[i]
        s = 0.0
        for q in range(nr):
            s += Ki[q] * e[q]
        x[i] = s
        i += 1


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM, inline="always")
def _add3(po, aT, o, N, ja, jb, jc, da, db, dc, k):  # pragma: no cover - compiled
    """po += the first k (1-3) of aT[ja] da, aT[jb] db, aT[jc] dc on output o's rows: one pass over po."""
    a0 = aT[ja, o * N : (o + 1) * N]
    if k == 1:
        for r in range(N):
            po[r] += a0[r] * da
        return
    a1 = aT[jb, o * N : (o + 1) * N]
    if k == 2:
        for r in range(N):
            po[r] += a0[r] * da + a1[r] * db
        return
    a2 = aT[jc, o * N : (o + 1) * N]
    for r in range(N):
        po[r] += a0[r] * da + a1[r] * db + a2[r] * dc


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def move_update(pred, aT, anz, du, ny, N):  # pragma: no cover - compiled
    """pred += A du: the move du (nu,) on the output-major prediction (aT[j, o * N + i] = a[i, o, j]).

    A kernel of its own, on one output's contiguous rows at a time: written
    inside :func:`~dualarm.control._qp.qdmc_kernel` the loop ran scalar (12 us for the 6D pose's
    300 x 6 x 6 instead of 3.6 us, measured).  Per output, the inputs that
    move it (anz, du != 0) are added three at a time, one pass over the
    output's rows each (one pass per input before: 2.5-3.0 us instead of
    2.0 us for the pose, measured at load 4).
    """
    nu = du.shape[0]
    for o in range(ny):
        po = pred[o * N : (o + 1) * N]
        k = 0
        ja = jb = 0
        da = db = 0.0
        for j in range(nu):
            d = du[j]
            if d == 0.0 or not anz[j * ny + o]:
                continue
            if k == 0:
                ja, da = j, d
                k = 1
            elif k == 1:
                jb, db = j, d
                k = 2
            else:
                _add3(po, aT, o, N, ja, jb, j, da, db, d, 3)
                k = 0
        if k > 0:
            _add3(po, aT, o, N, ja, jb, jb, da, db, 0.0, k)


__all__ = ["gemv", "move_update", "sym_blocks", "update_dynamic"]

# update_dynamic calls the solver's kernels: a change there must recompile it
drop_stale(update_dynamic, __file__, ["control/_qp_solver.py", "control/_qp_factor.py"])
