"""A bank of Kalman filters for the master end's deviation: drift plus vibration, in the measurement's own time.

The motion model (per world axis, one filter per model i of the bank): the
deviation is ``z = p + x + noise``, with

* a smooth drift ``p``: an integrated random walk (``p' = v``, ``v'`` white
  noise of power spectral density ``q_drift``, m^2/s^3), the "nearly
  constant velocity" model (Bar-Shalom, Li & Kirubarajan, *Estimation with
  Applications to Tracking and Navigation*, Wiley 2001, sec. 6.2);
* a vibration ``x``: a harmonic oscillator at the model's fixed frequency
  ``f_i`` (the quadrature pair ``(x, y)`` turns by ``omega_i dt``), its
  amplitude and phase a random walk of PSD ``q_osc`` (m^2/s);
* measurement noise of variance ``R`` (the laser's ``noise_std``^2, floored at
  (1 um)^2 so that an ideal sensor still gives a well-posed filter).

The vibration's frequency is found online by multiple-model adaptive
estimation (MMAE: Magill, "Optimal adaptive estimation of sampled stochastic
processes", IEEE TAC 10(4), 1965; Bar-Shalom et al. sec. 11.6.2): ``M``
models with frequencies log-spaced over a band, each weighted by the
likelihood of its innovations (log domain, normalised to the best, floored
at exp(-50) so a model can come back); the estimate is the weighted mixture,
its variance includes the spread of the models' means.

Each measurement is folded in at the sample it was *acquired* (its latency
known), with ``dt`` the time since the previous one: a late, irregular or
dropped measurement is handled exactly.  The filters' covariances depend on
``dt`` only, not on the data, so one covariance per model serves the three
axes.  After each measurement the mixture is predicted (closed form per
model) from the acquisition to now and over the controller's horizon, once,
into a trajectory in the state array; :func:`traj_at` reads it.

Shrinkage toward the plan: the predicted deviation ``mu`` of mixture
variance ``var`` is used as ``mu * mu^2 / (mu^2 + var)`` (a Wiener-type gain
with ``mu^2`` as the signal's power), so a prediction too uncertain to help
falls back toward the plan (no tracking) instead of extrapolating into
trouble.  The variance is computed at the trajectory's two ends and
interpolated linearly between them.

Layout of the bank's block in the estimator's state (offsets from ``KB``)
and of its settings are given by the constants below; the arithmetic is
tested against a textbook matrix Kalman filter in the tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: the bank's block in the state array starts here: flag (1 = Kalman bank in use)
KB = 32
#: offsets in the block: has a measurement, its sample, trajectory's first sample, now, period (s), updates, models
K_HAS, K_J, K_BASE, K_NOW, K_T, K_UPD, K_M = 1, 2, 3, 4, 5, 6, 7
K_HEAD = 8
#: settings (offsets from the estimator's own 5): models, trajectory length, horizon (samples), R (m^2),
#: q_drift (m^2/s^3), q_osc (m^2/s), initial variances (position m^2, rate (m/s)^2, oscillator m^2), shrink (0/1),
#: weight below which a model is left out of the trajectory, then the models' angular frequencies (rad/s)
C0 = 5
C_M, C_L, C_H, C_R, C_QD, C_QO, C_P0, C_V0, C_O0, C_SHRINK, C_SKIP = range(11)
C_OMEGA = 11
#: workspace floats in the state (two 4x4 matrices)
SCRATCH = 32
#: floor of the log weights (relative to the best model)
LOGW_FLOOR = -50.0
#: floor of the measurement variance (m^2): (1 um)^2
R_FLOOR = 1e-12


def block_offsets(M: int, L: int) -> tuple[int, int, int, int, int]:
    """Offsets in the state of: covariances (M x 4 x 4), states (3 x M x 4), log weights (3 x M), trajectory (L x 3); and the size.

    Between the weights and the trajectory, SCRATCH floats of workspace (the
    kernels allocate nothing).
    """
    pb = KB + K_HEAD
    xb = pb + 16 * M
    wb = xb + 12 * M
    tb = wb + 3 * M + SCRATCH
    return pb, xb, wb, tb, tb + 3 * L


def bank_settings(freqs_hz, noise_std_m: float, q_drift: float, q_osc: float, horizon: int, every: int,
                  shrink: bool = True, skip_weight: float = 1e-6, p0=(1e-6, 1e-6, 1e-6), latency: int = 0) -> np.ndarray:
    """The bank's settings (appended to the estimator's): see ``C_*``.

    The trajectory starts at the last measurement's acquisition and spans
    ``latency + every + horizon + 2`` samples (a later sample predicts anew).
    """
    f = np.asarray(freqs_hz, dtype=float).reshape(-1)
    L = int(horizon) + int(every) + int(latency) + 2
    head = [f.size, L, int(horizon), max(float(noise_std_m) ** 2, R_FLOOR), q_drift, q_osc, p0[0], p0[1], p0[2],
            1.0 if shrink else 0.0, skip_weight]
    return np.concatenate([np.asarray(head, dtype=float), 2.0 * math.pi * f])


def bank_state(st_head: np.ndarray, M: int, L: int, period_s: float) -> np.ndarray:
    """The estimator's state ``st_head`` grown by a fresh bank's block."""
    st = np.zeros(block_offsets(M, L)[4])
    st[: st_head.size] = st_head
    st[KB] = 1.0
    st[KB + K_T] = period_s
    st[KB + K_M] = M
    return st


@njit(cache=True, nogil=True)
def bank_update(st, cfg, j, d):  # pragma: no cover - compiled
    """Fold the deviation ``d`` (3, m) acquired at sample ``j`` into every model of the bank."""
    M, L = int(cfg[C0 + C_M]), int(cfg[C0 + C_L])
    pb = KB + K_HEAD
    xb = pb + 16 * M
    wb = xb + 12 * M
    R = cfg[C0 + C_R]
    if st[KB + K_HAS] == 0.0:
        st[KB + K_HAS] = 1.0
        st[KB + K_J] = j
        for i in range(M):
            for a in range(16):
                st[pb + 16 * i + a] = 0.0
            st[pb + 16 * i + 0] = cfg[C0 + C_P0]
            st[pb + 16 * i + 5] = cfg[C0 + C_V0]
            st[pb + 16 * i + 10] = cfg[C0 + C_O0]
            st[pb + 16 * i + 15] = cfg[C0 + C_O0]
            for c in range(3):
                o = xb + 4 * (c * M + i)
                st[o] = d[c]
                st[o + 1] = 0.0
                st[o + 2] = 0.0
                st[o + 3] = 0.0
                st[wb + c * M + i] = 0.0
        st[KB + K_UPD] = 1.0
        return
    dt = max(j - st[KB + K_J], 0.0) * st[KB + K_T]
    qd, qo = cfg[C0 + C_QD], cfg[C0 + C_QO]
    F = wb + 3 * M  # workspace: F (4x4) then A = F P (4x4), row-major in st
    A = F + 16
    for i in range(M):
        w = cfg[C0 + C_OMEGA + i]
        co, si = math.cos(w * dt), math.sin(w * dt)
        for a in range(16):
            st[F + a] = 0.0
        st[F + 0] = 1.0
        st[F + 1] = dt
        st[F + 5] = 1.0
        st[F + 10] = co
        st[F + 11] = si
        st[F + 14] = -si
        st[F + 15] = co
        o = pb + 16 * i
        # A = F P
        for r in range(4):
            for cc in range(4):
                acc = 0.0
                for m in range(4):
                    acc += st[F + 4 * r + m] * st[o + 4 * m + cc]
                st[A + 4 * r + cc] = acc
        # P = A F^T + Q
        for r in range(4):
            for cc in range(4):
                acc = 0.0
                for m in range(4):
                    acc += st[A + 4 * r + m] * st[F + 4 * cc + m]
                st[o + 4 * r + cc] = acc
        st[o + 0] += qd * dt * dt * dt / 3.0
        st[o + 1] += qd * dt * dt / 2.0
        st[o + 4] += qd * dt * dt / 2.0
        st[o + 5] += qd * dt
        st[o + 10] += qo * dt
        st[o + 15] += qo * dt
        # H = [1, 0, 1, 0]: PH = P H^T, S = H P H^T + R, gain K = PH / S
        ph0 = st[o + 0] + st[o + 2]
        ph1 = st[o + 4] + st[o + 6]
        ph2 = st[o + 8] + st[o + 10]
        ph3 = st[o + 12] + st[o + 14]
        S = ph0 + ph2 + R
        k0, k1, k2, k3 = ph0 / S, ph1 / S, ph2 / S, ph3 / S
        # P = P - K (H P) (H P = PH^T, P symmetric)
        for r in range(4):
            kr = k0 if r == 0 else (k1 if r == 1 else (k2 if r == 2 else k3))
            st[o + 4 * r + 0] -= kr * ph0
            st[o + 4 * r + 1] -= kr * ph1
            st[o + 4 * r + 2] -= kr * ph2
            st[o + 4 * r + 3] -= kr * ph3
        lS = math.log(S)
        for c in range(3):
            ox = xb + 4 * (c * M + i)
            p = st[ox] + dt * st[ox + 1]
            v = st[ox + 1]
            x = co * st[ox + 2] + si * st[ox + 3]
            y = -si * st[ox + 2] + co * st[ox + 3]
            res = d[c] - (p + x)
            st[ox] = p + k0 * res
            st[ox + 1] = v + k1 * res
            st[ox + 2] = x + k2 * res
            st[ox + 3] = y + k3 * res
            st[wb + c * M + i] += -0.5 * (lS + res * res / S)
    for c in range(3):
        best = st[wb + c * M]
        for i in range(1, M):
            best = max(best, st[wb + c * M + i])
        for i in range(M):
            st[wb + c * M + i] = max(st[wb + c * M + i] - best, LOGW_FLOOR)
    st[KB + K_J] = j
    st[KB + K_UPD] += 1.0
    return


@njit(cache=True, nogil=True)
def mixture_at(st, cfg, tau, c):  # pragma: no cover - compiled
    """Mixture mean (m) and variance (m^2) of axis ``c``, ``tau`` seconds after the last measurement's acquisition (every model)."""
    M = int(cfg[C0 + C_M])
    pb = KB + K_HEAD
    xb = pb + 16 * M
    wb = xb + 12 * M
    qd, qo = cfg[C0 + C_QD], cfg[C0 + C_QO]
    wsum = 0.0
    for i in range(M):
        wsum += math.exp(st[wb + c * M + i])
    mean = 0.0
    second = 0.0
    for i in range(M):
        w = math.exp(st[wb + c * M + i]) / wsum
        om = cfg[C0 + C_OMEGA + i]
        co, si = math.cos(om * tau), math.sin(om * tau)
        ox = xb + 4 * (c * M + i)
        mu = st[ox] + tau * st[ox + 1] + co * st[ox + 2] + si * st[ox + 3]
        h0, h1, h2, h3 = 1.0, tau, co, si  # H F(tau)
        o = pb + 16 * i
        s = 0.0
        for r in range(4):
            hr = h0 if r == 0 else (h1 if r == 1 else (h2 if r == 2 else h3))
            s += hr * (h0 * st[o + 4 * r] + h1 * st[o + 4 * r + 1] + h2 * st[o + 4 * r + 2] + h3 * st[o + 4 * r + 3])
        s += qd * tau * tau * tau / 3.0 + qo * tau
        mean += w * mu
        second += w * (s + mu * mu)
    return mean, max(second - mean * mean, 0.0)


@njit(cache=True, nogil=True)
def bank_fill(st, cfg, base):  # pragma: no cover - compiled
    """The trajectory: the shrunk mixture mean (m) at samples ``base`` .. ``base + L - 1``, (L, 3) row-major."""
    M, L = int(cfg[C0 + C_M]), int(cfg[C0 + C_L])
    pb = KB + K_HEAD
    xb = pb + 16 * M
    wb = xb + 12 * M
    tb = wb + 3 * M + SCRATCH
    T = st[KB + K_T]
    tau0 = (base - st[KB + K_J]) * T
    skip = cfg[C0 + C_SKIP]
    for c in range(3):
        wsum = 0.0
        for i in range(M):
            wsum += math.exp(st[wb + c * M + i])
        pbar = 0.0
        vbar = 0.0
        for m in range(L):
            st[tb + 3 * m + c] = 0.0
        for i in range(M):
            w = math.exp(st[wb + c * M + i]) / wsum
            ox = xb + 4 * (c * M + i)
            pbar += w * st[ox]
            vbar += w * st[ox + 1]
            if w < skip:
                continue
            om = cfg[C0 + C_OMEGA + i]
            co, si = math.cos(om * tau0), math.sin(om * tau0)
            a = w * (co * st[ox + 2] + si * st[ox + 3])
            b = w * (-si * st[ox + 2] + co * st[ox + 3])
            c1, s1 = math.cos(om * T), math.sin(om * T)
            for m in range(L):
                st[tb + 3 * m + c] += a
                a, b = c1 * a + s1 * b, -s1 * a + c1 * b
        for m in range(L):
            st[tb + 3 * m + c] += pbar + vbar * (tau0 + m * T)
        if cfg[C0 + C_SHRINK] != 0.0:
            va = mixture_at(st, cfg, tau0, c)[1]
            vb = mixture_at(st, cfg, tau0 + (L - 1) * T, c)[1]
            for m in range(L):
                var = va + (vb - va) * m / (L - 1)
                mu = st[tb + 3 * m + c]
                den = mu * mu + var
                st[tb + 3 * m + c] = mu * mu * mu / den if den > 0.0 else 0.0
    st[KB + K_BASE] = base


@njit(cache=True, nogil=True)
def traj_at(st, h, out, o):  # pragma: no cover - compiled
    """out[o:o+3] = the trajectory ``h`` seconds (>= 0) after the current sample, linear between its samples, held at its ends."""
    T = st[KB + K_T]
    x = st[KB + K_NOW] - st[KB + K_BASE] + h / T
    # where the trajectory starts and its length follow from the bank's size and the state's
    tb = KB + K_HEAD + 31 * int(st[KB + K_M]) + SCRATCH
    L = (st.shape[0] - tb) // 3
    n_upd = st[KB + K_UPD]
    if n_upd == 0.0:
        for c in range(3):
            out[o + c] = 0.0
        return
    if x <= 0.0:
        i0, fr = 0, 0.0
    elif x >= L - 1:
        i0, fr = L - 2, 1.0
    else:
        i0 = int(x)
        fr = x - i0
    for c in range(3):
        out[o + c] = (1.0 - fr) * st[tb + 3 * i0 + c] + fr * st[tb + 3 * (i0 + 1) + c]
