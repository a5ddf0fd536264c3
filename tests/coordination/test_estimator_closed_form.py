"""The master-end estimator's trackers against closed forms and an independent formulation.

The trackers are fading-memory polynomial filters (Morrison; Brookner,
"Tracking and Kalman Filtering Made Easy", ch. 1.2 and 7): in steady state a
polynomial of degree <= order is followed with zero lag, and their state is
the discounted least-squares polynomial fit of the past measurements, weight
``theta^i`` for the measurement ``i`` updates ago.  Both are computed here
from the inputs alone (no code of the estimator).

The sensor pose is the identity and the plan is zero, so the measured
position is the deviation itself.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualarm.coordination.estimator import MasterEndEstimator
from dualarm.coordination.sensor import Measurement

T = 1e-3  # s, control period
F_HZ = 20.0  # tracker bandwidth (seam-line's deviation_filter_hz)
I4, ZERO = np.eye(4), np.zeros(3)
#: a direction per axis, so each axis sees its own scale
DIR = np.array([1.0, -0.5, 2.0])


def _run(est: MasterEndEstimator, signal, n: int, latency: int = 0, every: int = 1) -> None:
    """Deliver signal(j) acquired at j = 0, every, 2 every, ... at sample j + latency; samples 0..n-1."""
    for k in range(n):
        j = k - latency
        meas = Measurement(j, signal(j)) if j >= 0 and j % every == 0 else None
        est.update(k, meas, lambda _j: I4, lambda _j: ZERO)


def _ramp(v_m_s):
    return lambda j: DIR * (1e-3 + v_m_s * j * T)


def _parabola(a_m_s2):
    return lambda j: DIR * (1e-3 - 0.02 * j * T + 0.5 * a_m_s2 * (j * T) ** 2)


# after n = 400 samples the start-up transient, ~ n^2 theta^n with theta = exp(-2 pi 20 Hz 1 ms) = 0.882, is < 1e-16
N = 400
HORIZON_S = np.arange(1, 51) * T  # the presets' P = 50


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("latency", [0, 5, 20])
def test_delayed_ramp_followed_with_zero_lag(order, latency):
    """A ramp (0.05 m/s) seen 0/5/20 ms late: now and over the horizon, both trackers give the ramp itself."""
    sig = _ramp(0.05)
    est = MasterEndEstimator(compensate_latency=True, filter_hz=F_HZ, period_s=T, order=order)
    _run(est, sig, N, latency)
    k = N - 1
    np.testing.assert_allclose(est.deviation_m, sig(k), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(est.rate_m_s, DIR * 0.05, rtol=1e-9)
    np.testing.assert_allclose(est.deviation_at(HORIZON_S), np.array([sig(k + i) for i in range(1, 51)]), rtol=1e-9, atol=1e-15)
    assert est.age_samples == latency


@pytest.mark.parametrize("latency", [0, 5, 20])
@pytest.mark.parametrize("every", [1, 2])
def test_delayed_parabola_followed_with_zero_lag_by_the_order_2_tracker(latency, every):
    """A parabola (2 m/s^2) seen late, at the control rate or at half of it: the order-2 tracker has no lag."""
    sig = _parabola(2.0)
    est = MasterEndEstimator(compensate_latency=True, filter_hz=F_HZ, period_s=T, order=2)
    n = N + (N % every == 0)  # end one sample after a measurement when every = 2: carried across the gap too
    _run(est, sig, n, latency, every)
    k = n - 1
    np.testing.assert_allclose(est.deviation_m, sig(k), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(est.accel_m_s2, DIR * 2.0, rtol=1e-9)
    np.testing.assert_allclose(est.deviation_at(HORIZON_S), np.array([sig(k + i) for i in range(1, 51)]), rtol=1e-9, atol=1e-15)


def test_order_1_tracker_lags_a_parabola_by_its_closed_form():
    """Constant acceleration a through the order-1 (alpha-beta, alpha = 1 - theta^2, beta = (1 - theta)^2) tracker.

    Steady state: the prediction error E is constant and the rate grows by
    a T per update, so (beta / T) E = a T, E = a T^2 / beta; the filtered
    estimate lags by (1 - alpha) E = theta^2 a T^2 / (1 - theta)^2.
    """
    a = 2.0
    sig = _parabola(a)
    est = MasterEndEstimator(compensate_latency=True, filter_hz=F_HZ, period_s=T, order=1)
    _run(est, sig, N)
    th = math.exp(-2 * math.pi * F_HZ * T)
    lag = th**2 * a * T**2 / (1 - th) ** 2 * DIR
    np.testing.assert_allclose(sig(N - 1) - est.deviation_m, lag, rtol=1e-7)
    assert np.all(np.abs(lag) > 5e-5)  # a real lag: 0.06 to 0.2 mm at 2 m/s^2


def _discounted_fit(y: np.ndarray, order: int, theta: float, dt: float) -> np.ndarray:
    """Least-squares polynomial (value, rate, acceleration at the newest sample) with weight theta^i on y[-1 - i]."""
    i = np.arange(len(y))
    t = -i * dt
    X = np.column_stack([t**p / math.factorial(p) for p in range(order + 1)])
    w = np.sqrt(theta**i)[:, None]
    return np.linalg.lstsq(X * w, y[::-1] * w, rcond=None)[0]


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("every", [1, 3])
def test_tracker_is_the_discounted_least_squares_fit(order, every):
    """On seeded noise (no polynomial at all), the tracker's state is the discounted LS fit, theta = exp(-2 pi f dt).

    This pins every gain: a gain off by any factor changes the state (the
    zero-lag tests above hold for any stable gains).
    """
    rng = np.random.default_rng(11)
    n_upd = 400
    y = rng.normal(0.0, 1e-3, (n_upd, 3))
    est = MasterEndEstimator(compensate_latency=True, filter_hz=F_HZ, period_s=T, order=order)
    _run(est, lambda j: y[j // every], n_upd * every - (every - 1), 0, every)
    dt = every * T
    fit = _discounted_fit(y, order, math.exp(-2 * math.pi * F_HZ * dt), dt)
    np.testing.assert_allclose(est.deviation_m, fit[0], rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(est.rate_m_s, fit[1], rtol=1e-8, atol=1e-12)
    if order == 2:
        np.testing.assert_allclose(est.accel_m_s2, fit[2], rtol=1e-8, atol=1e-9)
    else:
        np.testing.assert_array_equal(est.accel_m_s2, 0.0)


def test_without_a_filter_the_delayed_value_is_held():
    """filter_hz = None: the deviation is the last measurement's, not carried forward (a ramp then lags by the latency)."""
    sig = _ramp(0.05)
    est = MasterEndEstimator(compensate_latency=True, filter_hz=None, period_s=T)
    _run(est, sig, 200, latency=10)
    np.testing.assert_allclose(est.deviation_m, sig(189), rtol=1e-12)
