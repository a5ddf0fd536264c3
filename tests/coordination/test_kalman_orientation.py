"""The orientation deviation's Kalman bank (sensor.kalman_orientation): the position bank's kernels on the rotation vector.

An independent check of the plumbing: the orientation's block sits after the
position's in one state array and its settings after the position's, so a
position-only estimator fed the same rotation vectors (read as metres, in the
units the orientation's settings are scaled from: 1 deg for 1 mm) must give
the same forecasts, times the scale.  Then the forecast against the truth on a
one-tone angular vibration seen 20 ms late, against holding the last
measurement and against not tracking at all.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dualarm.coordination.estimator import MasterEndEstimator, estimator_step
from dualarm.coordination.kalman_orientation import orientation_rows_into

T = 1e-3
U = math.radians(1.0) / 1e-3  # rad of the orientation's bank per m of the position's
I3, I4, Z3 = np.eye(3), np.eye(4), np.zeros(3)
R_PLAN = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()  # the planned orientation, constant


def _tone(n, amp_deg=0.2, f_hz=3.0, axis=(1.0, 0.0, 0.5), noise_deg=0.01, seed=3):
    t = np.arange(n) * T
    u = np.asarray(axis) / np.linalg.norm(axis)
    truth = math.radians(amp_deg) * np.sin(2 * np.pi * f_hz * t)[:, None] * u
    meas = truth + np.random.default_rng(seed).normal(0.0, math.radians(noise_deg), truth.shape)
    return truth, meas


def _feed(est, meas, latency, twin=None):
    """Frames acquired every sample, delivered ``latency`` samples late (the measured orientation plan-turned: exp(w) R_plan).

    Returns per sample the deviation's rotation vector now (rad), and the twin's position deviation now (m) if given."""
    now, tw = [], []
    for k in range(len(meas)):
        j = k - latency
        if j >= 0:
            R = Rotation.from_rotvec(meas[j]).as_matrix() @ R_PLAN
            estimator_step(est.state, est.settings, k, True, j, Z3, R, True, I4, Z3, R_PLAN, True, np.empty((3, 3)))
            if twin is not None:
                estimator_step(twin.state, twin.settings, k, True, j, meas[j] / U, I3, False, I4, Z3, I3, False, np.empty((3, 3)))
        else:
            estimator_step(est.state, est.settings, k, False, 0, Z3, I3, True, I4, Z3, R_PLAN, True, np.empty((3, 3)))
            if twin is not None:
                estimator_step(twin.state, twin.settings, k, False, 0, Z3, I3, False, I4, Z3, I3, False, np.empty((3, 3)))
        now.append(Rotation.from_matrix(est.deviation_R).as_rotvec())
        if twin is not None:
            tw.append(twin.deviation_m)
    return np.array(now), np.array(tw)


def _est(orientation=True, noise_deg=0.01, latency=20, models=16):
    return MasterEndEstimator(True, None, T, kind="kalman", noise_std_m=2e-5, horizon_samples=50, models=models,
                              latency_samples=latency, orientation=orientation, rot_noise_std_rad=math.radians(noise_deg))


def test_the_orientation_bank_is_the_position_bank_on_the_rotation_vector():
    _, meas = _tone(700)
    est = _est()
    twin = MasterEndEstimator(True, None, T, kind="kalman", noise_std_m=math.radians(0.01) / U, horizon_samples=50, models=16,
                              latency_samples=20)
    now, tw = _feed(est, meas, 20, twin)
    # the same filters in other units: the same forecasts to rounding (after the first frame; a 2 deg rotation at most)
    np.testing.assert_allclose(now[25:], tw[25:] * U, rtol=0, atol=1e-10)
    np.testing.assert_allclose(est.orientation_forecast([0.0, 0.02, 0.05]), twin.deviation_at([0.0, 0.02, 0.05]) * U, rtol=0, atol=1e-10)
    np.testing.assert_allclose(est.orientation_prediction_std([0.03]), twin.prediction_std([0.03]) * U, rtol=1e-6)
    # and the position's own bank never saw the rotation: it sits where it was (no measured position deviation)
    np.testing.assert_array_equal(est.deviation_m, np.zeros(3))


def test_the_forecast_beats_holding_and_not_tracking_on_a_one_tone_angular_vibration():
    n, lat = 2500, 20
    truth, meas = _tone(n)
    now, _ = _feed(_est(), meas, lat)
    held = np.vstack([np.zeros((lat, 3)), meas[: n - lat]])  # holding: the last measured deviation, 20 ms old
    after = slice(1000, n)  # after the bank's first second

    def rms(e):
        return float(np.sqrt(np.mean(np.sum(e[after] ** 2, axis=1))))

    amp = math.radians(0.2)
    e_bank, e_hold, e_none = rms(now - truth), rms(held - truth), rms(truth)
    assert e_bank < 0.15 * amp  # measured 0.06 x (holding 0.28 x, not tracking 0.71 x)
    assert e_bank < 0.3 * e_hold and e_bank < 0.3 * e_none
    # the horizon's rows: the reference's orientations are log(D_i Q), D_i the forecast (i + 1) periods ahead
    est = _est()
    _feed(est, meas[:1500], lat)
    Q = np.repeat(I3[None], 60, axis=0)
    out = np.zeros((50, 6))
    assert orientation_rows_into(est.state, est.settings, I4, Q, np.zeros((60, 3)), 0, T, out, True, np.empty((3, 3)), np.empty((3, 3)))
    k = 1499
    np.testing.assert_allclose(out[:, 3:], est.orientation_forecast((np.arange(50) + 1) * T), rtol=0, atol=1e-12)
    t_ahead = (k + 1 + np.arange(50)) * T
    truth_ahead = math.radians(0.2) * np.sin(2 * np.pi * 3.0 * t_ahead)[:, None] * (np.array([1.0, 0.0, 0.5]) / math.sqrt(1.25))
    assert np.sqrt(np.mean(np.sum((out[:, 3:] - truth_ahead) ** 2, axis=1))) < 0.2 * amp


def test_without_the_key_the_orientation_is_held_and_nothing_else_moves():
    from dualarm.coordination import estimator, kalman_orientation

    assert kalman_orientation.DEV_R == estimator.DEV_R  # the one layout, written in both
    _, meas = _tone(300)
    on, off = _est(True), _est(False)
    assert off.orientation_forecast([0.0]) is None and len(off.settings) < len(on.settings)
    now_off, _ = _feed(off, meas, 20)
    np.testing.assert_allclose(now_off[20:], meas[:280], rtol=0, atol=1e-12)  # the last measured deviation
    assert not orientation_rows_into(off.state, off.settings, I4, np.zeros((60, 3, 3)), np.zeros((60, 3)), 0, T,
                                     np.zeros((50, 6)), True, np.empty((3, 3)), np.empty((3, 3)))
    # the position's bank runs the same with or without the orientation's after it
    rng = np.random.default_rng(5)
    p = rng.normal(0.0, 1e-4, (300, 3))
    a, b = _est(True), _est(False)
    for e in (a, b):
        for k in range(300):
            R = Rotation.from_rotvec(meas[k]).as_matrix() @ R_PLAN
            estimator_step(e.state, e.settings, k, True, k, p[k], R, True, I4, Z3, R_PLAN, True, np.empty((3, 3)))
    np.testing.assert_array_equal(a.deviation_at([0.0, 0.01, 0.05]), b.deviation_at([0.0, 0.01, 0.05]))


def test_the_key_is_for_the_kalman_estimator_only(tmp_path, capsys):
    from dualarm.cli import main

    p = tmp_path / "s.toml"
    p.write_text('extends = "seam-line"\nname = "bad"\n[sensor]\nestimator = "hold"\nkalman_orientation = true\n')
    rc = main(["validate", str(p)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "sensor.kalman_orientation" in err[0], err


@pytest.mark.parametrize("bad", ["1", '"yes"'])
def test_the_key_is_a_boolean(tmp_path, capsys, bad):
    from dualarm.cli import main

    p = tmp_path / "s.toml"
    p.write_text(f'extends = "seam-line"\nname = "bad"\n[sensor]\nkalman_orientation = {bad}\n')
    rc = main(["validate", str(p)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "sensor.kalman_orientation" in err[0], err
