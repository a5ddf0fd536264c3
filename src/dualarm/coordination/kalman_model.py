"""The Kalman bank's layout, settings and arithmetic of one model: the state array's block, one filter's step, the spectrum that starts the two-oscillator models.

See :mod:`dualarm.coordination.kalman` for the motion model and the
references; the bank's kernels there call these.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: the bank's block in the state array starts here: flag (1 = Kalman bank in use)
KB = 32
#: offsets in the block: has a measurement, its sample, trajectory's first sample, now, period (s), updates,
#: one-oscillator models (M), two-oscillator models on (0/1), sample they were last started at, trajectory's offset
#: in the state, first measurement's sample, the two tones' angular frequencies (rad/s) they were started for
K_HAS, K_J, K_BASE, K_NOW, K_T, K_UPD, K_M, K_ON, K_SEED, K_TB, K_J0, K_W1, K_W2 = 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13
#: the realised forecast errors (see C_LEAD): their weight, then the faded sums of squares (m^2) of the bank's and of
#: the plan's, each per axis
K_EW, K_E = 14, 15
#: the trajectory's length L (samples): the block need not end the state array (the orientation's bank follows it)
K_L = 21
#: the plan's own weight for its faded squares (its errors are the measurements themselves, from the first on)
K_EPW = 22
K_HEAD = 23
#: per model (2 M of them, MSZ floats each): covariance 6x6 (row-major; the first 4x4 for a one-oscillator model),
#: gain (6), S, log S, steady (0/1), dt of the last full update (s), in the set (0/1), the oscillators' cos/sin over
#: that dt (4), cos/sin over one period (4), their angular frequencies (rad/s, 2)
MP, MK, MS, MLS, MSTEADY, MDT, MACT, MCS, MCT, MW = 0, 36, 42, 43, 44, 45, 46, 48, 52, 56
MSZ = 58
#: two-oscillator models
NP = 9
#: settings (offsets from the estimator's own 5): models per stage, trajectory length, horizon (samples), R (m^2),
#: q_drift (m^2/s^3), q_osc (m^2/s), initial variances (position m^2, rate (m/s)^2, oscillator m^2), shrink (0/1),
#: oscillator amplitude (m) and model weight below which they are left out of the trajectory, steady-state
#: tolerance (0: never), the spectrum's time constant (s; 0: no two-oscillator models), second peak ratio, spread
#: of the two-oscillator models' frequencies, the lead (samples) and fading time (s) of the realised forecast errors,
#: then the models' angular frequencies (rad/s)
C0 = 5
C_M, C_L, C_H, C_R, C_QD, C_QO, C_P0, C_V0, C_O0, C_SHRINK, C_SKIP, C_WSKIP, C_SSTOL, C_SPEC, C_RATIO, C_SPREAD, C_LEAD, C_ETC = range(18)
C_OMEGA = 18
#: floor of the log weights (relative to the best model), and its exp
LOGW_FLOOR = -50.0
EXP_FLOOR = math.exp(LOGW_FLOOR)
#: floor of the measurement variance (m^2): (1 um)^2
R_FLOOR = 1e-12
#: defaults: oscillator amplitude (m) and weight left out of the trajectory, steady-state tolerance, spectrum's time
#: constant (s), second peak ratio, spread; a second peak must also be this many times the noise's level in its bin
AMP_SKIP, WEIGHT_SKIP, SS_TOL, SPECTRUM_TC, PEAK_RATIO, SPREAD = 1e-9, 1e-9, 1e-8, 0.2, 0.2, 0.02
PEAK_SNR = 10.0
#: fading time (s) of the realised forecast errors
ERROR_TC = 0.08
#: ... and at least this many measurements
ERROR_N = 40.0
#: the realised errors weigh the forecasts from this many measurements on (fully from three times as many)
ERROR_MIN = 20.0
#: the peaks are looked at every CHECK_S seconds, after WARMUP spectrum time constants of data (the start's side lobes e^-3)
CHECK_S, WARMUP = 0.1, 3.0


def scratch_size(M: int) -> int:
    """Workspace floats: F's rows (12), F P (36), the previous covariance (36), P H' (6), the oscillators ((M + 2 NP) x 4),
    then the weights' cache (:func:`cache_offset`: valid flag, 3 x (M + NP) weights, the mixture's 3 means and 3 variances)."""
    return 96 + 4 * (M + 2 * NP) + 7 + 3 * (M + NP)


def block_offsets(M: int, L: int) -> tuple[int, int, int, int, int, int]:
    """Offsets in the state of: models ((M + NP) x MSZ), states (3 x (M + NP) x 6), log weights (3 x (M + NP)), spectrum
    (3 x M complex), trajectory (L x 3); and the size.

    Between the spectrum and the trajectory, the past forecasts (L x 4: the
    sample forecast, the mean per axis), :func:`scratch_size`
    floats of workspace (the kernels allocate nothing) and the models'
    oscillator tables (:func:`table_offset`).
    """
    MT = M + NP
    pb = KB + K_HEAD
    xb = pb + MSZ * MT
    wb = xb + 18 * MT
    sp = wb + 3 * MT
    tb = sp + 6 * M + 4 * L + scratch_size(M) + 4 * L * MT
    return pb, xb, wb, sp, tb, tb + 3 * L


@njit(cache=True, nogil=True, inline="always")
def _layout(cfg):  # pragma: no cover - compiled
    """Offsets of the models, states, log weights, spectrum and workspace (see block_offsets)."""
    M, L = int(cfg[C0 + C_M]), int(cfg[C0 + C_L])
    MT = M + NP
    pb = KB + K_HEAD
    xb = pb + MSZ * MT
    wb = xb + 18 * MT
    sp = wb + 3 * MT
    return pb, xb, wb, sp, sp + 6 * M + 4 * L


@njit(cache=True, nogil=True, inline="always")
def cache_offset(cfg):  # pragma: no cover - compiled
    """Offset of the weights' cache in the workspace: 1 while the weights there are those of the last update (bank_update clears it)."""
    M = int(cfg[C0 + C_M])
    return _layout(cfg)[4] + 96 + 4 * (M + 2 * NP)


@njit(cache=True, nogil=True, inline="always")
def table_offset(cfg, m):  # pragma: no cover - compiled
    """Offset of model m's oscillator table, 4 L floats: cos and sin of its first oscillator's angle i omega T at the
    trajectory's samples i = 0 .. L - 1, then its second's (a one-oscillator model's second is cos 0, sin 0)."""
    M, L = int(cfg[C0 + C_M]), int(cfg[C0 + C_L])
    return cache_offset(cfg) + 7 + 3 * (M + NP) + 4 * L * m


def bank_settings(freqs_hz, noise_std_m: float, q_drift: float, q_osc: float, horizon: int, every: int,
                  shrink: bool = True, skip_weight: float = WEIGHT_SKIP, p0=(1e-6, 1e-6, 1e-6), latency: int = 0,
                  amp_skip_m: float = AMP_SKIP, ss_tol: float = SS_TOL, spectrum_tc_s: float = SPECTRUM_TC,
                  peak_ratio: float = PEAK_RATIO, spread: float = SPREAD, error_tc_s: float = ERROR_TC) -> np.ndarray:
    """The bank's settings (appended to the estimator's): see ``C_*``.

    The trajectory starts at the last measurement's acquisition and spans
    ``latency + every + horizon + 2`` samples (a later sample predicts anew).
    The realised forecast errors are taken at ``latency + horizon / 2`` (a
    multiple of ``every``, so that a measurement falls there).
    """
    f = np.asarray(freqs_hz, dtype=float).reshape(-1)
    L = int(horizon) + int(every) + int(latency) + 2
    head = [f.size, L, int(horizon), max(float(noise_std_m) ** 2, R_FLOOR), q_drift, q_osc, p0[0], p0[1], p0[2],
            1.0 if shrink else 0.0, amp_skip_m, skip_weight, ss_tol, spectrum_tc_s, peak_ratio, spread,
            int(every) * max(1, round((int(latency) + int(horizon) / 2) / int(every))), error_tc_s]
    return np.concatenate([np.asarray(head, dtype=float), 2.0 * math.pi * f])


def bank_state(st_head: np.ndarray, M: int, L: int, period_s: float) -> np.ndarray:
    """The estimator's state ``st_head`` grown by a fresh bank's block."""
    offs = block_offsets(M, L)
    st = np.zeros(offs[5])
    st[: st_head.size] = st_head
    st[KB] = 1.0
    st[KB + K_T] = period_s
    st[KB + K_M] = M
    st[KB + K_TB] = offs[4]
    st[KB + K_L] = L
    return st


@njit(cache=True, nogil=True, inline="always")
def _omegas(st, cfg, m):  # pragma: no cover - compiled
    """Number of states and the oscillators' angular frequencies (rad/s) of model m."""
    if m < int(cfg[C0 + C_M]):
        return 4, cfg[C0 + C_OMEGA + m], 0.0
    o = KB + K_HEAD + MSZ * m
    return 6, st[o + MW], st[o + MW + 1]


@njit(cache=True, nogil=True)
def _start_model(st, cfg, o, n, wa, wb):  # pragma: no cover - compiled
    """Model block at ``o``: in the set, not steady, its frequencies and their cos/sin over one period."""
    T = st[KB + K_T]
    st[o + MACT] = 1.0
    st[o + MSTEADY] = 0.0
    st[o + MDT] = -1.0
    st[o + MW] = wa
    st[o + MW + 1] = wb
    st[o + MCT] = math.cos(wa * T)
    st[o + MCT + 1] = math.sin(wa * T)
    st[o + MCT + 2] = math.cos(wb * T)
    st[o + MCT + 3] = math.sin(wb * T)
    L = int(cfg[C0 + C_L])
    tab = table_offset(cfg, (o - KB - K_HEAD) // MSZ)
    for i in range(L):
        t = i * T
        st[tab + i], st[tab + L + i] = math.cos(wa * t), math.sin(wa * t)
        st[tab + 2 * L + i], st[tab + 3 * L + i] = math.cos(wb * t), math.sin(wb * t)


@njit(cache=True, nogil=True, inline="always")
def _store_update(st, o, S, steady, dt, ca, sa, cb, sb):  # pragma: no cover - compiled
    """What every covariance update of the model block at ``o`` keeps besides P and K: S, log S, steady, dt, cos/sin."""
    st[o + MS] = S
    st[o + MLS] = math.log(S)
    st[o + MSTEADY] = 1.0 if steady else 0.0
    st[o + MDT] = dt
    st[o + MCS], st[o + MCS + 1], st[o + MCS + 2], st[o + MCS + 3] = ca, sa, cb, sb


@njit(cache=True, nogil=True)
def _full_update4(st, cfg, o, dt, ca, sa, cb, sb):  # pragma: no cover - compiled
    """:func:`_full_update` of a one-oscillator model (4 states), in registers: the same operations in the same order
    (the products by F's ones and zeros left out are exact), so the same numbers to the bit."""
    P00, P01, P02, P03 = st[o], st[o + 1], st[o + 2], st[o + 3]
    P10, P11, P12, P13 = st[o + 6], st[o + 7], st[o + 8], st[o + 9]
    P20, P21, P22, P23 = st[o + 12], st[o + 13], st[o + 14], st[o + 15]
    P30, P31, P32, P33 = st[o + 18], st[o + 19], st[o + 20], st[o + 21]
    # A = F P: row 0 = P0 + dt P1, row 1 = P1, rows 2-3 the rotation of rows 2-3
    A00, A01, A02, A03 = P00 + dt * P10, P01 + dt * P11, P02 + dt * P12, P03 + dt * P13
    A20, A21, A22, A23 = ca * P20 + sa * P30, ca * P21 + sa * P31, ca * P22 + sa * P32, ca * P23 + sa * P33
    A30, A31, A32, A33 = -sa * P20 + ca * P30, -sa * P21 + ca * P31, -sa * P22 + ca * P32, -sa * P23 + ca * P33
    # P = A F' + Q
    qd, qo = cfg[C0 + C_QD], cfg[C0 + C_QO]
    P00, P01, P02, P03 = A00 + A01 * dt + qd * dt * dt * dt / 3.0, A01 + qd * dt * dt / 2.0, A02 * ca + A03 * sa, A02 * -sa + A03 * ca
    P10, P11, P12, P13 = P10 + P11 * dt + qd * dt * dt / 2.0, P11 + qd * dt, P12 * ca + P13 * sa, P12 * -sa + P13 * ca
    P20, P21, P22, P23 = A20 + A21 * dt, A21, A22 * ca + A23 * sa + qo * dt, A22 * -sa + A23 * ca
    P30, P31, P32, P33 = A30 + A31 * dt, A31, A32 * ca + A33 * sa, A32 * -sa + A33 * ca + qo * dt
    # H = [1, 0, 1, 0]
    h0, h1, h2, h3 = P00 + P02, P10 + P12, P20 + P22, P30 + P32
    S = cfg[C0 + C_R] + h0 + h2
    tol = cfg[C0 + C_SSTOL]
    steady = tol > 0.0 and dt == st[o + MDT] and abs(S - st[o + MS]) <= tol * S
    k0, k1, k2, k3 = h0 / S, h1 / S, h2 / S, h3 / S
    if (abs(k0 - st[o + MK]) > tol * abs(k0) or abs(k1 - st[o + MK + 1]) > tol * abs(k1) or abs(k2 - st[o + MK + 2]) > tol * abs(k2)
            or abs(k3 - st[o + MK + 3]) > tol * abs(k3)):
        steady = False
    st[o + MK], st[o + MK + 1], st[o + MK + 2], st[o + MK + 3] = k0, k1, k2, k3
    st[o], st[o + 1], st[o + 2], st[o + 3] = P00 - k0 * h0, P01 - k0 * h1, P02 - k0 * h2, P03 - k0 * h3
    st[o + 6], st[o + 7], st[o + 8], st[o + 9] = P10 - k1 * h0, P11 - k1 * h1, P12 - k1 * h2, P13 - k1 * h3
    st[o + 12], st[o + 13], st[o + 14], st[o + 15] = P20 - k2 * h0, P21 - k2 * h1, P22 - k2 * h2, P23 - k2 * h3
    st[o + 18], st[o + 19], st[o + 20], st[o + 21] = P30 - k3 * h0, P31 - k3 * h1, P32 - k3 * h2, P33 - k3 * h3
    _store_update(st, o, S, steady, dt, ca, sa, cb, sb)


@njit(cache=True, nogil=True)
def _full_update6(st, cfg, o, dt, ca, sa, cb, sb):  # pragma: no cover - compiled
    """:func:`_full_update` of a two-oscillator model (6 states), in registers: the same operations in the same order
    (the products by F's ones and zeros left out are exact), so the same numbers to the bit."""
    P00, P01, P02, P03, P04, P05 = st[o + 0], st[o + 1], st[o + 2], st[o + 3], st[o + 4], st[o + 5]
    P10, P11, P12, P13, P14, P15 = st[o + 6], st[o + 7], st[o + 8], st[o + 9], st[o + 10], st[o + 11]
    P20, P21, P22, P23, P24, P25 = st[o + 12], st[o + 13], st[o + 14], st[o + 15], st[o + 16], st[o + 17]
    P30, P31, P32, P33, P34, P35 = st[o + 18], st[o + 19], st[o + 20], st[o + 21], st[o + 22], st[o + 23]
    P40, P41, P42, P43, P44, P45 = st[o + 24], st[o + 25], st[o + 26], st[o + 27], st[o + 28], st[o + 29]
    P50, P51, P52, P53, P54, P55 = st[o + 30], st[o + 31], st[o + 32], st[o + 33], st[o + 34], st[o + 35]
    A00, A01, A02, A03, A04, A05 = P00 + dt * P10, P01 + dt * P11, P02 + dt * P12, P03 + dt * P13, P04 + dt * P14, P05 + dt * P15
    A10, A11, A12, A13, A14, A15 = P10, P11, P12, P13, P14, P15
    A20, A21, A22, A23, A24, A25 = ca * P20 + sa * P30, ca * P21 + sa * P31, ca * P22 + sa * P32, ca * P23 + sa * P33, ca * P24 + sa * P34, ca * P25 + sa * P35
    A30, A31, A32, A33, A34, A35 = -sa * P20 + ca * P30, -sa * P21 + ca * P31, -sa * P22 + ca * P32, -sa * P23 + ca * P33, -sa * P24 + ca * P34, -sa * P25 + ca * P35
    A40, A41, A42, A43, A44, A45 = cb * P40 + sb * P50, cb * P41 + sb * P51, cb * P42 + sb * P52, cb * P43 + sb * P53, cb * P44 + sb * P54, cb * P45 + sb * P55
    A50, A51, A52, A53, A54, A55 = -sb * P40 + cb * P50, -sb * P41 + cb * P51, -sb * P42 + cb * P52, -sb * P43 + cb * P53, -sb * P44 + cb * P54, -sb * P45 + cb * P55
    qd, qo = cfg[C0 + C_QD], cfg[C0 + C_QO]
    P00, P01, P02, P03, P04, P05 = A00 + A01 * dt + qd * dt * dt * dt / 3.0, A01 + qd * dt * dt / 2.0, A02 * ca + A03 * sa, A02 * -sa + A03 * ca, A04 * cb + A05 * sb, A04 * -sb + A05 * cb
    P10, P11, P12, P13, P14, P15 = A10 + A11 * dt + qd * dt * dt / 2.0, A11 + qd * dt, A12 * ca + A13 * sa, A12 * -sa + A13 * ca, A14 * cb + A15 * sb, A14 * -sb + A15 * cb
    P20, P21, P22, P23, P24, P25 = A20 + A21 * dt, A21, A22 * ca + A23 * sa + qo * dt, A22 * -sa + A23 * ca, A24 * cb + A25 * sb, A24 * -sb + A25 * cb
    P30, P31, P32, P33, P34, P35 = A30 + A31 * dt, A31, A32 * ca + A33 * sa, A32 * -sa + A33 * ca + qo * dt, A34 * cb + A35 * sb, A34 * -sb + A35 * cb
    P40, P41, P42, P43, P44, P45 = A40 + A41 * dt, A41, A42 * ca + A43 * sa, A42 * -sa + A43 * ca, A44 * cb + A45 * sb + qo * dt, A44 * -sb + A45 * cb
    P50, P51, P52, P53, P54, P55 = A50 + A51 * dt, A51, A52 * ca + A53 * sa, A52 * -sa + A53 * ca, A54 * cb + A55 * sb, A54 * -sb + A55 * cb + qo * dt
    # H = [1, 0, 1, 0, 1, 0]
    h0, h1, h2, h3, h4, h5 = P00 + P02 + P04, P10 + P12 + P14, P20 + P22 + P24, P30 + P32 + P34, P40 + P42 + P44, P50 + P52 + P54
    S = cfg[C0 + C_R] + h0 + h2 + h4
    tol = cfg[C0 + C_SSTOL]
    steady = tol > 0.0 and dt == st[o + MDT] and abs(S - st[o + MS]) <= tol * S
    k0, k1, k2, k3, k4, k5 = h0 / S, h1 / S, h2 / S, h3 / S, h4 / S, h5 / S
    for r, kr in enumerate((k0, k1, k2, k3, k4, k5)):
        if abs(kr - st[o + MK + r]) > tol * abs(kr):
            steady = False
        st[o + MK + r] = kr
    st[o + 0], st[o + 1], st[o + 2], st[o + 3], st[o + 4], st[o + 5] = P00 - k0 * h0, P01 - k0 * h1, P02 - k0 * h2, P03 - k0 * h3, P04 - k0 * h4, P05 - k0 * h5
    st[o + 6], st[o + 7], st[o + 8], st[o + 9], st[o + 10], st[o + 11] = P10 - k1 * h0, P11 - k1 * h1, P12 - k1 * h2, P13 - k1 * h3, P14 - k1 * h4, P15 - k1 * h5
    st[o + 12], st[o + 13], st[o + 14], st[o + 15], st[o + 16], st[o + 17] = P20 - k2 * h0, P21 - k2 * h1, P22 - k2 * h2, P23 - k2 * h3, P24 - k2 * h4, P25 - k2 * h5
    st[o + 18], st[o + 19], st[o + 20], st[o + 21], st[o + 22], st[o + 23] = P30 - k3 * h0, P31 - k3 * h1, P32 - k3 * h2, P33 - k3 * h3, P34 - k3 * h4, P35 - k3 * h5
    st[o + 24], st[o + 25], st[o + 26], st[o + 27], st[o + 28], st[o + 29] = P40 - k4 * h0, P41 - k4 * h1, P42 - k4 * h2, P43 - k4 * h3, P44 - k4 * h4, P45 - k4 * h5
    st[o + 30], st[o + 31], st[o + 32], st[o + 33], st[o + 34], st[o + 35] = P50 - k5 * h0, P51 - k5 * h1, P52 - k5 * h2, P53 - k5 * h3, P54 - k5 * h4, P55 - k5 * h5
    _store_update(st, o, S, steady, dt, ca, sa, cb, sb)


@njit(cache=True, nogil=True)
def _full_update(st, cfg, o, n, dt, wa, wb, sc):  # pragma: no cover - compiled
    """Model block at ``o``: P = F P F' + Q, gain, S, P = P - K H P; steady when P moved less than the tolerance at an unchanged dt."""
    if dt == st[o + MDT]:  # the oscillators' cos/sin over this dt, kept from the last update
        ca, sa, cb, sb = st[o + MCS], st[o + MCS + 1], st[o + MCS + 2], st[o + MCS + 3]
    else:
        ca, sa, cb, sb = math.cos(wa * dt), math.sin(wa * dt), math.cos(wb * dt), math.sin(wb * dt)
    if n == 4:
        _full_update4(st, cfg, o, dt, ca, sa, cb, sb)
    elif n == 6:
        _full_update6(st, cfg, o, dt, ca, sa, cb, sb)
    else:
        _full_update_loop(st, cfg, o, n, dt, ca, sa, cb, sb, sc)


@njit(cache=True, nogil=True)
def _full_update_loop(st, cfg, o, n, dt, ca, sa, cb, sb, sc):  # pragma: no cover - compiled
    """:func:`_full_update` of an ``n``-state model as loops over F's 2x2 blocks, the oscillators' cos/sin given;
    workspace at ``sc``.  The reference that :func:`_full_update4` and :func:`_full_update6` equal to the bit (tested)."""
    fa, fb, A, ph = sc, sc + 6, sc + 12, sc + 84
    st[fa], st[fb], st[fa + 1], st[fb + 1] = 1.0, dt, 0.0, 1.0
    st[fa + 2], st[fb + 2], st[fa + 3], st[fb + 3] = ca, sa, -sa, ca
    st[fa + 4], st[fb + 4], st[fa + 5], st[fb + 5] = cb, sb, -sb, cb
    # F has two entries a row, in its 2x2 diagonal block: F[r, b] = fa[r], F[r, b + 1] = fb[r], b = 2 (r // 2)
    for r in range(n):
        b = 2 * (r // 2)
        for c in range(n):
            st[A + 6 * r + c] = st[fa + r] * st[o + 6 * b + c] + st[fb + r] * st[o + 6 * b + 6 + c]
    for r in range(n):
        for c in range(n):
            b = 2 * (c // 2)
            st[o + 6 * r + c] = st[A + 6 * r + b] * st[fa + c] + st[A + 6 * r + b + 1] * st[fb + c]
    qd, qo = cfg[C0 + C_QD], cfg[C0 + C_QO]
    st[o + 0] += qd * dt * dt * dt / 3.0
    st[o + 1] += qd * dt * dt / 2.0
    st[o + 6] += qd * dt * dt / 2.0
    st[o + 7] += qd * dt
    for r in range(2, n):
        st[o + 7 * r] += qo * dt
    # H = [1, 0, 1, 0 (, 1, 0)]: PH = P H', S = H P H' + R, K = PH / S, P = P - K (H P)
    for r in range(n):
        acc = 0.0
        for c in range(0, n, 2):
            acc += st[o + 6 * r + c]
        st[ph + r] = acc
    S = cfg[C0 + C_R]
    for c in range(0, n, 2):
        S += st[ph + c]
    tol = cfg[C0 + C_SSTOL]
    steady = tol > 0.0 and dt == st[o + MDT] and abs(S - st[o + MS]) <= tol * S
    for r in range(n):
        kr = st[ph + r] / S
        if abs(kr - st[o + MK + r]) > tol * abs(kr):
            steady = False
        st[o + MK + r] = kr
        for c in range(n):
            st[o + 6 * r + c] -= kr * st[ph + c]
    _store_update(st, o, S, steady, dt, ca, sa, cb, sb)


@njit(cache=True, nogil=True)
def _seed(st, cfg, c, w1, w2):  # pragma: no cover - compiled
    """(Re)start the two-oscillator models at ``w1`` < ``w2`` (rad/s) and their spread, from axis c's best model.

    From a one-oscillator model: its drift, its oscillator in the slot of the
    nearer tone, the other at rest (initial variance); from a two-oscillator
    model: all of it.  Each new model has the source's weight over NP.
    """
    M = int(cfg[C0 + C_M])
    MT = M + NP
    pb, xb, wb, sp, sc = _layout(cfg)
    cP, cx = sc + 48, sc + 12  # workspace: the source's covariance (36), states (3 x 6) and log weights (3)
    src, bw = 0, -1e300
    for m in range(MT):
        if st[pb + MSZ * m + MACT] != 0.0 and st[wb + c * MT + m] > bw:
            src, bw = m, st[wb + c * MT + m]
    os_ = pb + MSZ * src
    for a in range(36):
        st[cP + a] = st[os_ + a]
    for cc in range(3):
        for a in range(6):
            st[cx + 6 * cc + a] = st[xb + 6 * (cc * MT + src) + a]
        st[cx + 18 + cc] = st[wb + cc * MT + src]
    if src >= M:
        imap = (0, 1, 2, 3, 4, 5)
    else:
        ws = cfg[C0 + C_OMEGA + src]
        imap = (0, 1, 2, 3, -1, -1) if abs(math.log(ws / w1)) <= abs(math.log(ws / w2)) else (0, 1, -1, -1, 2, 3)
    share = math.log(NP)
    dw = cfg[C0 + C_SPREAD]
    for q in range(NP):
        o = pb + MSZ * (M + q)
        for r in range(6):
            for cc in range(6):
                st[o + 6 * r + cc] = st[cP + 6 * imap[r] + imap[cc]] if imap[r] >= 0 and imap[cc] >= 0 else 0.0
            if imap[r] < 0:
                st[o + 7 * r] = cfg[C0 + C_O0]
        _start_model(st, cfg, o, 6, w1 * (1.0 + dw * (q // 3 - 1)), w2 * (1.0 + dw * (q % 3 - 1)))
        for cc in range(3):
            ox = xb + 6 * (cc * MT + M + q)
            for r in range(6):
                st[ox + r] = st[cx + 6 * cc + imap[r]] if imap[r] >= 0 else 0.0
            st[wb + cc * MT + M + q] = st[cx + 18 + cc] - share
    st[KB + K_ON] = 1.0
    st[KB + K_SEED] = st[KB + K_J]
    st[KB + K_W1] = w1
    st[KB + K_W2] = w2


@njit(cache=True, nogil=True)
def _peak(cfg, amp, i):  # pragma: no cover - compiled
    """The vertex (rad/s) of the parabola through 1/amp^2 at bins i - 1, i, i + 1 (a Lorentzian peak's centre)."""
    x0, x1, x2 = cfg[C0 + C_OMEGA + i - 1], cfg[C0 + C_OMEGA + i], cfg[C0 + C_OMEGA + i + 1]
    y0, y1, y2 = 1.0 / amp[i - 1] ** 2, 1.0 / amp[i] ** 2, 1.0 / amp[i + 1] ** 2
    den = (x0 - x1) * (x0 - x2) * (x1 - x2)
    A = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
    B = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
    if A <= 0.0:
        return x1
    return min(max(-B / (2.0 * A), x0), x2)


@njit(cache=True, nogil=True)
def _spectrum(st, cfg, d, dt):  # pragma: no cover - compiled
    """Fold ``d`` into the spectrum; every CHECK_S, start the two-oscillator models where an axis shows two tones."""
    M = int(cfg[C0 + C_M])
    pb, xb, wb, sp, sc = _layout(cfg)
    lam = math.exp(-dt / cfg[C0 + C_SPEC])
    for i in range(M):
        o = pb + MSZ * i
        ca, sa = st[o + MCS], st[o + MCS + 1]  # the model's cos/sin over this dt
        for c in range(3):
            x = sp + 6 * i + 2 * c
            re, im = st[x], st[x + 1]
            st[x] = lam * (ca * re + sa * im) + d[c]
            st[x + 1] = lam * (ca * im - sa * re)
    T = st[KB + K_T]
    j = st[KB + K_J]
    if (j - st[KB + K_J0]) * T < WARMUP * cfg[C0 + C_SPEC] or (j - st[KB + K_SEED]) * T < CHECK_S or M < 3:
        return
    # the noise's level in a bin: R over the window's effective number of samples 2 / (1 - lam^2)
    floor = PEAK_SNR * math.sqrt(cfg[C0 + C_R] / (1.0 - lam * lam))
    amp = st[sc + 96 : sc + 96 + M]
    best_c, best2, p1, p2 = -1, 0.0, 0, 0
    for c in range(3):
        for i in range(M):
            x = sp + 6 * i + 2 * c
            amp[i] = math.sqrt(st[x] * st[x] + st[x + 1] * st[x + 1])
        i1, i2 = -1, -1
        for i in range(1, M - 1):
            if amp[i] > amp[i - 1] and amp[i] > amp[i + 1]:
                if i1 < 0 or amp[i] > amp[i1]:
                    i1, i2 = i, i1
                elif i2 < 0 or amp[i] > amp[i2]:
                    i2 = i
        if i2 >= 0 and amp[i2] >= cfg[C0 + C_RATIO] * amp[i1] and amp[i2] > floor and amp[i2] > best2:
            best_c, best2, p1, p2 = c, amp[i2], i1, i2
    st[KB + K_SEED] = j
    if best_c < 0:
        return
    for i in range(M):
        x = sp + 6 * i + 2 * best_c
        amp[i] = math.sqrt(st[x] * st[x] + st[x + 1] * st[x + 1])
    w1, w2 = _peak(cfg, amp, p1), _peak(cfg, amp, p2)
    w1, w2 = min(w1, w2), max(w1, w2)
    half = 0.5 * cfg[C0 + C_SPREAD]
    if st[KB + K_ON] == 0.0 or abs(math.log(w1 / st[KB + K_W1])) > half or abs(math.log(w2 / st[KB + K_W2])) > half:
        _seed(st, cfg, best_c, w1, w2)
