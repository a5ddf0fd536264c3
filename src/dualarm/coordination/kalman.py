"""A bank of Kalman filters for the master end's deviation: drift plus vibration, in the measurement's own time.

The motion model (per world axis, one filter per model of the bank): the
deviation is ``z = p + x_1 (+ x_2) + noise``, with

* a smooth drift ``p``: an integrated random walk (``p' = v``, ``v'`` white
  noise of power spectral density ``q_drift``, m^2/s^3), the "nearly
  constant velocity" model (Bar-Shalom, Li & Kirubarajan, *Estimation with
  Applications to Tracking and Navigation*, Wiley 2001, sec. 6.2);
* one or two vibrations ``x_k``: harmonic oscillators at the model's fixed
  frequencies (each quadrature pair ``(x, y)`` turns by ``omega dt``), their
  amplitude and phase a random walk of PSD ``q_osc`` (m^2/s);
* measurement noise of variance ``R`` (the laser's ``noise_std``^2, floored at
  (1 um)^2 so that an ideal sensor still gives a well-posed filter).

The vibration's frequencies are found online by multiple-model adaptive
estimation (MMAE: Magill, "Optimal adaptive estimation of sampled stochastic
processes", IEEE TAC 10(4), 1965; Bar-Shalom et al. sec. 11.6.2), with the
model set adapted to the data as in variable-structure multiple-model
estimation (Li & Bar-Shalom, "Multiple-model estimation with variable
structure", IEEE TAC 41(4), 1996):

1. ``M`` one-oscillator models (drift + oscillator, 4 states), frequencies
   log-spaced over a band, each weighted by the likelihood of its innovations
   (log domain, normalised to the best, floored at exp(-50) so that a model
   can come back).
2. A spectrum of the deviation at the same ``M`` frequencies, an
   exponentially weighted discrete Fourier transform (time constant
   ``spectrum_tc``; a sliding DFT, Jacobsen & Lyons, "The sliding DFT", IEEE
   Signal Processing Magazine 20(2), 2003).  A tone gives its bin a
   Lorentzian peak: ``1/|X|^2`` is a parabola in the frequency, so the parabola
   through a peak's bin and its two neighbours puts the tone's frequency at its
   vertex (exact for one tone in steady state).  When an axis shows a second
   peak (an interior local maximum at least ``peak_ratio`` of the largest, and
   far above the noise's level), one oscillator cannot hold both tones:
   ``NP`` = 9 two-oscillator models (drift + two oscillators, 6 states) at the
   two peaks' frequencies, each times 1 - ``spread``, 1, 1 + ``spread``, join
   the set (started from the best model's state and covariance, sharing its
   weight; again when the peaks move by more than half the spread, checked
   every 0.1 s).  With a single tone there is no second peak and the set is
   stage 1 alone.

The estimate is the weighted mixture of every model in the set, its variance
includes the spread of the models' means.

Each measurement is folded in at the sample it was *acquired* (its latency
known), with ``dt`` the time since the previous one: a late, irregular or
dropped measurement is handled exactly.  The filters' covariances depend on
``dt`` only, not on the data, so one covariance per model serves the three
axes.  At a regular rate they converge (the discrete Riccati recursion,
Anderson & Moore, *Optimal Filtering*, 1979, ch. 4): once a model's
gain and innovation variance change by less than ``ss_tol`` (relative,
each entry) from one measurement to the next at the same ``dt``, its gain and innovation variance are kept and its
covariance is no longer propagated while ``dt`` stays the same (the
steady-state filter); another ``dt`` (a late, dropped or irregular
measurement) takes the full update again from the kept covariance.

After each measurement the mixture is predicted (closed form per model) from
the acquisition to now and over the controller's horizon, once, into a
trajectory in the state array; :func:`traj_at` reads it.  A model whose
weight is below ``weight_skip``, or an oscillator whose weighted amplitude is
below ``amp_skip`` (m), is left out of the trajectory (not of the weights).

Shrinkage toward the plan: the predicted deviation ``mu`` of mixture
variance ``var`` is used as ``mu * mu^2 / (mu^2 + var)`` (a Wiener-type gain
with ``mu^2`` as the signal's power), so a prediction too uncertain to help
falls back toward the plan (no tracking) instead of extrapolating into
trouble.  The variance is computed at the trajectory's two ends and its
middle, a parabola in the time between them: in the first tenths of a second
the rates are unknown and the variance grows as the square of the time ahead
(10 ms after the first frame of a 2 Hz vibration, the std 30 ms ahead is
0.32 mm, a straight line between the ends says 0.42 mm, and 90 ms later 0.035
against 0.047), so a straight line pulled the start of the forecast toward
the plan and the slave lagged the master through the start.

Process noise and frequency lock: a model's oscillator gain is about
``sqrt(q_osc dt / R)`` a measurement; the larger it is, the better a model
at the wrong frequency follows the data by turning its amplitude and phase,
and the less the likelihoods tell the models apart.  At 1 kHz and 0.02 mm
noise, ``q_osc`` = 0.01 mm^2/s gave 0.16 (an amplitude bandwidth near 25 Hz):
on a 2 Hz vibration the best model was still at 0.8-1.3 Hz (weight 0.1-0.14)
0.3 s in, its forecast 50 ms ahead up to 0.1 mm off.  The default 0.002
mm^2/s (gain 0.07) is at 1.5-1.7 Hz by then and 1.9 Hz by 0.5 s.

The model variance does not see a model that is wrong (while the bank has
not found the frequencies, or a motion no model covers), so the forecast is
also judged by what it did: the forecast for ``latency + horizon / 2``
samples ahead is kept until that sample's measurement arrives, and the faded
mean square of its realised error (``error_tc`` seconds, at least 40
measurements) is set against that of the plan (the deviation itself).  The
trajectory is the shrunk forecast times ``e_plan^-2 / (e_bank^-2 +
e_plan^-2)`` (each less the laser's variance; the plan's error is the
deviation itself, faded over every measurement): a combination of forecasts by
the inverse squares of their realised errors (Bates & Granger, "The
combination of forecasts", Operational Research Quarterly 20(4), 1969, weigh
by inverse mean square errors; squared here so that a forecast several times
better than the plan keeps almost all of its weight).  A forecast worse than
not tracking thus gives way to the plan, one far better keeps it.

Start-up: before the realised errors can judge (the first comes ``lead``
samples after the first forecast, 125 ms at 100 ms latency), the bank's mean
square error in that rule is its own mixture variance halfway between now and
the lead, and the plan's the larger of the deviation's faded mean square and
the square of the estimated deviation at the acquisition (a deviation growing
from zero has a past mean square well below the error to come); the realised
errors take over linearly from 20 to 60 of them (a few say little).  Before
the bank has settled on a frequency its variance is large against what it has
seen, so it forecasts near the plan: on a 5 Hz, 0.2 mm vibration seen 100 ms
late the bank alone reached 0.6 mm 35 ms after its first frame, weighed so it
stays within the amplitude.

Layout of the bank's block in the estimator's state (offsets from ``KB``)
and of its settings: :mod:`dualarm.coordination.kalman_model`; the
arithmetic is tested against a textbook matrix Kalman filter in the tests.
"""

from __future__ import annotations

import math

from numba import njit

from dualarm._jitcache import drop_stale
from dualarm.coordination.kalman_model import (  # noqa: F401 - the bank's layout and settings, used through this module
    AMP_SKIP, C0, CHECK_S, C_ETC, C_H, C_L, C_LEAD, C_M, C_O0, C_OMEGA, C_P0, C_QD, C_QO, C_R, C_RATIO, C_SHRINK,
    C_SKIP, C_SPEC, C_SPREAD, C_SSTOL, C_V0, C_WSKIP, ERROR_MIN, ERROR_N, ERROR_TC, EXP_FLOOR, KB, K_BASE, K_E, K_EPW, K_EW, K_HAS,
    K_HEAD, K_J, K_J0, K_L, K_M, K_NOW, K_ON, K_SEED, K_T, K_TB, K_UPD, K_W1, K_W2, LOGW_FLOOR, MACT, MCS, MCT, MDT, MK,
    MLS, MP, MS, MSTEADY, MSZ, MW, NP, PEAK_RATIO, PEAK_SNR, R_FLOOR, SPECTRUM_TC, SPREAD, SS_TOL, WARMUP,
    WEIGHT_SKIP, _full_update, _layout, _omegas, _peak, _seed, _spectrum, _start_model, bank_settings, bank_state,
    block_offsets, cache_offset, scratch_size, table_offset,
)


@njit(cache=True, nogil=True)
def _realised(st, cfg, j, d, dt):  # pragma: no cover - compiled
    """The forecast once made for sample j (and the plan's, 0) against its measurement ``d``: faded squared errors."""
    M, L = int(cfg[C0 + C_M]), int(cfg[C0 + C_L])
    sp = _layout(cfg)[3]
    ro = sp + 6 * M + 4 * (int(j) % L)
    if cfg[C0 + C_ETC] <= 0.0:
        return
    lam = math.exp(-dt / max(cfg[C0 + C_ETC], ERROR_N * dt))
    # the plan's error is the deviation itself: from every measurement on
    st[KB + K_EPW] = lam * st[KB + K_EPW] + 1.0
    for c in range(3):
        st[KB + K_E + 3 + c] = lam * st[KB + K_E + 3 + c] + d[c] * d[c]
    if st[ro] != j:
        return
    st[KB + K_EW] = lam * st[KB + K_EW] + 1.0
    for c in range(3):
        e = d[c] - st[ro + 1 + c]
        st[KB + K_E + c] = lam * st[KB + K_E + c] + e * e


@njit(cache=True, nogil=True)
def bank_update(st, cfg, j, d):  # pragma: no cover - compiled
    """Fold the deviation ``d`` (3, m) acquired at sample ``j`` into every model of the set."""
    M = int(cfg[C0 + C_M])
    MT = M + NP
    pb, xb, wb, sp, sc = _layout(cfg)
    st[cache_offset(cfg)] = 0.0  # the weights change
    if st[KB + K_HAS] == 0.0:
        st[KB + K_HAS] = 1.0
        st[KB + K_J] = j
        st[KB + K_J0] = j
        st[KB + K_ON] = 0.0
        st[KB + K_SEED] = j
        for m in range(MT):
            o = pb + MSZ * m
            for a in range(MSZ):
                st[o + a] = 0.0
            for c in range(3):
                ox = xb + 6 * (c * MT + m)
                for a in range(6):
                    st[ox + a] = 0.0
                st[wb + c * MT + m] = 0.0
            if m >= M:
                continue
            st[o + 0] = cfg[C0 + C_P0]
            st[o + 7] = cfg[C0 + C_V0]
            st[o + 14] = cfg[C0 + C_O0]
            st[o + 21] = cfg[C0 + C_O0]
            _start_model(st, cfg, o, 4, cfg[C0 + C_OMEGA + m], 0.0)
            for c in range(3):
                st[xb + 6 * (c * MT + m)] = d[c]
        for a in range(6 * M + 4 * int(cfg[C0 + C_L])):
            st[sp + a] = 0.0 if a < 6 * M or (a - 6 * M) % 4 else -1.0
        for a in range(7):
            st[KB + K_EW + a] = 0.0
        st[KB + K_EPW] = 0.0
        st[KB + K_UPD] = 1.0
        return
    dt = max(j - st[KB + K_J], 0.0) * st[KB + K_T]
    _realised(st, cfg, j, d, dt)
    for m in range(MT):
        o = pb + MSZ * m
        if st[o + MACT] == 0.0:
            continue
        n, wa, wb2 = _omegas(st, cfg, m)
        if st[o + MSTEADY] == 0.0 or dt != st[o + MDT]:
            _full_update(st, cfg, o, n, dt, wa, wb2, sc)
        ca, sa, cb, sb = st[o + MCS], st[o + MCS + 1], st[o + MCS + 2], st[o + MCS + 3]
        S, lS = st[o + MS], st[o + MLS]
        for c in range(3):
            ox = xb + 6 * (c * MT + m)
            p = st[ox] + dt * st[ox + 1]
            x = ca * st[ox + 2] + sa * st[ox + 3]
            y = -sa * st[ox + 2] + ca * st[ox + 3]
            res = d[c] - (p + x)
            st[ox] = p
            st[ox + 2] = x
            st[ox + 3] = y
            if n == 6:
                x2 = cb * st[ox + 4] + sb * st[ox + 5]
                y2 = -sb * st[ox + 4] + cb * st[ox + 5]
                res -= x2
                st[ox + 4] = x2
                st[ox + 5] = y2
            for r in range(n):
                st[ox + r] += st[o + MK + r] * res
            st[wb + c * MT + m] += -0.5 * (lS + res * res / S)
    for c in range(3):
        best = -1e300
        for m in range(MT):
            if st[pb + MSZ * m + MACT] != 0.0:
                best = max(best, st[wb + c * MT + m])
        for m in range(MT):
            st[wb + c * MT + m] = max(st[wb + c * MT + m] - best, LOGW_FLOOR)
    st[KB + K_J] = j
    st[KB + K_UPD] += 1.0
    if cfg[C0 + C_SPEC] > 0.0 and dt > 0.0:
        _spectrum(st, cfg, d, dt)


@njit(cache=True, nogil=True)
def _weights(st, cfg):  # pragma: no cover - compiled
    """Every model's normalised weight per axis into the cache (see cache_offset; 0 out of the set), once per update."""
    M = int(cfg[C0 + C_M])
    M2 = M + NP
    pb, xb, wb, sp, sc = _layout(cfg)
    wv = cache_offset(cfg)
    if st[wv] == 1.0:
        return wv
    for c in range(3):
        wsum = 0.0
        for m in range(M2):
            lw = st[wb + c * M2 + m]
            e = 0.0 if st[pb + MSZ * m + MACT] == 0.0 else (EXP_FLOOR if lw == LOGW_FLOOR else math.exp(lw))
            st[wv + 1 + c * M2 + m] = e
            wsum += e
        for m in range(M2):
            st[wv + 1 + c * M2 + m] /= wsum
    st[wv] = 1.0
    return wv


@njit(cache=True, nogil=True)
def mixture_all(st, cfg, tau):  # pragma: no cover - compiled
    """Mixture mean (m) and variance (m^2) of the three axes, ``tau`` seconds after the last measurement's acquisition.

    Written to the state at the returned offset: means (3), then variances
    (3).  A model's predicted variance does not depend on the axis (one
    covariance serves the three), so it is computed once; models whose
    weight is below ``weight_skip`` on an axis are left out of that axis.
    """
    M = int(cfg[C0 + C_M])
    M2 = M + NP
    pb, xb, wb, sp, sc = _layout(cfg)
    wv = _weights(st, cfg)
    mo = wv + 1 + 3 * M2
    for a in range(6):
        st[mo + a] = 0.0
    wskip = cfg[C0 + C_WSKIP]
    qd, qo = cfg[C0 + C_QD], cfg[C0 + C_QO]
    # tau a whole number of samples inside the trajectory: the oscillators' cos/sin are in the models' tables
    L, T = int(cfg[C0 + C_L]), st[KB + K_T]
    it = -1
    if 0.0 <= tau < L * T:
        i0 = round(tau / T)
        if i0 < L and i0 * T == tau:
            it = i0
    for m in range(M2):
        o = pb + MSZ * m
        if st[o + MACT] == 0.0:
            continue
        w0, w1, w2 = st[wv + 1 + m], st[wv + 1 + M2 + m], st[wv + 1 + 2 * M2 + m]
        if w0 < wskip and w1 < wskip and w2 < wskip:
            continue
        n, wa, wbb = _omegas(st, cfg, m)
        h0, h1, h2, h3, h4, h5 = 1.0, tau, 1.0, 0.0, 0.0, 0.0
        if it >= 0:  # the same numbers from the model's table
            tab = table_offset(cfg, m)
            h2, h3, h4, h5 = st[tab + it], st[tab + L + it], st[tab + 2 * L + it], st[tab + 3 * L + it]
        else:
            h2, h3 = math.cos(wa * tau), math.sin(wa * tau)
            if n == 6:
                h4, h5 = math.cos(wbb * tau), math.sin(wbb * tau)
        h = (h0, h1, h2, h3, h4, h5)
        s = 0.0
        for r in range(n):
            acc = 0.0
            for cc in range(n):
                acc += st[o + 6 * r + cc] * h[cc]
            s += h[r] * acc
        s += qd * tau * tau * tau / 3.0 + qo * tau * (n - 2) / 2
        for c in range(3):
            w = st[wv + 1 + c * M2 + m]
            if w < wskip:
                continue
            ox = xb + 6 * (c * M2 + m)
            mu = 0.0
            for r in range(n):
                mu += h[r] * st[ox + r]
            st[mo + c] += w * mu
            st[mo + 3 + c] += w * (s + mu * mu)
    for c in range(3):
        st[mo + 3 + c] = max(st[mo + 3 + c] - st[mo + c] * st[mo + c], 0.0)
    return mo


@njit(cache=True, nogil=True)
def mixture_at(st, cfg, tau, c):  # pragma: no cover - compiled
    """Mixture mean (m) and variance (m^2) of axis ``c``, ``tau`` seconds after the last measurement's acquisition (every model in the set)."""
    mo = mixture_all(st, cfg, tau)
    return st[mo + c], st[mo + 3 + c]


@njit(cache=True, nogil=True)
def bank_fill(st, cfg, base):  # pragma: no cover - compiled
    """The trajectory: the shrunk mixture mean (m) at samples ``base`` .. ``base + L - 1``, (L, 3) row-major."""
    M, L = int(cfg[C0 + C_M]), int(cfg[C0 + C_L])
    M2 = M + NP
    pb, xb, wb, sp, sc = _layout(cfg)
    tb = int(st[KB + K_TB])
    nq_max = M + 2 * NP
    qa, qb, qc, qs = sc + 96, sc + 96 + nq_max, sc + 96 + 2 * nq_max, sc + 96 + 3 * nq_max  # oscillators: a, b, cos, sin
    T = st[KB + K_T]
    tau0 = (base - st[KB + K_J]) * T
    skip, wskip = cfg[C0 + C_SKIP], cfg[C0 + C_WSKIP]
    # the variances at the trajectory's two ends and middle (of every axis, before its mean is written)
    mo = mixture_all(st, cfg, tau0)
    va3 = (st[mo + 3], st[mo + 4], st[mo + 5])
    ma3 = (st[mo], st[mo + 1], st[mo + 2])
    mo = mixture_all(st, cfg, tau0 + 0.5 * (L - 1) * T)
    vm3 = (st[mo + 3], st[mo + 4], st[mo + 5])
    mo = mixture_all(st, cfg, tau0 + (L - 1) * T)
    vb3 = (st[mo + 3], st[mo + 4], st[mo + 5])
    wv = _weights(st, cfg) + 1
    for c in range(3):
        pbar = 0.0
        vbar = 0.0
        nq = 0
        for m in range(M2):
            o = pb + MSZ * m
            if st[o + MACT] == 0.0:
                continue
            w = st[wv + c * M2 + m]
            ox = xb + 6 * (c * M2 + m)
            pbar += w * st[ox]
            vbar += w * st[ox + 1]
            if w < wskip:
                continue
            n, wa, wbb = _omegas(st, cfg, m)
            for k in range(n // 2 - 1):
                x, y = st[ox + 2 + 2 * k], st[ox + 3 + 2 * k]
                if w * math.sqrt(x * x + y * y) < skip:
                    continue
                om = wa if k == 0 else wbb
                co, si = (1.0, 0.0) if tau0 == 0.0 else (math.cos(om * tau0), math.sin(om * tau0))
                st[qa + nq] = w * (co * x + si * y)
                st[qb + nq] = w * (-si * x + co * y)
                st[qc + nq] = st[o + MCT + 2 * k]
                st[qs + nq] = st[o + MCT + 2 * k + 1]
                nq += 1
        for i in range(L):
            st[tb + 3 * i + c] = pbar + vbar * (tau0 + i * T)
        # the oscillators four at a time in registers, each turned once a sample and added in their order (a missing
        # fourth adds zeros)
        for q in range(0, nq, 4):
            a0, b0, c0, s0 = st[qa + q], st[qb + q], st[qc + q], st[qs + q]
            a1 = b1 = a2 = b2 = a3 = b3 = 0.0
            c1 = c2 = c3 = 1.0
            s1 = s2 = s3 = 0.0
            if q + 1 < nq:
                a1, b1, c1, s1 = st[qa + q + 1], st[qb + q + 1], st[qc + q + 1], st[qs + q + 1]
            if q + 2 < nq:
                a2, b2, c2, s2 = st[qa + q + 2], st[qb + q + 2], st[qc + q + 2], st[qs + q + 2]
            if q + 3 < nq:
                a3, b3, c3, s3 = st[qa + q + 3], st[qb + q + 3], st[qc + q + 3], st[qs + q + 3]
            for i in range(L):
                st[tb + 3 * i + c] = st[tb + 3 * i + c] + a0 + a1 + a2 + a3
                a0, b0 = c0 * a0 + s0 * b0, -s0 * a0 + c0 * b0
                a1, b1 = c1 * a1 + s1 * b1, -s1 * a1 + c1 * b1
                a2, b2 = c2 * a2 + s2 * b2, -s2 * a2 + c2 * b2
                a3, b3 = c3 * a3 + s3 * b3, -s3 * a3 + c3 * b3
        # the variance at the trajectory's ends and middle, a parabola in the sample between them
        va, vm, vb = va3[c], vm3[c], vb3[c]
        v1, v2 = 4.0 * vm - 3.0 * va - vb, 2.0 * (va + vb - 2.0 * vm)
        # the forecast for the sample lead ahead, kept to be compared with its measurement (see _realised)
        lead = int(cfg[C0 + C_LEAD])
        ro = sp + 6 * M + 4 * ((int(base) + lead) % L)
        st[ro] = base + lead
        st[ro + 1 + c] = st[tb + 3 * lead + c]
        if cfg[C0 + C_SHRINK] != 0.0:
            for i in range(L):
                x = i / (L - 1)
                var = max(va + x * (v1 + x * v2), 0.0)
                mu = st[tb + 3 * i + c]
                den = mu * mu + var
                st[tb + 3 * i + c] = mu * mu * mu / den if den > 0.0 else 0.0
        # the bank's forecast and the plan's (0) weighted by the inverse squares of their realised mean square errors
        wbk, wp = 1.0, 0.0
        if cfg[C0 + C_ETC] > 0.0 and st[KB + K_EPW] > 0.0:
            R, ew = cfg[C0 + C_R], st[KB + K_EW]  # each less the laser's noise, which both see
            # the bank's mean square error: its own variance between now and the lead until realised errors come, these taking
            # over from ERROR_MIN to 3 ERROR_MIN of them (a few errors say little)
            r = min(max(ew - ERROR_MIN, 0.0) / (2.0 * ERROR_MIN), 1.0)
            x = min(max((0.5 * (st[KB + K_NOW] - base + lead)) / (L - 1), 0.0), 1.0)
            eb = (1.0 - r) * max(va + x * (v1 + x * v2), 0.0) + (r * (st[KB + K_E + c] / ew - R) if ew > 0.0 else 0.0)
            # the plan's: the deviation's faded mean square, in the start-up at least the square of the
            # estimated deviation at the acquisition
            # (a deviation that grows from zero has a past mean square well below the plan's error to come)
            ep = st[KB + K_E + 3 + c] / st[KB + K_EPW] - R
            ep = (1.0 - r) * max(ep, ma3[c] * ma3[c]) + r * ep
            wbk = max(eb, 0.01 * R) ** -2.0
            wp = max(ep, 0.01 * R) ** -2.0
        wbk /= wbk + wp
        for i in range(L):
            st[tb + 3 * i + c] *= wbk
    st[KB + K_BASE] = base


@njit(cache=True, nogil=True)
def traj_at(st, h, out, o):  # pragma: no cover - compiled
    """out[o:o+3] = the trajectory ``h`` seconds (>= 0) after the current sample, linear between its samples, held at its ends."""
    T = st[KB + K_T]
    x = st[KB + K_NOW] - st[KB + K_BASE] + h / T
    tb = int(st[KB + K_TB])
    L = int(st[KB + K_L])
    if st[KB + K_UPD] == 0.0:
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

# the kernels above call kalman_model's: a change there must recompile them
drop_stale(bank_update, __file__, ["coordination/kalman_model.py"])
