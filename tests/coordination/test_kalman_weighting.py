"""The Kalman bank's forecast weighed against the plan by its realised errors (kalman.bank_fill, kalman._realised).

The weighting only scales the trajectory: the filters never see it.  So a
twin estimator with the weighting off (``error_tc`` = 0) runs the very same
filters, and the weighted trajectory must be the twin's times one weight per
axis.  That weight is recomputed here from the realised errors kept by this
file alone (the forecast made for a sample against that sample's
measurement, faded as the docstring of :mod:`dualarm.coordination.kalman`
says) and the rule of Bates & Granger with squared inverse mean square
errors.  Then the two cases the weighting is for: a deviation no forecast
can predict (a random vibration seen far later than it stays correlated:
the best forecast is the plan, and any forecast f independent of the future
costs E[f^2] on top of the plan's error) must give way to the plan; a
vibration the bank predicts well must keep its weight.
"""

from __future__ import annotations

import math

import numpy as np

from dualarm.coordination import kalman as kb
from dualarm.coordination.estimator import MasterEndEstimator, estimator_step

T = 1e-3
Z3, I3, I4 = np.zeros(3), np.eye(3), np.eye(4)


def pair(noise, latency, horizon=50):
    """The estimator with the weighting (the default) and its twin without it."""
    ests = [MasterEndEstimator(True, None, T, kind="kalman", noise_std_m=noise, horizon_samples=horizon, models=16,
                               latency_samples=latency) for _ in range(2)]
    for e in ests:  # nothing left out of the trajectory, so that it and forecast() are the same mixture
        e._cfg[kb.C0 + kb.C_SKIP] = e._cfg[kb.C0 + kb.C_WSKIP] = 0.0
    ests[1]._cfg[kb.C0 + kb.C_ETC] = 0.0
    return ests


def run(ests, z, latency, lead_s):
    """Feed the measurements z (n, 3) (acquired at sample j, delivered latency samples late) to every estimator.

    Returns per sample k after the first frame: each estimator's trajectory
    ``lead_s`` after the acquisition of the frame delivered at k (n', E, 3), the
    raw (unshrunk) forecast of the first estimator there, and k.
    """
    traj, raw, ks = [], [], []
    for k in range(len(z) + latency):
        j = k - latency
        for e in ests:
            if 0 <= j < len(z):
                estimator_step(e.state, e._cfg, k, True, j, z[j], I3, False, I4, Z3, I3, False, np.empty((3, 3)))
            else:
                estimator_step(e.state, e._cfg, k, False, 0, Z3, I3, False, I4, Z3, I3, False, np.empty((3, 3)))
        if 0 <= j < len(z):
            h = lead_s - latency * T  # from now, the acquisition being latency samples ago
            traj.append([e.deviation_at([h])[0] for e in ests])
            raw.append(ests[0].forecast([h])[0])
            ks.append(k)
    return np.array(traj), np.array(raw), np.array(ks)


def realised_weight(z, raw, R, lead, every=1):
    """The bank's weight per axis at every frame from this file's own bookkeeping of the realised errors.

    ``raw[i]`` is the forecast made at frame i (acquired at sample i) for
    sample i + lead, compared with z[i + lead] when that frame arrives; the
    sums fade by exp(-dt / max(error_tc, 40 dt)); the plan's error is the
    measurement itself, from the second frame on, with its own weight.  Each
    error less the laser's variance and floored at R / 100:
    w = e_bank^-2 / (e_bank^-2 + e_plan^-2) once 3 ERROR_MIN
    realised errors are in (NaN before: the start-up's rule, tested apart).
    """
    n = len(z)
    lam = math.exp(-every * T / max(kb.ERROR_TC, kb.ERROR_N * every * T))
    ew, eb, epw, ep = 0.0, np.zeros(3), 0.0, np.zeros(3)
    w = np.full((n, 3), np.nan)
    for i in range(1, n):
        epw = lam * epw + 1.0  # the plan's error is the measurement itself, from the second frame on
        ep = lam * ep + z[i] ** 2
        if i >= lead:  # frame i brings the measurement the forecast of frame i - lead was made for
            ew = lam * ew + 1.0
            eb = lam * eb + (z[i] - raw[i - lead]) ** 2
        if ew >= 3.0 * kb.ERROR_MIN:  # before, the start-up rule (the bank's own variance) has a share
            wb = np.maximum(eb / ew - R, 0.01 * R) ** -2.0
            wp = np.maximum(ep / epw - R, 0.01 * R) ** -2.0
            w[i] = wb / (wb + wp)
    return w


def test_the_weighted_trajectory_is_the_unweighted_one_times_the_bates_granger_weight():
    rng = np.random.default_rng(5)
    noise, latency, n = 2e-5, 5, 700
    t = np.arange(n) * T
    truth = np.c_[2e-4 * np.sin(2 * np.pi * 2.0 * t), 5e-5 * rng.standard_normal(n), 3e-5 * np.sin(2 * np.pi * 7.0 * t)]
    z = truth + noise * rng.standard_normal((n, 3))
    ests = pair(noise, latency)
    lead = int(ests[0]._cfg[kb.C0 + kb.C_LEAD])
    assert lead == latency + 25  # latency + horizon / 2 at one frame a sample
    traj, raw, _ = run(ests, z, latency, lead * T)
    w = realised_weight(z, raw, noise**2, lead)
    # the weighting changes nothing but the scale: trajectory = weight x the twin's, to rounding
    ok = np.isfinite(w[:, 0])
    assert ok[300:].all()
    np.testing.assert_allclose(traj[ok, 0], w[ok] * traj[ok, 1], rtol=0, atol=1e-12)
    # and it does act on every axis (not a test of ones): the white-noise axis gives way most
    late = slice(300, None)
    assert w[late, 1].mean() < 0.5 < w[late, 0].mean()
    assert w[late].min() < 0.99


def lowpassed_noise(rng, n, fc_hz, sigma, warm=2000):
    """Gaussian noise through two one-pole low-passes at fc_hz (per axis), scaled to std sigma: (n, 3)."""
    a = math.exp(-2 * math.pi * fc_hz * T)
    x = rng.standard_normal((n + warm, 3))
    for _ in range(2):
        y = np.zeros_like(x)
        for k in range(1, len(x)):
            y[k] = a * y[k - 1] + (1 - a) * x[k]
        x = y
    x = x[warm:]
    return sigma * x / x.std(axis=0)


def test_a_forecast_far_beyond_the_deviation_s_memory_gives_way_to_the_plan():
    # a random vibration (noise low-passed at 8 Hz, 0.1 mm) seen 100 ms late: 125 ms ahead it is uncorrelated with
    # what the laser saw, so the plan (0) is the best forecast (mean square error sigma^2) and any forecast f
    # independent of the future costs E[f^2] on top of it.  The bank alone extrapolates its oscillators into 8 x
    # that; weighed by its realised errors it must be no worse than not tracking
    rng = np.random.default_rng(11)
    noise, sigma, latency, n = 1e-5, 1e-4, 100, 1500
    truth = lowpassed_noise(rng, n, 8.0, sigma)
    z = truth + noise * rng.standard_normal((n, 3))
    ests = pair(noise, latency)
    lead = int(ests[0]._cfg[kb.C0 + kb.C_LEAD])
    assert lead == latency + 25
    tc = 1.0 / (2 * math.pi * 8.0)  # two equal one-poles: autocorrelation (1 + tau / tc) exp(-tau / tc)
    assert (1 + lead * T / tc) * math.exp(-lead * T / tc) < 0.02  # nothing to predict at the lead
    traj, raw, ks = run(ests, z, latency, lead * T)
    i = np.arange(300, len(ks) - lead)  # after the first 0.3 s: the forecast made at frame i for frame i + lead
    mse_plan = np.mean(truth[i + lead] ** 2)
    mse_weighted = np.mean((truth[i + lead] - traj[i, 0]) ** 2)
    mse_unweighted = np.mean((truth[i + lead] - traj[i, 1]) ** 2)
    assert mse_unweighted > 3.0 * mse_plan  # the bank alone: far worse than not tracking
    assert mse_weighted < 1.05 * mse_plan  # weighed by its realised errors: no worse than not tracking (to 5 %)
    w = realised_weight(z, raw, noise**2, lead)
    assert w[300:].mean() < 0.1


def test_a_vibration_the_bank_predicts_keeps_its_weight():
    # 0.2 mm at 2 Hz (a model frequency of the 16: the bank locks onto it), 5 ms late: the forecast is far better
    # than the plan, whose mean square error is A^2 / 2
    rng = np.random.default_rng(3)
    noise, A, latency, n = 2e-5, 2e-4, 5, 2000
    ests = pair(noise, latency)
    f = ests[0].freqs_hz[np.argmin(np.abs(ests[0].freqs_hz - 2.0))]
    t = np.arange(n) * T
    truth = np.c_[A * np.sin(2 * np.pi * f * t), np.zeros(n), np.zeros(n)]
    z = truth + noise * rng.standard_normal((n, 3))
    lead = int(ests[0]._cfg[kb.C0 + kb.C_LEAD])
    traj, raw, ks = run(ests, z, latency, lead * T)
    w = realised_weight(z, raw, noise**2, lead)
    i = np.arange(1000, len(ks) - lead)
    assert w[i, 0].min() > 0.99
    mse = np.mean((truth[i + lead, 0] - traj[i, 0, 0]) ** 2)
    assert mse < 0.01 * A**2 / 2
    # weighted and unweighted forecasts agree to the weight's 1 %
    assert np.max(np.abs(traj[i, 0, 0] - traj[i, 1, 0])) < 0.01 * A


def test_the_start_up_is_no_worse_than_not_tracking():
    # before the bank has settled on the frequency (and before any realised error at long latency) its forecast can
    # be far off; the start-up rule weighs it by its own variance against the deviation seen so far, so that the
    # estimate used now is no worse than the plan.  Random high frequencies (4-7 Hz), amplitudes (0.1-0.3 mm),
    # phases and latencies (50-100 ms), 0.02 mm noise, the first 0.6 s: the largest error of the deviation used now
    # against the truth stays within the vibration's amplitude (the plan's largest error) plus twice the laser's
    # noise (what a filter at the measurements' own bandwidth keeps of it: the estimate's error at a lock is up to
    # ~1.5 noise std; the bank unweighed reaches 2-6 x the amplitude)
    rng = np.random.default_rng(21)
    noise, n = 2e-5, 600
    t = np.arange(n + 100) * T
    for _ in range(3):
        f, A, ph, latency = rng.uniform(4.0, 7.0), rng.uniform(1e-4, 3e-4), rng.uniform(0, 2 * np.pi), int(rng.integers(50, 101))
        truth = np.c_[np.zeros(n + 100), np.zeros(n + 100), A * np.sin(2 * np.pi * f * t + ph)]
        z = truth[:n] + noise * rng.standard_normal((n, 3))
        ests = pair(noise, latency)
        traj, _raw, ks = run(ests, z, latency, latency * T)  # the deviation used now
        err = np.abs(truth[ks, 2] - traj[:, 0, 2])
        plan = np.abs(truth[ks, 2]).max()
        assert err.max() <= A + 2 * noise, (f, A, latency, err.max() / A)
        assert np.abs(truth[ks, 2] - traj[:, 1, 2]).max() > 1.5 * plan  # the bank alone: far worse
