"""Compiled per-sample kernels (numba), with the NumPy code in dmc.py as their reference.

``dmc_step_kernel`` does all of one unconstrained DMC sample in place: the
feedback correction and shift of the N-sample prediction, the reference
softening, the first move from the precomputed gain, and the prediction
update.  It is used when numba is importable; ``DMC(..., backend="numpy")``
forces the NumPy path, which the tests compare it with.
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

        return wrap(args[0]) if args and callable(args[0]) else wrap


@njit(cache=True, nogil=True, boundscheck=False)
def dmc_step_kernel(pred, a_flat, K1, h_flat, alpha_pow, buf, w_in, y):  # pragma: no cover - compiled
    """One DMC sample.  ``buf`` = [e (ny) | u (nu) | du (nu) | free (P*ny) | err (P*ny)].

    ``w_in`` is the reference (P*ny,), ``y`` the measurement (ny,);
    ``alpha_pow`` is empty when softening is off.  On return ``buf`` holds
    the correction e, the new command u and move du, the corrected free
    response y_P0 and the (softened) reference minus it.
    """
    ny = y.shape[0]
    nu = K1.shape[0]
    N = pred.shape[0] // ny
    PN = K1.shape[1]
    P = PN // ny
    soften = alpha_pow.shape[0] > 0
    o_u = ny
    o_d = o_u + nu
    o_f = o_d + nu
    o_e = o_f + PN
    for o in range(ny):
        buf[o] = y[o] - pred[o]  # e(k) = y(k) - y(k|k-1)
    # correction (eq. 10) and shift by one sample, last value held
    for i in range(N - 1):
        for o in range(ny):
            r = i * ny + o
            pred[r] = pred[r + ny] + h_flat[r + ny] * buf[o]
    for o in range(ny):
        r = (N - 1) * ny + o
        pred[r] = pred[r] + h_flat[r] * buf[o]
    for r in range(PN):
        w = w_in[r]
        if soften:
            o = r % ny
            w_now = 2.0 * w_in[o] - w_in[ny + o] if P > 1 else w_in[o]
            w -= alpha_pow[r] * (w_now - y[o])
        buf[o_f + r] = pred[r]
        buf[o_e + r] = w - pred[r]
    for j in range(nu):
        s = 0.0
        for r in range(PN):
            s += K1[j, r] * buf[o_e + r]
        buf[o_d + j] = s
        buf[o_u + j] += s
    for r in range(N * ny):
        s = 0.0
        for j in range(nu):
            s += a_flat[r, j] * buf[o_d + j]
        pred[r] += s

