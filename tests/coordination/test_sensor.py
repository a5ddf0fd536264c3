"""The laser sensor model and the latency-compensated master-end estimate."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm.coordination import LaserSensor, MasterEndEstimator, Measurement, SensorConfig, transform
from dualarm.errors import ConfigError

T = 1e-3


def test_relative_measurement_in_sensor_frame():
    s = LaserSensor(SensorConfig(), T)
    T_sensor = transform([1.0, 2.0, 3.0], [0.0, 0.0, np.pi / 2])
    s.acquire(0, T_sensor, [1.0, 2.1, 3.0])  # 0.1 m along world y = sensor x
    m = s.poll(0)
    np.testing.assert_allclose(m.position_m, [0.1, 0.0, 0.0], atol=1e-12)
    assert m.acquired_k == 0


def test_latency_rate_and_newest_only():
    s = LaserSensor(SensorConfig(rate_hz=250.0, latency_s=0.006), T)
    delivered = {}
    for k in range(40):
        s.acquire(k, np.eye(4), [0.0, 0.0, 0.01 * k])
        m = s.poll(k)
        if m is not None:
            delivered[k] = m.acquired_k
    # every 4th sample acquired, each delivered 6 samples later
    assert delivered == {k: k - 6 for k in range(6, 40) if (k - 6) % 4 == 0}


def test_noise_and_dropout_statistics_and_seed():
    cfg = SensorConfig(noise_std_m=2e-5, dropout_probability=0.1)
    s = LaserSensor(cfg, T, seed=3)
    vals = []
    for k in range(20000):
        s.acquire(k, np.eye(4), [0.05, 0.0, 0.0])
        m = s.poll(k)
        if m is not None:
            vals.append(m.position_m)
    vals = np.array(vals)
    assert s.dropped / s.acquired == pytest.approx(0.1, abs=0.01)
    assert np.std(vals[:, 1]) == pytest.approx(2e-5, rel=0.03)
    assert np.mean(vals[:, 0]) == pytest.approx(0.05, abs=1e-6)
    # same seed, same sequence; reset replays it
    s2 = LaserSensor(cfg, T, seed=3)
    s.reset()
    for k in range(50):
        for x in (s, s2):
            x.acquire(k, np.eye(4), [0.05, 0, 0])
        a, b = s.poll(k), s2.poll(k)
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a.position_m, b.position_m)


def test_max_range():
    s = LaserSensor(SensorConfig(max_range_m=0.2), T)
    s.acquire(0, np.eye(4), [0.3, 0, 0])
    assert s.poll(0) is None and s.out_of_range == 1


@pytest.mark.parametrize(
    "cfg, field",
    [
        (SensorConfig(rate_hz=2000.0), "rate_hz"),
        (SensorConfig(latency_s=-1.0), "latency_s"),
        (SensorConfig(noise_std_m=-1.0), "noise_std_m"),
        (SensorConfig(dropout_probability=1.0), "dropout_probability"),
        (SensorConfig(max_range_m=0.0), "max_range_m"),
    ],
)
def test_sensor_validation(cfg, field):
    with pytest.raises(ConfigError, match=field):
        LaserSensor(cfg, T)


def test_estimator_uses_sensor_pose_of_the_acquisition_instant():
    """Compensated: a late measurement + the sensor pose *then* gives the true deviation.  Naive: it does not."""
    poses = {j: transform([0.01 * j, 0, 0]) for j in range(20)}  # the slave moves 10 mm per sample
    plan = {j: np.array([0.02 * j + 0.05, 0.0, 0.0]) for j in range(20)}  # master plan: 50 mm ahead, faster
    true_dev = np.array([0.0, 0.002, 0.0])
    j, k = 5, 10
    m = Measurement(j, plan[j] + true_dev - poses[j][:3, 3])
    good = MasterEndEstimator(True)
    np.testing.assert_allclose(good.update(k, m, poses.__getitem__, plan.__getitem__), true_dev, atol=1e-15)
    assert good.age_samples == 5
    naive = MasterEndEstimator(False)
    d = naive.update(k, m, poses.__getitem__, plan.__getitem__)
    assert abs(d[0]) > 0.04  # mixes in the relative motion of 5 samples (50 mm)
    # no measurement: the estimate is held and ages
    np.testing.assert_allclose(good.update(k + 1, None, poses.__getitem__, plan.__getitem__), true_dev)
    assert good.age_samples == 6


def test_relative_orientation_and_its_noise():
    from dualarm.coordination.frames import exp_so3, log_so3, rotation_angle

    R_sensor = exp_so3([0.1, -0.3, 0.2])
    R_target = exp_so3([0.5, 0.1, -0.2])
    s = LaserSensor(SensorConfig(), T)
    s.acquire(0, _pose(R_sensor), [0.0, 0.0, 0.05], R_target)
    m = s.poll(0)
    np.testing.assert_allclose(R_sensor @ m.rotation, R_target, atol=1e-12)
    noisy = LaserSensor(SensorConfig(orientation_noise_std_rad=1e-3), T, seed=1)
    angles = []
    for k in range(3000):
        noisy.acquire(k, _pose(R_sensor), [0.0, 0.0, 0.05], R_target)
        mk = noisy.poll(k)
        angles.append(log_so3(mk.rotation @ (R_sensor.T @ R_target).T))
    # each rotation-vector component has the configured standard deviation
    assert np.std(np.array(angles), axis=0) == pytest.approx([1e-3] * 3, rel=0.05)
    assert rotation_angle(R_target, R_target) == pytest.approx(0.0, abs=1e-7)


def _pose(R):
    Tm = np.eye(4)
    Tm[:3, :3] = R
    return Tm


def test_estimator_orientation_deviation():
    from dualarm.coordination.frames import exp_so3

    R_plan = exp_so3([0.0, 0.2, 0.0])
    dev = exp_so3([0.01, 0.0, -0.02])  # the master is off its planned orientation by this
    R_sensor = exp_so3([0.3, 0.0, 0.1])
    m = Measurement(3, np.zeros(3), R_sensor.T @ (dev @ R_plan))
    e = MasterEndEstimator(True)
    e.update(5, m, lambda j: _pose(R_sensor), lambda j: np.zeros(3), lambda j: R_plan)
    np.testing.assert_allclose(e.deviation_R, dev, atol=1e-12)


# ------------------------------------------------------- non-finite frames (fault injection)
def test_a_non_finite_frame_is_dropped_and_counted_never_delivered():
    cfg = SensorConfig(rate_hz=500.0, latency_s=0.004, noise_std_m=1e-5, dropout_probability=0.2)
    clean, faulty = LaserSensor(cfg, T, seed=9), LaserSensor(cfg, T, seed=9)
    faults = {10: [np.nan, 0.0, 0.0], 12: [0.0, np.inf, 0.0], 14: [0.0, 0.0, -np.inf], 16: [1e-3, -2e-3, 0.5e-3], 17: [np.nan] * 3}
    faulty.set_frame_faults(faults)
    got_clean, got_faulty = {}, {}
    for k in range(400):
        for s, got in ((clean, got_clean), (faulty, got_faulty)):
            s.acquire(k, np.eye(4), [0.0, 0.0, 0.1], np.eye(3))
            m = s.poll(k)
            if m is not None:
                got[m.acquired_k] = m.position_m
    # the clean sensor's frames at the faulted samples (17 is off the 500 Hz rate: not acquired, no effect)
    hit = [j for j in (10, 12, 14) if j in got_clean]
    assert hit, "the seed must deliver some of the faulted frames"
    for j in hit:
        assert j not in got_faulty
    assert faulty.non_finite == len(hit) and faulty.dropped == clean.dropped + len(hit)
    assert clean.non_finite == 0 and faulty.acquired == clean.acquired
    # a finite fault is an exact offset; every other frame is the clean one (the random numbers are not shifted)
    if 16 in got_clean:
        np.testing.assert_array_equal(got_faulty[16], got_clean[16] + np.array([1e-3, -2e-3, 0.5e-3]))
    for j, p in got_faulty.items():
        assert np.all(np.isfinite(p))
        if j != 16:
            np.testing.assert_array_equal(p, got_clean[j])
    assert set(got_faulty) == set(got_clean) - set(hit)
    # the faults survive reset (a repeated run sees them again), and can be cleared
    faulty.reset()
    assert faulty.non_finite == 0
    offs = faulty.frame_fault_offsets(20)
    assert np.isnan(offs[10, 0]) and np.isinf(offs[12, 1]) and not offs[:10].any()
    faulty.set_frame_faults(None)
    assert not faulty.frame_fault_offsets(20).any()


def test_a_non_finite_orientation_is_dropped_too():
    s = LaserSensor(SensorConfig(), T)
    R = np.eye(3)
    R[0, 1] = np.nan
    s.acquire(0, np.eye(4), [0.0, 0.0, 0.1], R)
    assert s.poll(0) is None and s.non_finite == 1 and s.dropped == 1


@pytest.mark.parametrize(
    "faults, match",
    [({-1: [0, 0, 0]}, "integer >= 0"), ({1.5: [0, 0, 0]}, "integer >= 0"), ({3: [0, 0]}, "sample 3: offset must have 3")],
)
def test_frame_fault_validation(faults, match):
    with pytest.raises(ConfigError, match=match) as ei:
        LaserSensor(SensorConfig(), T).set_frame_faults(faults)
    assert ei.value.field == "frame_faults"


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_estimator_refuses_a_non_finite_measurement_as_none(bad):
    """A sensor that is not ours may deliver NaN: the estimator treats it as no measurement and stays finite."""
    plan = lambda j: np.array([0.5, 0.0, 0.2]) + 1e-4 * j  # noqa: E731
    pose = lambda j: np.eye(4)  # noqa: E731
    outs = []
    for kind in ("bad", "none"):
        est = MasterEndEstimator(filter_hz=20.0, period_s=T)
        for k in range(30):
            meas = Measurement(k, plan(k) + np.array([1e-3, 0.0, 0.0]))
            if k == 17:
                meas = Measurement(k, np.array([bad, 0.0, 0.0])) if kind == "bad" else None
            est.update(k, meas, pose, plan)
        outs.append((est.deviation_m.copy(), est.rate_m_s.copy(), est.updates, est.rejected))
    np.testing.assert_array_equal(outs[0][0], outs[1][0])
    np.testing.assert_array_equal(outs[0][1], outs[1][1])
    assert np.all(np.isfinite(outs[0][0])) and outs[0][2] == outs[1][2] == 29
    assert (outs[0][3], outs[1][3]) == (1, 0)
    # a non-finite orientation is refused the same way
    est = MasterEndEstimator()
    R = np.eye(3)
    R[2, 2] = bad
    est.update(0, Measurement(0, plan(0), R), pose, plan, lambda j: np.eye(3))
    assert est.rejected == 1 and est.updates == 0 and np.all(np.isfinite(est.deviation_R))


@pytest.mark.parametrize("seed", [0, 1, 12345])
def test_draws_are_numpys_stream_bit_for_bit(seed):
    """The compiled draws against the Generator called from Python (two normal triples and a uniform per acquisition)."""
    cfg = SensorConfig(noise_std_m=2e-5, orientation_noise_std_rad=3e-4, dropout_probability=0.2)
    s = LaserSensor(cfg, 1e-3, seed=seed)
    noise, rot, drop = s.draws(500)
    rng = np.random.default_rng(seed)
    for i in range(500):
        np.testing.assert_array_equal(noise[i], rng.normal(0.0, 1.0, 3) * 2e-5)
        np.testing.assert_array_equal(rot[i], rng.normal(0.0, 1.0, 3) * 3e-4)
        assert drop[i] == (rng.random() < 0.2)
    # the generator moved on exactly as far: one acquisition more draws the next numbers
    n1, r1, d1 = s._draw()
    np.testing.assert_array_equal(n1, rng.normal(0.0, 1.0, 3) * 2e-5)
    np.testing.assert_array_equal(r1, rng.normal(0.0, 1.0, 3) * 3e-4)
    assert d1 == (rng.random() < 0.2)
    assert 0.1 < drop.mean() < 0.3
