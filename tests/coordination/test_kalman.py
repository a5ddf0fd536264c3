"""The Kalman bank against a textbook matrix Kalman filter, closed forms, and never worse than not tracking.

The reference filter here is written from the textbook (Bar-Shalom, Li &
Kirubarajan 2001, eqs. 5.2.3-5.2.4 and the MMAE weights of sec. 11.6.2) in
plain NumPy matrices: F, Q, H, R built anew, P predicted as F P F' + Q,
the gain P H' S^-1; nothing shared with the kernels but the model's
definition.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualarm.coordination import kalman as kb
from dualarm.coordination.estimator import MasterEndEstimator, estimator_step

T = 1e-3
Z3, I3, I4 = np.zeros(3), np.eye(3), np.eye(4)


class TextbookMMAE:
    """A bank of independent 4-state Kalman filters per axis, in matrices."""

    def __init__(self, freqs_hz, R, qd, qo, p0):
        self.w = 2 * np.pi * np.asarray(freqs_hz)
        self.R, self.qd, self.qo = R, qd, qo
        self.x = None
        self.P = np.array([np.diag([p0[0], p0[1], p0[2], p0[2]]) for _ in self.w])
        self.logw = np.zeros((3, len(self.w)))
        self.H = np.array([[1.0, 0.0, 1.0, 0.0]])

    def F(self, w, dt):
        c, s = math.cos(w * dt), math.sin(w * dt)
        return np.array([[1, dt, 0, 0], [0, 1, 0, 0], [0, 0, c, s], [0, 0, -s, c]], dtype=float)

    def Q(self, dt):
        q, o = self.qd, self.qo
        return np.array([[q * dt**3 / 3, q * dt**2 / 2, 0, 0], [q * dt**2 / 2, q * dt, 0, 0], [0, 0, o * dt, 0], [0, 0, 0, o * dt]])

    def update(self, t, z):
        z = np.asarray(z, dtype=float)
        if self.x is None:
            self.x = np.zeros((3, len(self.w), 4))
            self.x[:, :, 0] = z[:, None]
            self.t = t
            return
        dt = t - self.t
        self.t = t
        for i, w in enumerate(self.w):
            F = self.F(w, dt)
            P = F @ self.P[i] @ F.T + self.Q(dt)
            S = (self.H @ P @ self.H.T)[0, 0] + self.R
            K = P @ self.H.T / S
            self.P[i] = (np.eye(4) - K @ self.H) @ P
            for c in range(3):
                x = F @ self.x[c, i]
                r = z[c] - (self.H @ x)[0]
                self.x[c, i] = x + K[:, 0] * r
                self.logw[c, i] += -0.5 * (math.log(S) + r * r / S)
        self.logw = np.maximum(self.logw - self.logw.max(axis=1, keepdims=True), kb.LOGW_FLOOR)

    def predict(self, tau):
        """Mixture mean and variance per axis, tau s after the last measurement: (3,), (3,)."""
        mean, var = np.zeros(3), np.zeros(3)
        for c in range(3):
            w = np.exp(self.logw[c])
            w /= w.sum()
            mus, ss = [], []
            for i, om in enumerate(self.w):
                F = self.F(om, tau)
                mus.append((self.H @ F @ self.x[c, i])[0])
                ss.append((self.H @ (F @ self.P[i] @ F.T + self.Q(tau)) @ self.H.T)[0, 0])
            mus, ss = np.array(mus), np.array(ss)
            mean[c] = w @ mus
            var[c] = w @ (ss + mus**2) - mean[c] ** 2
        return mean, var


def step(est, k, j=None, z=None):
    """One sample of the estimator kernel: a deviation z (3,) acquired at j delivered at k, or nothing."""
    if z is None:
        estimator_step(est.state, est._cfg, k, False, 0, Z3, I3, False, I4, Z3, I3, False, np.empty((3, 3)))
    else:
        estimator_step(est.state, est._cfg, k, True, j, np.asarray(z, dtype=float), I3, False, I4, Z3, I3, False, np.empty((3, 3)))


def bank(noise=2e-5, horizon=50, every=1, shrink=True, qd=1e-8, qo=1e-8, models=16, band=(0.5, 12.0)):
    return MasterEndEstimator(True, None, T, kind="kalman", noise_std_m=noise, horizon_samples=horizon, measure_every=every,
                              drift_psd=qd, vibration_psd=qo, models=models, band_hz=band, shrink=shrink)


def test_bank_equals_textbook_filter_on_late_irregular_and_dropped_measurements():
    rng = np.random.default_rng(12)
    est = bank(noise=3e-5, models=7, qd=1e-6, qo=1e-7)
    est._cfg[kb.C0 + kb.C_SKIP] = 0.0  # every model in the trajectory: the exact mixture
    est._cfg[kb.C0 + kb.C_SHRINK] = 0.0
    ref = TextbookMMAE(est.freqs_hz, (3e-5) ** 2, 1e-6, 1e-7, (1e-6, 1e-6, 1e-6))
    lat = 13
    n = 900
    t = np.arange(n) * T
    truth = np.c_[2e-4 * np.sin(2 * np.pi * 2.3 * t), 1e-4 * np.cos(2 * np.pi * 0.7 * t) + 0.01 * t, -5e-5 * t]
    # irregular acquisitions (1..6 samples apart), some dropped, each delivered lat samples late
    acq, j = [], 0
    while j < n - lat:
        if rng.random() > 0.2:
            acq.append(j)
        j += int(rng.integers(1, 7))
    delivered = {j + lat: j for j in acq}
    z = truth + 3e-5 * rng.standard_normal((n, 3))
    M = len(est.freqs_hz)
    pb, xb, wb, tb, _ = kb.block_offsets(M, int(est._cfg[kb.C0 + kb.C_L]))
    checked = 0
    for k in range(n):
        if k in delivered:
            ja = delivered[k]
            step(est, k, ja, z[ja])
            ref.update(ja * T, z[ja])
        else:
            step(est, k)
        if ref.x is None or k % 7:
            continue
        np.testing.assert_allclose(est.state[xb : xb + 12 * M].reshape(3, M, 4), ref.x, rtol=1e-10, atol=1e-16)
        np.testing.assert_allclose(est.state[pb : pb + 16 * M].reshape(M, 4, 4), ref.P, rtol=1e-10, atol=1e-20)
        np.testing.assert_allclose(est.state[wb : wb + 3 * M].reshape(3, M), ref.logw, rtol=1e-10, atol=1e-9)
        # now and over the horizon: the trajectory is the textbook mixture predicted from the last acquisition
        for h in (0.0, 7 * T, 50 * T):
            mean, var = ref.predict((k - ref.t / T) * T + h)
            np.testing.assert_allclose(est.deviation_at([h])[0], mean, rtol=1e-9, atol=1e-14)
            np.testing.assert_allclose(est.prediction_std([h])[0], np.sqrt(var), rtol=1e-8, atol=1e-14)
        checked += 1
    assert checked > 80


def test_sinusoid_at_a_bank_frequency_is_predicted_with_vanishing_error():
    est = bank(noise=0.0, qo=1e-13, qd=1e-12, shrink=False)
    i = 9
    w = 2 * np.pi * est.freqs_hz[i]
    A = 2e-4
    n, h = 3000, 50
    errs = []
    for k in range(n):
        step(est, k, k, [A * math.sin(w * k * T + 0.3), 0.0, 0.0])
        if k > n - 500:
            errs.append(est.deviation_at([h * T])[0, 0] - A * math.sin(w * (k + h) * T + 0.3))
    assert np.max(np.abs(errs)) < 1e-3 * A
    assert est.model_weights[0, i] > 0.99  # the bank found the frequency


def test_ramp_is_carried_by_the_drift():
    est = bank(noise=0.0, shrink=False, qo=1e-14)
    n, h = 2000, 50
    v = np.array([0.01, -0.004, 0.002])  # m/s
    for k in range(n):
        step(est, k, k, 1e-3 + v * k * T)
    pred = est.deviation_at([h * T])[0]
    np.testing.assert_allclose(pred, 1e-3 + v * (n - 1 + h) * T, rtol=1e-6, atol=0)  # a 21 mm ramp to 0.02 um
    np.testing.assert_allclose(est.rate_m_s, v, rtol=1e-4)


def test_prediction_std_grows_over_the_horizon_and_is_infinite_before_any_measurement():
    est = bank()
    assert np.all(np.isinf(est.prediction_std([0.0, 0.05])))
    rng = np.random.default_rng(3)
    for k in range(500):
        step(est, k, k, 2e-4 * np.sin(2 * np.pi * 3 * k * T) + 2e-5 * rng.standard_normal(3))
    s = est.prediction_std(np.linspace(0, 0.05, 11))[:, 0]
    assert np.all(np.diff(s) > 0) and s[0] < 2e-5  # below the laser's noise now, growing with the horizon
    assert np.all(MasterEndEstimator(filter_hz=20.0).prediction_std([0.0, 0.05]) == 0.0)


@pytest.mark.parametrize("case", range(8))
def test_never_worse_than_not_tracking(case):
    """Random vibration frequency in the bank's band (0.5-12 Hz), amplitude and latency (0-80 ms): prediction over latency + 25 ms."""
    rng = np.random.default_rng(100 + case)
    f, A, lat = rng.uniform(0.5, 12.0), rng.uniform(0.02e-3, 0.5e-3), int(rng.uniform(0, 80))
    noise = 2e-5
    n, lead = 4000, 25
    t = np.arange(n) * T
    d = A * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    z = d + noise * rng.standard_normal(n)
    est = bank(noise=noise)
    pred = np.zeros(n)
    for k in range(n):
        if k >= lat:
            step(est, k, k - lat, [z[k - lat], 0.0, 0.0])
        else:
            step(est, k)
        pred[k] = est.deviation_at([lead * T])[0, 0]
    s = slice(1000, n - lead)
    err = d[1000 + lead :] - pred[s]
    rms, none = np.sqrt(np.mean(err**2)), np.sqrt(np.mean(d[1000 + lead :] ** 2))
    assert rms < none, f"f {f:.2f} Hz, A {A * 1e3:.3f} mm, latency {lat} ms: {rms * 1e3:.4f} mm vs {none * 1e3:.4f} mm"


def test_estimator_kinds_and_their_contradictions():
    assert MasterEndEstimator().kind == "hold" and MasterEndEstimator(filter_hz=5.0).kind == "polynomial"
    with pytest.raises(ValueError, match="filter_hz is for kind 'polynomial' only"):
        MasterEndEstimator(filter_hz=5.0, kind="kalman")
    with pytest.raises(ValueError, match="needs filter_hz"):
        MasterEndEstimator(kind="polynomial")
    with pytest.raises(AttributeError, match="model_weights"):
        MasterEndEstimator().model_weights
