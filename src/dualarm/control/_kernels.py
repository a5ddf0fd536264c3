"""Compiled per-sample kernels (numba), with the NumPy code in dmc.py as their reference.

``dmc_ws_step`` does all of one unconstrained DMC sample in place on one
flat workspace array (see :func:`dmc_workspace`): the feedback correction and
shift of the N-sample prediction, the reference softening, the first move
from the precomputed gain, and the prediction update.  One array instead of
eight halves numba's per-call argument handling, and the prediction is kept
output-major (``pred[o * N + i]``) so that shift, correction and update are
contiguous loops the compiler vectorises.  The kernel is also called from
inside the compiled closed loop (:mod:`dualarm.sim._fast_loop`).

It is used when numba is importable; ``DMC(..., backend="numpy")`` forces the
NumPy path, which the tests compare it with.
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a pinned dependency; this is the safety net
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        def wrap(f):
            return f

        return wrap(args[0]) if args and callable(args[0]) and not isinstance(args[0], (list, str)) else wrap


#: header slots of a DMC workspace: N, ny, nu, P, soften (0/1), ring start, h all ones (0/1), move limit (0/1)
HEADER = 8
#: :func:`dmc_ws_step`'s status: done, shapes or workspace not matching, a measurement or reference not finite
STEP_OK, STEP_BAD_SHAPE, STEP_NON_FINITE = 0, -1, -2


def workspace_layout(N: int, ny: int, nu: int, P: int) -> dict[str, slice]:
    """Offsets of the pieces of a DMC workspace (all float64, one flat array)."""
    PN = P * ny
    sizes = [
        ("hdr", HEADER),
        # y(k+1..k+N|k), output-major rings: y(k+1+i|k) of output o at o*N + (start + i) % N
        ("pred", ny * N),
        # shifted correction vector h_{min(i+1, N-1)}, output-major, stored twice over
        # (o*2N + i and o*2N + N + i): a ring's start at any place is one contiguous run
        ("h", ny * 2 * N),
        ("a", ny * nu * 2 * N),  # step response, twice over the same way: a[(o * nu + j) * 2N + i]
        ("amask", ny * nu),  # 1 where the (o, j) step response is not identically zero
        ("K1", nu * PN),  # first-move gain, output-major columns: K1[j, i*ny + o] at j*PN + o*P + i
        ("kmask", nu * ny),  # 1 where the (j, o) block of K1 is not identically zero
        ("alpha", PN),  # alpha**i, output-major; unused when soften = 0
        ("e", ny),  # buf: e(k) | u(k) | du(k) | free y_P0 | err (output-major)
        ("u", nu),
        ("du", nu),
        ("free", PN),
        ("err", PN),
        ("du_max", nu),  # the move limit per input (|du| <= du_max); unused when the header's move-limit slot is 0
    ]
    out, o = {}, 0
    for name, n in sizes:
        out[name] = slice(o, o + n)
        o += n
    out["size"] = slice(0, o)
    return out


def dmc_workspace(a: np.ndarray, K1: np.ndarray, h: np.ndarray, alpha_pow: np.ndarray, P: int, du_max=None) -> np.ndarray:
    """A workspace for :func:`dmc_ws_step`: model a (N, ny, nu), gain K1 (nu, P*ny), h (N, ny), alpha**i (P*ny,) or empty,
    the move limit du_max (nu,) or None.

    Blocks of the model and the gain that are exactly zero (decoupled axes)
    are marked, and the kernel skips them.
    """
    N, ny, nu = a.shape
    lay = workspace_layout(N, ny, nu, P)
    ws = np.zeros(lay["size"].stop)
    h = np.asarray(h, dtype=float)
    ws[:7] = (N, ny, nu, P, 1.0 if alpha_pow.size else 0.0, 0.0, 1.0 if np.all(h == 1.0) else 0.0)
    hs = h[np.minimum(np.arange(1, N + 1), N - 1)]
    ws[lay["h"]] = np.concatenate([hs.T, hs.T], axis=1).reshape(-1)
    at = np.transpose(a, (1, 2, 0))  # (ny, nu, N)
    ws[lay["a"]] = np.concatenate([at, at], axis=2).reshape(-1)
    ws[lay["amask"]] = np.any(a != 0.0, axis=0).reshape(-1)
    K1o = np.asarray(K1, dtype=float).reshape(nu, P, ny).transpose(0, 2, 1)  # (nu, ny, P)
    ws[lay["K1"]] = K1o.reshape(-1)
    ws[lay["kmask"]] = np.any(K1o != 0.0, axis=2).reshape(-1)
    if alpha_pow.size:
        ws[lay["alpha"]] = np.asarray(alpha_pow, dtype=float).reshape(P, ny).T.reshape(-1)
    if du_max is not None:
        ws[7] = 1.0
        ws[lay["du_max"]] = np.asarray(du_max, dtype=float)
    return ws


def time_major(v: np.ndarray, P: int, ny: int) -> np.ndarray:
    """An output-major horizon vector of the workspace (o*P + i) as the time-major (i*ny + o) one."""
    return np.ascontiguousarray(v.reshape(ny, P).T).reshape(-1)


@njit("int64(float64[::1], float64[:, ::1], float64[::1])", cache=True, nogil=True, boundscheck=False)
def dmc_ws_step(ws, w_in, y):  # pragma: no cover - compiled
    """One DMC sample on workspace ``ws``; reference ``w_in`` (P, ny), measurement ``y`` (ny,).

    Returns 0 (STEP_OK); -1 (STEP_BAD_SHAPE) when the shapes do not match
    the workspace or the workspace does not match its header; -2
    (STEP_NON_FINITE) when ``y`` or ``w_in`` holds a NaN or inf.  Nothing is
    changed unless it returns 0.  On return the buffer part of ``ws`` holds the correction e,
    the new command u and move du, the corrected free response y_P0 and the
    (softened) reference minus it (both output-major).

    The prediction is a ring per output: the shift of eq. (10) only moves
    the ring's start, and correction and move are added in one pass.
    """
    N = int(ws[0])
    ny = int(ws[1])
    nu = int(ws[2])
    P = int(ws[3])
    soften = ws[4] != 0.0
    start = int(ws[5])
    h_ones = ws[6] != 0.0
    limited = ws[7] != 0.0
    PN = P * ny
    if y.shape[0] != ny or w_in.shape[0] != P or w_in.shape[1] != ny:
        return -1
    if N < 1 or ny < 1 or nu < 1 or P < 1 or P > N or start < 0 or start >= N:
        return -1
    if HEADER + 3 * ny * N + 2 * ny * nu * N + 2 * nu * ny + nu * PN + 3 * PN + ny + 3 * nu > ws.shape[0]:
        return -1  # not a workspace of workspace_layout
    o_p = HEADER
    o_h = o_p + ny * N
    N2 = 2 * N
    o_a = o_h + ny * N2
    o_am = o_a + ny * nu * N2
    o_k = o_am + ny * nu
    o_km = o_k + nu * PN
    o_al = o_km + nu * ny
    o_e = o_al + PN
    o_u = o_e + ny
    o_d = o_u + nu
    o_f = o_d + nu
    o_r = o_f + PN
    pred = ws[o_p:o_h]
    hs = ws[o_h:o_a]
    A = ws[o_a:o_am]
    amask = ws[o_am:o_k]
    K = ws[o_k:o_km]
    kmask = ws[o_km:o_al]
    al = ws[o_al:o_e]
    e = ws[o_e:o_u]
    u = ws[o_u:o_d]
    du = ws[o_d:o_f]
    fr = ws[o_f:o_r]
    er = ws[o_r : o_r + PN]
    lim = ws[o_r + PN : o_r + PN + nu]
    # a NaN or inf is refused before anything changes (x - x is 0 only for finite x); the flat
    # iterator makes one vectorised pass, where a reshape alone cost 0.1 us (measured)
    bad = False
    for o in range(ny):
        bad |= (y[o] - y[o]) != 0.0
    for v in w_in.flat:
        bad |= (v - v) != 0.0
    if bad:
        return -2
    # shift: the ring starts one later; the held last value overwrites the old first
    new = start + 1 if start + 1 < N else 0
    last_old = start - 1 if start > 0 else N - 1
    for o in range(ny):
        b = o * N
        e[o] = y[o] - pred[b + start]  # e(k) = y(k) - y(k|k-1)
        pred[b + start] = pred[b + last_old]
    ws[5] = new
    # corrected free response over the prediction horizon, and the (softened) error
    n1 = min(P, N - new)  # logical 0..n1-1 sit at physical new.., the rest from 0
    for o in range(ny):
        eo = e[o]
        b = o * N
        e0 = 0.0
        if soften:
            e0 = (2.0 * w_in[0, o] - w_in[1, o] if P > 1 else w_in[0, o]) - y[o]
        fo = fr[o * P : o * P + P]
        eo_v = er[o * P : o * P + P]
        ao = al[o * P : o * P + P]
        ho = hs[o * N2 : o * N2 + P]
        for seg in range(2):
            i0 = 0 if seg == 0 else n1
            m = n1 if seg == 0 else P - n1
            pv = pred[b + new : b + new + m] if seg == 0 else pred[b : b + m]
            fv = fo[i0 : i0 + m]
            ev = eo_v[i0 : i0 + m]
            av = ao[i0 : i0 + m]
            hv = ho[i0 : i0 + m]
            for t in range(m):
                f = pv[t] + (eo if h_ones else hv[t] * eo)
                fv[t] = f
                ev[t] = w_in[i0 + t, o] - av[t] * e0 - f
    # the first move: du = K1 err over the blocks that are not zero
    for j in range(nu):
        s = 0.0
        for o in range(ny):
            if kmask[j * ny + o] == 0.0:
                continue
            kv = K[j * PN + o * P : j * PN + o * P + P]
            ev = er[o * P : o * P + P]
            # four partial sums: the reduction is not bound by one add's latency
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            n4 = P - P % 4
            for t in range(0, n4, 4):
                s0 += kv[t] * ev[t]
                s1 += kv[t + 1] * ev[t + 1]
                s2 += kv[t + 2] * ev[t + 2]
                s3 += kv[t + 3] * ev[t + 3]
            for t in range(n4, P):
                s0 += kv[t] * ev[t]
            s += (s0 + s1) + (s2 + s3)
        if limited:  # the move limit: the clipped move is the one applied and predicted
            if s > lim[j]:
                s = lim[j]
            elif s < -lim[j]:
                s = -lim[j]
        du[j] = s
        u[j] += s
    # correction and the applied move over the whole ring in one contiguous run:
    # physical p holds logical (p - new) mod N, i.e. index p + N - new of the doubled
    # h and a; views indexed from 0 keep the loops free of index checks (vectorised)
    off = N - new
    for o in range(ny):
        eo = e[o]
        dst = pred[o * N : o * N + N]
        hv = hs[o * N2 + off : o * N2 + off + N]
        n_nz = 0
        j_nz = 0
        for j in range(nu):
            if amask[o * nu + j] != 0.0:
                n_nz += 1
                j_nz = j
        if n_nz == 1:  # decoupled axes: one input drives this output
            d = du[j_nz]
            ab = (o * nu + j_nz) * N2 + off
            av = A[ab : ab + N]
            if h_ones:
                for t in range(N):
                    dst[t] += eo + av[t] * d
            else:
                for t in range(N):
                    dst[t] += hv[t] * eo + av[t] * d
            continue
        if nu == 3 and n_nz == 3:  # the usual coupled Cartesian case: one fused pass
            d0, d1, d2 = du[0], du[1], du[2]
            ab = o * 3 * N2 + off
            a0 = A[ab : ab + N]
            a1 = A[ab + N2 : ab + N2 + N]
            a2 = A[ab + 2 * N2 : ab + 2 * N2 + N]
            for t in range(N):
                dst[t] += hv[t] * eo + a0[t] * d0 + a1[t] * d1 + a2[t] * d2
            continue
        for t in range(N):
            dst[t] += hv[t] * eo
        for j in range(nu):
            if amask[o * nu + j] == 0.0:
                continue
            d = du[j]
            ab = (o * nu + j) * N2 + off
            av = A[ab : ab + N]
            for t in range(N):
                dst[t] += av[t] * d
    return 0
