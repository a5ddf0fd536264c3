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


#: header slots of a DMC workspace: N, ny, nu, P, soften (0/1), ring start
HEADER = 8


def workspace_layout(N: int, ny: int, nu: int, P: int) -> dict[str, slice]:
    """Offsets of the pieces of a DMC workspace (all float64, one flat array)."""
    PN = P * ny
    sizes = [
        ("hdr", HEADER),
        # y(k+1..k+N|k), output-major rings: y(k+1+i|k) of output o at o*N + (start + i) % N
        ("pred", ny * N),
        ("h", ny * N),  # shifted correction vector h_{min(i+1, N-1)}, output-major
        ("a", ny * nu * N),  # step response: a[(o * nu + j) * N + i]
        ("K1", nu * PN),  # first-move gain, row-major (nu, P*ny), time-major columns
        ("alpha", PN),  # alpha**i, time-major; unused when soften = 0
        ("e", ny),  # buf: e(k) | u(k) | du(k) | free y_P0 | err (time-major)
        ("u", nu),
        ("du", nu),
        ("free", PN),
        ("err", PN),
    ]
    out, o = {}, 0
    for name, n in sizes:
        out[name] = slice(o, o + n)
        o += n
    out["size"] = slice(0, o)
    return out


def dmc_workspace(a: np.ndarray, K1: np.ndarray, h: np.ndarray, alpha_pow: np.ndarray, P: int) -> np.ndarray:
    """A workspace for :func:`dmc_ws_step`: model a (N, ny, nu), gain K1 (nu, P*ny), h (N, ny), alpha**i (P*ny,) or empty."""
    N, ny, nu = a.shape
    lay = workspace_layout(N, ny, nu, P)
    ws = np.zeros(lay["size"].stop)
    ws[:6] = (N, ny, nu, P, 1.0 if alpha_pow.size else 0.0, 0.0)
    hs = np.asarray(h, dtype=float)[np.minimum(np.arange(1, N + 1), N - 1)]
    ws[lay["h"]] = hs.T.reshape(-1)
    ws[lay["a"]] = np.transpose(a, (1, 2, 0)).reshape(-1)
    ws[lay["K1"]] = np.asarray(K1, dtype=float).reshape(-1)
    if alpha_pow.size:
        ws[lay["alpha"]] = alpha_pow
    return ws


def workspace_prediction(ws: np.ndarray) -> np.ndarray:
    """The N-sample prediction of a workspace, time-major (N*ny,) as the NumPy path keeps it."""
    N, ny, nu, P = (int(v) for v in ws[:4])
    start = int(ws[5])
    rings = ws[workspace_layout(N, ny, nu, P)["pred"]].reshape(ny, N)
    return np.roll(rings, -start, axis=1).T.reshape(-1).copy()


@njit("int64(float64[::1], float64[:, ::1], float64[::1])", cache=True, nogil=True, boundscheck=False)
def dmc_ws_step(ws, w_in, y):  # pragma: no cover - compiled
    """One DMC sample on workspace ``ws``; reference ``w_in`` (P, ny), measurement ``y`` (ny,).

    Returns 0, or -1 (nothing changed) when the shapes do not match the
    workspace.  On return the buffer part of ``ws`` holds the correction e,
    the new command u and move du, the corrected free response y_P0 and the
    (softened) reference minus it.

    The prediction is a ring per output: the shift of eq. (10) only moves
    the ring's start, and correction and move are added in one pass.
    """
    N = int(ws[0])
    ny = int(ws[1])
    nu = int(ws[2])
    P = int(ws[3])
    soften = ws[4] != 0.0
    start = int(ws[5])
    PN = P * ny
    if y.shape[0] != ny or w_in.shape[0] != P or w_in.shape[1] != ny:
        return -1
    o_p = HEADER
    o_h = o_p + ny * N
    o_a = o_h + ny * N
    o_k = o_a + ny * nu * N
    o_al = o_k + nu * PN
    o_e = o_al + PN
    o_u = o_e + ny
    o_d = o_u + nu
    o_f = o_d + nu
    o_r = o_f + PN
    pred = ws[o_p:o_h]
    hs = ws[o_h:o_a]
    A = ws[o_a:o_k]
    K = ws[o_k:o_al]
    al = ws[o_al:o_e]
    e = ws[o_e:o_u]
    u = ws[o_u:o_d]
    du = ws[o_d:o_f]
    fr = ws[o_f:o_r]
    er = ws[o_r : o_r + PN]
    # shift: the ring starts one later; the held last value overwrites the old first
    new = start + 1 if start + 1 < N else 0
    last_old = start - 1 if start > 0 else N - 1
    for o in range(ny):
        b = o * N
        e[o] = y[o] - pred[b + start]  # e(k) = y(k) - y(k|k-1)
        pred[b + start] = pred[b + last_old]
    ws[5] = new
    # corrected free response over the prediction horizon, and the (softened) error
    for o in range(ny):
        eo = e[o]
        b = o * N
        e0 = 0.0
        if soften:
            e0 = (2.0 * w_in[0, o] - w_in[1, o] if P > 1 else w_in[0, o]) - y[o]
        n1 = min(P, N - new)  # logical 0..n1-1 sit at physical new.., the rest from 0
        for seg in range(2):
            i0 = 0 if seg == 0 else n1
            i1 = n1 if seg == 0 else P
            pv = pred[b + new : b + N] if seg == 0 else pred[b : b + N]
            for t in range(i1 - i0):
                i = i0 + t
                f = pv[t] + hs[b + i] * eo
                r = i * ny + o
                fr[r] = f
                er[r] = w_in[i, o] - al[r] * e0 - f
    for j in range(nu):
        # four partial sums: the reduction is not bound by one add's latency
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        row = j * PN
        n4 = PN - PN % 4
        for r in range(0, n4, 4):
            s0 += K[row + r] * er[r]
            s1 += K[row + r + 1] * er[r + 1]
            s2 += K[row + r + 2] * er[r + 2]
            s3 += K[row + r + 3] * er[r + 3]
        for r in range(n4, PN):
            s0 += K[row + r] * er[r]
        s = (s0 + s1) + (s2 + s3)
        du[j] = s
        u[j] += s
    # correction and the applied move over the whole ring, in two contiguous
    # runs; views indexed from 0 keep the loops free of index checks (vectorised)
    for o in range(ny):
        eo = e[o]
        b = o * N
        for seg in range(2):
            lo = new if seg == 0 else 0
            hi = N if seg == 0 else new
            lg = 0 if seg == 0 else N - new  # logical index of physical lo
            n = hi - lo
            dst = pred[b + lo : b + hi]
            hv = hs[b + lg : b + lg + n]
            if nu == 3:  # the usual Cartesian case: one fused pass
                d0, d1, d2 = du[0], du[1], du[2]
                ab = o * 3 * N + lg
                a0 = A[ab : ab + n]
                a1 = A[ab + N : ab + N + n]
                a2 = A[ab + 2 * N : ab + 2 * N + n]
                for t in range(n):
                    dst[t] += hv[t] * eo + a0[t] * d0 + a1[t] * d1 + a2[t] * d2
                continue
            for t in range(n):
                dst[t] += hv[t] * eo
            for j in range(nu):
                d = du[j]
                ab = (o * nu + j) * N + lg
                av = A[ab : ab + n]
                for t in range(n):
                    dst[t] += av[t] * d
    return 0
