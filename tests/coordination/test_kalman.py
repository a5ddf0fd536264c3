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
    """A bank of independent Kalman filters per axis, in matrices: drift + one or two oscillators a model."""

    def __init__(self, freqs_hz, R, qd, qo, p0):
        self.models = [(2 * np.pi * f,) for f in freqs_hz]
        self.R, self.qd, self.qo, self.p0 = R, qd, qo, p0
        self.x = None
        self.P = [np.diag([p0[0], p0[1], p0[2], p0[2]]) for _ in self.models]
        self.logw = np.zeros((3, len(self.models)))

    @staticmethod
    def H(n):
        return np.array([[1.0, 0.0] + [1.0, 0.0] * ((n - 2) // 2)])

    def F(self, ws, dt):
        F = np.zeros((2 + 2 * len(ws),) * 2)
        F[:2, :2] = [[1, dt], [0, 1]]
        for i, w in enumerate(ws):
            c, s = math.cos(w * dt), math.sin(w * dt)
            F[2 + 2 * i : 4 + 2 * i, 2 + 2 * i : 4 + 2 * i] = [[c, s], [-s, c]]
        return F

    def Q(self, n, dt):
        Q = np.diag([0.0, 0.0] + [self.qo * dt] * (n - 2))
        Q[:2, :2] = self.qd * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        return Q

    def set_pairs(self, pairs_hz, M, axis):
        """The two-oscillator models (replacing any) from axis' best model: a pair whole, or one oscillator into the nearer slot, the other at rest."""
        src = int(np.argmax(self.logw[axis]))
        Ps, xs, lw = self.P[src], [self.x[c][src] for c in range(3)], self.logw[:, src].copy()
        del self.models[M:], self.P[M:]
        self.logw = self.logw[:, :M]
        xl = [list(self.x[c][:M]) for c in range(3)]
        f_src = self.models[src][0] / (2 * np.pi) if src < M else None
        for f1, f2 in pairs_hz:
            if f_src is None:
                idx = [0, 1, 2, 3, 4, 5]
                P = Ps.copy()
            else:
                idx = [0, 1, 2, 3] if abs(math.log(f_src / pairs_hz[4][0])) <= abs(math.log(f_src / pairs_hz[4][1])) else [0, 1, 4, 5]
                P = np.diag([self.p0[2]] * 6)
                P[np.ix_(idx, idx)] = Ps
            self.P.append(P)
            self.models.append((2 * np.pi * f1, 2 * np.pi * f2))
            for c in range(3):
                x = np.zeros(6)
                x[idx] = xs[c]
                xl[c].append(x)
        self.x = xl
        self.logw = np.c_[self.logw, np.repeat(lw[:, None] - math.log(len(pairs_hz)), len(pairs_hz), axis=1)]

    def update(self, t, z):
        z = np.asarray(z, dtype=float)
        if self.x is None:
            self.x = [[np.r_[z[c], 0.0, 0.0, 0.0] for _ in self.models] for c in range(3)]
            self.t = t
            return
        dt = t - self.t
        self.t = t
        for i, ws in enumerate(self.models):
            n = 2 + 2 * len(ws)
            F, H = self.F(ws, dt), self.H(n)
            P = F @ self.P[i] @ F.T + self.Q(n, dt)
            S = (H @ P @ H.T)[0, 0] + self.R
            K = P @ H.T / S
            self.P[i] = (np.eye(n) - K @ H) @ P
            for c in range(3):
                x = F @ self.x[c][i]
                r = z[c] - (H @ x)[0]
                self.x[c][i] = x + K[:, 0] * r
                self.logw[c, i] += -0.5 * (math.log(S) + r * r / S)
        self.logw = np.maximum(self.logw - self.logw.max(axis=1, keepdims=True), kb.LOGW_FLOOR)

    def predict(self, tau):
        """Mixture mean and variance per axis, tau s after the last measurement: (3,), (3,)."""
        mean, var = np.zeros(3), np.zeros(3)
        for c in range(3):
            w = np.exp(self.logw[c])
            w /= w.sum()
            mus, ss = [], []
            for i, ws in enumerate(self.models):
                n = 2 + 2 * len(ws)
                F, H = self.F(ws, tau), self.H(n)
                mus.append((H @ F @ self.x[c][i])[0])
                ss.append((H @ (F @ self.P[i] @ F.T + self.Q(n, tau)) @ H.T)[0, 0])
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


def bank(noise=2e-5, horizon=50, every=1, shrink=True, qd=1e-8, qo=1e-8, models=16, band=(0.5, 12.0), latency=0):
    return MasterEndEstimator(True, None, T, kind="kalman", noise_std_m=noise, horizon_samples=horizon, measure_every=every,
                              drift_psd=qd, vibration_psd=qo, models=models, band_hz=band, shrink=shrink, latency_samples=latency)


def test_bank_equals_textbook_filter_on_late_irregular_and_dropped_measurements():
    rng = np.random.default_rng(12)
    est = bank(noise=3e-5, models=7, qd=1e-6, qo=1e-7)
    exact(est)
    est._cfg[kb.C0 + kb.C_SSTOL] = 0.0  # every covariance propagated
    est._cfg[kb.C0 + kb.C_SPEC] = 0.0  # one-oscillator models only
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
        compare(est, ref, k, rtol=1e-10)
        checked += 1
    assert checked > 80


def exact(est):
    """The bank's own mixture, every model in its trajectory, not shrunk, not weighed against holding or the plan."""
    for key in (kb.C_SKIP, kb.C_WSKIP, kb.C_SHRINK, kb.C_ETC):
        est._cfg[kb.C0 + key] = 0.0


def compare(est, ref, k, rtol, atol_m=1e-16):
    """Kernel against textbook: covariances to rtol, states and means to rtol or atol_m, std to 100 rtol; weights to 1e-9 nats or rtol."""
    M = len(est.freqs_hz)
    pb, xb, wb, _, _, _ = kb.block_offsets(M, int(est._cfg[kb.C0 + kb.C_L]))
    MT = M + kb.NP
    on = [m for m in range(MT) if est.state[pb + kb.MSZ * m + kb.MACT] != 0.0]
    assert len(on) == len(ref.models)
    for m in on:
        n = len(ref.P[m])
        o = pb + kb.MSZ * m
        np.testing.assert_allclose(est.state[o : o + 36].reshape(6, 6)[:n, :n], ref.P[m], rtol=rtol, atol=1e-20)
        for c in range(3):
            # the rate (m/s) to atol_m over a 50 ms horizon
            atol = np.r_[atol_m, atol_m / 0.05, [atol_m] * (n - 2)]
            err = np.abs(est.state[xb + 6 * (c * MT + m) :][:n] - ref.x[c][m])
            assert np.all(err <= atol + rtol * np.abs(ref.x[c][m])), (m, c, err)
    np.testing.assert_allclose(est.state[wb : wb + 3 * MT].reshape(3, MT)[:, on], ref.logw, rtol=rtol, atol=1e-9 if atol_m < 1e-12 else 1e-3)
    # now and over the horizon: the trajectory is the textbook mixture predicted from the last acquisition
    for h in (0.0, 7 * T, 50 * T):
        mean, var = ref.predict((k - ref.t / T) * T + h)
        np.testing.assert_allclose(est.deviation_at([h])[0], mean, rtol=10 * rtol, atol=max(1e-14, atol_m))
        np.testing.assert_allclose(est.prediction_std([h])[0], np.sqrt(var), rtol=100 * rtol, atol=1e-14)


def test_two_tones_add_two_oscillator_models_equal_to_the_textbook_filter_in_steady_state():
    """Regular 1 kHz laser, 20 ms late, 0.15 mm at 2 Hz + 0.1 mm at 7 Hz on z: the spectrum's two peaks start the pairs; steady-state gains.

    A steady model keeps its covariance while the textbook's still creeps
    toward the Riccati fixed point (relative 5e-3 here, the drift rate's), its gain relative
    1e-8 a step (it creeps on after): states and forecasts agree to 0.2 um on a 0.25 mm signal.
    """
    rng = np.random.default_rng(5)
    est = bank(noise=2e-5, models=32)
    exact(est)
    ref = TextbookMMAE(est.freqs_hz, (2e-5) ** 2, 1e-8, 1e-8, (1e-6, 1e-6, 1e-6))
    n, lat = 2500, 20
    t = np.arange(n) * T
    z = np.zeros((n, 3))
    z[:, 2] = 1.5e-4 * np.sin(2 * np.pi * 2 * t) + 1e-4 * np.sin(2 * np.pi * 7 * t)
    z += 2e-5 * rng.standard_normal((n, 3))
    M = len(est.freqs_hz)
    seeds, steady = 0, 0
    for k in range(n):
        if k < lat:
            step(est, k)
            continue
        seed = est.state[kb.KB + kb.K_SEED], est.pair_hz
        step(est, k, k - lat, z[k - lat])
        ref.update((k - lat) * T, z[k - lat])
        if est.pair_hz is not None and (seed[1] is None or not np.array_equal(seed[1], est.pair_hz)):
            ref.set_pairs(est.pair_hz, M, axis=2)
            seeds += 1
        pb = kb.block_offsets(M, int(est._cfg[kb.C0 + kb.C_L]))[0]
        steady = max(steady, int(sum(est.state[pb + kb.MSZ * m + kb.MSTEADY] for m in range(M + kb.NP))))
        if k % 100 == 0:
            compare(est, ref, k, rtol=5e-3, atol_m=2e-7)
    assert seeds >= 1 and steady >= M // 2  # the pairs were started, covariances went steady
    p = est.pair_hz[4]
    assert abs(p[0] - 2.0) < 0.2 and abs(p[1] - 7.0) < 0.7, p
    assert est.model_weights[2, M:].sum() > 0.99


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


@pytest.mark.parametrize("tones, case", [(1, c) for c in range(8)] + [(2, c) for c in range(6)])
def test_never_worse_than_not_tracking(tones, case):
    """Random vibration frequencies in the bank's band (0.5-12 Hz; two tones at least 1.5x apart), amplitudes and latency (0-80 ms).

    The prediction over latency + 25 ms, from 1 s on.
    """
    rng = np.random.default_rng(100 * tones + case)
    lat = int(rng.uniform(0, 80))
    noise = 2e-5
    n, lead = 4000, 25
    t = np.arange(n) * T
    d = np.zeros(n)
    fs = [rng.uniform(0.5, 12.0)]
    if tones == 2:
        fs.append(rng.uniform(fs[0] * 1.5, 12.0) if fs[0] * 1.5 < 12.0 else rng.uniform(0.5, fs[0] / 1.5))
    for f in fs:
        d += rng.uniform(0.02e-3, 0.5e-3 / tones) * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    f, A = fs, np.sqrt(2) * d.std()
    z = d + noise * rng.standard_normal(n)
    est = bank(noise=noise, models=32, latency=lat)  # the scenarios' bank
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
    assert rms < none, f"f {np.round(f, 2)} Hz, A {A * 1e3:.3f} mm, latency {lat} ms: {rms * 1e3:.4f} mm vs {none * 1e3:.4f} mm"


def test_estimator_kinds_and_their_contradictions():
    assert MasterEndEstimator().kind == "hold" and MasterEndEstimator(filter_hz=5.0).kind == "polynomial"
    with pytest.raises(ValueError, match="filter_hz is for kind 'polynomial' only"):
        MasterEndEstimator(filter_hz=5.0, kind="kalman")
    with pytest.raises(ValueError, match="needs filter_hz"):
        MasterEndEstimator(kind="polynomial")
    with pytest.raises(AttributeError, match="model_weights"):
        MasterEndEstimator().model_weights


def test_oscillator_tables_give_the_mixture_the_same_numbers_as_its_own_trig():
    """At a whole number of samples the mixture takes each oscillator's cos/sin from its model's table: the same to the bit
    as the trig it computes a hair off the grid (there to 1e-12), and the tables hold cos/sin(omega i T) exactly."""
    est = bank(noise=2e-5, models=8)
    rng = np.random.default_rng(4)
    for k in range(300):
        step(est, k, k, 2e-4 * np.sin(2 * np.pi * 3 * k * T) + 2e-5 * rng.standard_normal(3))
    st, cfg = est.state, est._cfg
    L = int(cfg[kb.C0 + kb.C_L])
    for m in (0, 5):
        tab = kb.table_offset(cfg, m)
        w = cfg[kb.C0 + kb.C_OMEGA + m]
        assert np.array_equal(st[tab : tab + L], [math.cos(w * (i * T)) for i in range(L)])
        assert np.array_equal(st[tab + L : tab + 2 * L], [math.sin(w * (i * T)) for i in range(L)])
    for i in (1, 26, L - 1):
        for c in range(3):
            on = kb.mixture_at(st, cfg, i * T, c)
            off = kb.mixture_at(st, cfg, np.nextafter(i * T, 1.0), c)
            np.testing.assert_allclose(on, off, rtol=1e-12, atol=1e-30)


def test_the_register_covariance_updates_equal_the_loop_over_fs_blocks_bit_for_bit():
    """_full_update4 / _full_update6 (one and two oscillators) against _full_update_loop, the same update written as
    loops over F's 2x2 blocks: the model's whole block (P, gain, S, log S, steady flag, dt, cos/sin) equal to the bit,
    for random covariances, a new and a repeated dt, and the steady-state check on and off."""
    from dualarm.coordination import kalman_model as km

    est = bank(noise=3e-5, models=4)
    cfg0 = est._cfg.copy()
    pb, _xb, _wb, _sp, sc = km._layout(cfg0)
    rng = np.random.default_rng(21)
    for n, fast in ((4, km._full_update4), (6, km._full_update6)):
        for trial in range(6):
            st = est.state.copy()
            cfg = cfg0.copy()
            cfg[km.C0 + km.C_SSTOL] = 0.0 if trial % 2 else 1e-3
            o = pb + km.MSZ * (trial % 4)
            G = rng.standard_normal((n, n)) * 1e-4
            P = np.zeros((6, 6))
            P[:n, :n] = G @ G.T + 1e-9 * np.eye(n)
            st[o : o + 36] = P.ravel()
            dt = T * (1 + trial // 2)
            st[o + km.MDT] = dt if trial >= 3 else 0.0  # a repeated dt (the steady check applies) or a new one
            wa, wb = 2 * np.pi * rng.uniform(1, 8), 2 * np.pi * rng.uniform(8, 12)
            ca, sa, cb, sb = math.cos(wa * dt), math.sin(wa * dt), math.cos(wb * dt), math.sin(wb * dt)
            a, b = st.copy(), st.copy()
            fast(a, cfg, o, dt, ca, sa, cb, sb)
            km._full_update_loop(b, cfg, o, n, dt, ca, sa, cb, sb, sc)
            assert np.array_equal(a[o : o + km.MSZ], b[o : o + km.MSZ]), (n, trial)
            assert not np.array_equal(a[o : o + 36], st[o : o + 36]), (n, trial)  # it did update
