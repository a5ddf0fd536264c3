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
def update_dynamic(L, V, IW, lo, hi, sig, scratch, HB, Gm, g_lim, ms):  # pragma: no cover - compiled
    """The rows ``|G du(k+i)| <= g`` of one block after G changed: their normalisation and bounds.

    Row ``ms + i * nc + r`` is row r of G (``Gm``, (nc, nu)) on move i, limit
    ``g_lim[r]``.  Their values are G's own, read from there by
    :func:`~dualarm.control._qp_factor._row_values_split`, ``_gram`` and
    ``_dynamic_row``; their sparse entries (cval) are not used.

    The working set (L, V, IW as in :func:`~dualarm.control._qp_solver.dual_solve`)
    first loses its dynamic rows (the factor of the others does not change);
    the solve adds back those that bind, forming their H^-1 rows and Gram
    entries then.  Cost: nu^2 + nu per row, from ``HB`` (nu, nu, moves):
    H^-1's diagonal blocks, move-last so that the loops over the moves are
    contiguous.  ``scratch``: 2 * moves floats.
    """
    m = lo.shape[0]
    nu, _, ncm = HB.shape
    nc = Gm.shape[0]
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
    acc = scratch[:ncm]
    tmp = scratch[ncm : 2 * ncm]
    for r in range(nc):
        g = Gm[r]
        # nn_i = g' H^-1_ii g for every move i at once (the loops over the moves are contiguous)
        for i in range(ncm):
            acc[i] = 0.0
        for j in range(nu):
            for i in range(ncm):
                tmp[i] = 0.0
            for l in range(nu):
                gl_ = g[l]
                Hjl = HB[j, l]
                for i in range(ncm):
                    tmp[i] += Hjl[i] * gl_
            gj = g[j]
            for i in range(ncm):
                acc[i] += gj * tmp[i]
        for i in range(ncm):  # 1 / sqrt(nn), 0 for a zero row (it constrains nothing), over contiguous moves
            nn = acc[i]
            acc[i] = 1.0 / math.sqrt(nn) if nn > 1e-300 else 0.0
        lim = g_lim[r]
        for i in range(ncm):
            d = ms + i * nc + r
            sg = acc[i]
            sig[d] = sg
            if sg > 0.0:
                lo[d] = -lim * sg
                hi[d] = lim * sg
            else:
                lo[d] = -INF
                hi[d] = INF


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


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy", fastmath=_FM)
def move_update(pred, aT, anz, du, ny, N):  # pragma: no cover - compiled
    """pred += A du: the move du (nu,) on the output-major prediction (aT[j, o * N + i] = a[i, o, j]).

    A kernel of its own, on one output's contiguous rows at a time: written
    inside :func:`~dualarm.control._qp.qdmc_kernel` the loop ran scalar (12 us for the 6D pose's
    300 x 6 x 6 instead of 3.6 us, measured).
    """
    for j in range(du.shape[0]):
        d = du[j]
        if d != 0.0:
            aj = aT[j]
            for o in range(ny):
                if anz[j * ny + o]:
                    po = pred[o * N : (o + 1) * N]
                    ao = aj[o * N : (o + 1) * N]
                    for r in range(N):
                        po[r] += ao[r] * d


__all__ = ["gemv", "move_update", "update_dynamic"]

# update_dynamic calls the solver's kernels: a change there must recompile it
drop_stale(update_dynamic, __file__, ["control/_qp_solver.py", "control/_qp_factor.py"])
