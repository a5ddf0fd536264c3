"""Tests of the PID baseline (dualarm.control.pid)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from dualarm.control.dmc import DMC
from dualarm.control.pid import (
    PID,
    PIDGains,
    sensitivity_peak,
    simulate_linear_loop,
    tune_pid,
    tuning_trajectory,
    ziegler_nichols_gains,
)
from dualarm.errors import ConfigError, MeasurementError

T = 1e-3


def first_order_step(lam: float, n: int) -> np.ndarray:
    """Unit-DC-gain first-order plant y(k+1) = lam*y(k) + (1-lam)*u(k): a_i = 1 - lam^(i+1)."""
    return 1.0 - lam ** (np.arange(n) + 1.0)


def second_order_step(f_hz: float = 8.0, zeta: float = 0.7, period_s: float = T, n: int = 150) -> np.ndarray:
    """Exact (ZOH) unit step response a_1..a_N of wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    wn = 2 * np.pi * f_hz
    ss = signal.tf2ss([wn**2], [1.0, 2 * zeta * wn, wn**2])
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete(ss, period_s, method="zoh")
    _, (y,) = signal.dstep((Ad, Bd, Cd, Dd, period_s), n=n + 1)
    return y.ravel()[1:]


class Recorder:
    """Wraps a controller and records its commands."""

    def __init__(self, ctrl):
        self.ctrl = ctrl
        self.u: list = []

    def reset(self, y0=None, u0=None):
        self.ctrl.reset(y0=y0, u0=u0)
        self.u = []

    def step(self, y, r):
        u = self.ctrl.step(y, r)
        self.u.append(u)
        return u


class Replay:
    """An open-loop 'controller' that plays a fixed command sequence."""

    def __init__(self, u):
        self.seq = np.asarray(u, dtype=float)
        self.k = 0

    def reset(self, y0=None, u0=None):
        self.k = 0

    def step(self, y, r):
        u = self.seq[self.k]
        self.k += 1
        return u


# ------------------------------------------------------------- plant model
def test_simulate_linear_loop_is_the_step_response_convolution_with_held_tail():
    rng = np.random.default_rng(1)
    a = np.cumsum(rng.uniform(0.0, 0.2, size=12))  # N = 12, non-trivial tail a_N
    K = 40  # longer than N: the held tail matters
    u = rng.normal(size=K)
    y0 = 0.3
    y = simulate_linear_loop(a, Replay(u), np.zeros(K), y0=y0, u0=y0)
    du = np.diff(np.concatenate([[y0], u]))
    expected = np.empty(K)
    for k in range(K):
        expected[k] = y0 + sum(a[min(k - 1 - j, a.size - 1)] * du[j] for j in range(k))
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e-12)
    assert y[0] == y0


# -------------------------------------------------------- closed-form cases
@pytest.mark.parametrize("kp", [0.5, 3.0, 8.0])
def test_p_only_offset_is_one_over_one_plus_kp(kp):
    lam = 0.9
    a = first_order_step(lam, 400)
    K = 600
    y = simulate_linear_loop(a, PID(kp, 0.0, 0.0, T), np.ones(K))
    # independent recursion of the same loop
    yr = np.zeros(K)
    for k in range(K - 1):
        yr[k + 1] = lam * yr[k] + (1 - lam) * kp * (1.0 - yr[k])
    np.testing.assert_allclose(y, yr, atol=1e-12)
    assert 1.0 - y[-1] == pytest.approx(1.0 / (1.0 + kp), abs=1e-9)


def test_p_only_offset_per_axis():
    kp = np.array([1.0, 3.0, 9.0])
    a = first_order_step(0.9, 400)
    r = np.tile([1.0, -2.0, 0.5], (600, 1))
    y = simulate_linear_loop(a, PID(kp, 0.0, 0.0, T, n_axes=3), r)
    np.testing.assert_allclose(r[-1] - y[-1], r[-1] / (1.0 + kp), atol=1e-9)


def test_integral_action_removes_steady_state_error():
    a = first_order_step(0.95, 400)
    r = np.full(2000, 0.7)
    y_p = simulate_linear_loop(a, PID(2.0, 0.0, 0.0, T), r)
    y_pi = simulate_linear_loop(a, PID(2.0, 40.0, 0.0, T), r)
    assert abs(r[-1] - y_p[-1]) > 0.2
    assert abs(r[-1] - y_pi[-1]) < 1e-9


def test_integral_action_on_second_order_plant():
    a = second_order_step()
    r = np.full(2500, 1.0)
    y_pd = simulate_linear_loop(a, PID(6.0, 0.0, 0.04, T), r)
    y_pid = simulate_linear_loop(a, PID(6.0, 95.0, 0.04, T), r)
    assert 1.0 - y_pd[-1] == pytest.approx(1.0 / (1.0 + 6.0 * a[-1]), rel=1e-6)
    assert abs(1.0 - y_pid[-1]) < 1e-6


# ------------------------------------------------------------- anti-windup
def _windup_run(anti_windup: bool):
    """PI on a slow first-order plant with a tight upper limit; returns y, u, integrator."""
    a = first_order_step(0.98, 500)  # time constant 50 ms
    # zero-cancelling PI (ki/kp = 1/tau): no overshoot while unsaturated
    pid = PID(4.0, 200.0, 0.0, T, u_max=1.3)
    pid._anti_windup = anti_windup
    integ = []

    class Spy(Recorder):
        def step(self, y, ref):
            u = super().step(y, ref)
            integ.append(pid.integral)
            return u

    spy = Spy(pid)
    y = simulate_linear_loop(a, spy, np.full(1000, 1.0))
    return y, np.array(spy.u), np.array(integ)


def test_anti_windup_limits_overshoot_and_integrator():
    y_aw, u_aw, i_aw = _windup_run(True)
    y_nv, u_nv, i_nv = _windup_run(False)
    # the limit is active at the start in both runs
    assert np.max(u_aw) == pytest.approx(1.3) and np.max(u_nv) == pytest.approx(1.3)
    assert np.sum(u_aw >= 1.3 - 1e-12) > 10
    over_aw = np.max(y_aw) - 1.0
    over_nv = np.max(y_nv) - 1.0
    assert over_nv > 0.1
    assert over_aw < 0.1 * over_nv
    # the integrator stays at/below the limit while saturated; the naive one winds up
    assert np.max(i_aw) <= 1.3 + 1e-12
    assert np.max(i_nv) > 1.5
    # both still reach the reference
    assert abs(1.0 - y_aw[-1]) < 1e-4 and abs(1.0 - y_nv[-1]) < 1e-2


def test_output_and_rate_limits_are_respected():
    pid = PID([5.0, 5.0], [50.0, 0.0], [0.01, 0.0], T, n_axes=2, u_min=[-0.2, -1.0], u_max=[0.3, 1.0],
              du_max=[0.05, 0.02])
    pid.reset(y0=[0.0, 0.0], u0=[0.0, 0.0])
    rng = np.random.default_rng(3)
    u_prev = np.zeros(2)
    for _ in range(300):
        u = pid.step(rng.normal(scale=0.5, size=2), rng.normal(scale=2.0, size=2))
        assert np.all(u >= [-0.2 - 1e-15, -1.0]) and np.all(u <= [0.3 + 1e-15, 1.0])
        assert np.all(np.abs(u - u_prev) <= np.array([0.05, 0.02]) + 1e-12)
        u_prev = u


def test_p_only_axis_keeps_its_bias_after_saturation():
    # ki == 0: no integrator to protect; the bias u0 must not drift during saturation
    pid = PID(2.0, 0.0, 0.0, T, u_max=0.5)
    pid.reset(y0=0.0, u0=0.1)
    assert pid.step(0.0, 10.0) == pytest.approx(0.5)
    assert pid.step(0.0, 0.0) == pytest.approx(0.1)


# ---------------------------------------------------------------- contract
def test_reset_twice_gives_identical_outputs():
    rng = np.random.default_rng(7)
    ys = rng.normal(size=(200, 3))
    rs = rng.normal(size=(200, 5, 3))
    pid = PID([1.0, 2.0, 3.0], 20.0, 0.02, T, n_axes=3, u_min=-1.0, u_max=1.0, du_max=0.1)

    def run():
        pid.reset(y0=[0.1, 0.2, 0.3], u0=[0.1, 0.2, 0.3])
        return np.array([pid.step(y, r) for y, r in zip(ys, rs)])

    first = run()
    pid.step(np.ones(3), np.zeros(3))  # disturb the state
    second = run()
    np.testing.assert_array_equal(first, second)
    assert pid.k == 200


def test_bumpless_start_from_u0():
    pid = PID([4.0, 4.0, 4.0], 100.0, 0.05, T, n_axes=3)
    p = np.array([0.4, -0.1, 0.25])
    pid.reset(y0=p, u0=p)
    np.testing.assert_array_equal(pid.step(p, p), p)
    pid1 = PID(4.0, 100.0, 0.05, T)
    pid1.reset(y0=0.4, u0=0.4)
    u = pid1.step(0.4, 0.4)
    assert isinstance(u, float) and u == 0.4
    # without y0 the first measurement seeds the derivative: still bumpless
    pid1.reset(u0=0.4)
    assert pid1.step(0.9, 0.9) == 0.4


def test_reference_horizon_uses_first_row_only():
    kw = dict(kp=[2.0, 3.0], ki=10.0, kd=0.01, period_s=T, n_axes=2)
    a, b = PID(**kw), PID(**kw)
    horizon = np.array([[0.5, -0.5], [9.0, 9.0], [-9.0, 3.0]])
    for k in range(5):
        y = np.array([0.1 * k, -0.05 * k])
        np.testing.assert_array_equal(a.step(y, horizon), b.step(y, horizon[0]))
    p1, p2 = PID(2.0, 1.0, 0.0, T), PID(2.0, 1.0, 0.0, T)
    assert p1.step(0.0, np.array([1.0, 5.0, 7.0])) == p2.step(0.0, 1.0)


def test_output_type_follows_input():
    pid = PID(1.0, 0.0, 0.0, T)
    assert isinstance(pid.step(0.0, 1.0), float)
    u = pid.step(np.array([0.0]), np.array([1.0]))
    assert isinstance(u, np.ndarray) and u.shape == (1,)
    u3 = PID(1.0, 0.0, 0.0, T, n_axes=3).step(np.zeros(3), 1.0)
    assert u3.shape == (3,)
    np.testing.assert_array_equal(u3, np.ones(3))


def test_derivative_acts_on_measurement_not_on_reference():
    kp, kd, tf = 1.0, 0.5, 5 * T
    pid = PID(kp, 0.0, kd, T, derivative_filter_s=tf)
    pid.reset(y0=0.0, u0=0.0)
    # reference step: pure proportional response, no kick
    assert pid.step(0.0, 1.0) == pytest.approx(kp * 1.0, abs=1e-15)
    assert pid.step(0.0, 1.0) == pytest.approx(kp * 1.0, abs=1e-15)
    # measurement step of 0.1: filtered derivative -kd/(Tf+T)*dy, then decays by Tf/(Tf+T)
    beta, alpha = kd / (tf + T), tf / (tf + T)
    u1 = pid.step(0.1, 1.0)
    assert u1 == pytest.approx(kp * 0.9 - beta * 0.1, rel=1e-12)
    u2 = pid.step(0.1, 1.0)
    assert u2 == pytest.approx(kp * 0.9 - alpha * beta * 0.1, rel=1e-12)


# ------------------------------------------------------------------ tuning
def test_tune_pid_second_order_improves_on_start_and_is_stable():
    a = second_order_step(8.0, 0.7, T, 150)
    g = tune_pid(a, T)  # its wall time is measured by `make bench` (paper_scenario: tune_s), not asserted here
    assert isinstance(g, PIDGains)
    r = tuning_trajectory(1500, T)
    assert r[0] == 1.0 and r[599] == 1.0 and r[-1] == pytest.approx(1.0 + 0.5 * 0.899)
    # reported IAE is the IAE of the PID class on the tuning trajectory
    y = simulate_linear_loop(a, g.controller(T), r)
    iae = float(np.sum(np.abs(r - y)) * T)
    assert g.iae == pytest.approx(iae, rel=1e-9)
    kp0, ki0, kd0 = ziegler_nichols_gains(a, T)
    y0 = simulate_linear_loop(a, PID(kp0, ki0, kd0, T), r)
    iae0 = float(np.sum(np.abs(r - y0)) * T)
    assert g.iae < 0.8 * iae0
    # robust, stable, well damped
    assert sensitivity_peak(a, T, g.kp, g.ki, g.kd) <= 1.8 + 1e-3
    y_long = simulate_linear_loop(a, g.controller(T), np.ones(3000))
    assert abs(1.0 - y_long[-1]) < 1e-3
    assert np.max(y_long) < 1.1
    assert g.kp > 0 and g.ki > 0 and g.kd >= 0 and g.derivative_filter_s == pytest.approx(5 * T)
    # deterministic
    assert tune_pid(a, T) == g


def test_tune_pid_with_u_limit_matches_saturated_pid():
    a = second_order_step(8.0, 0.7, T, 150)
    g = tune_pid(a, T, n_samples=400, u_limit=2.0)
    r = tuning_trajectory(400, T)
    rec = Recorder(g.controller(T, u_min=-2.0, u_max=2.0))
    y = simulate_linear_loop(a, rec, r)
    assert np.max(np.abs(rec.u)) == pytest.approx(2.0)  # the limit was active
    assert g.iae == pytest.approx(float(np.sum(np.abs(r - y)) * T), rel=1e-9)


def test_simulate_linear_loop_drives_dmc_too():
    a = second_order_step()
    y = simulate_linear_loop(a, DMC(a, P=60, M=5, R=0.1), np.full(800, 0.5))
    assert abs(0.5 - y[-1]) < 1e-4


# -------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(kp=-1.0), "kp"),
        (dict(kp=np.nan), "kp"),
        (dict(kp=[1.0, 2.0]), "kp"),
        (dict(ki=np.inf), "ki"),
        (dict(ki=-0.1), "ki"),
        (dict(kd=-1e-3), "kd"),
        (dict(period_s=0.0), "period_s"),
        (dict(period_s=-1e-3), "period_s"),
        (dict(period_s=np.nan), "period_s"),
        (dict(n_axes=0), "n_axes"),
        (dict(derivative_filter_s=-1.0), "derivative_filter_s"),
        (dict(u_min=1.0, u_max=0.0), "u_min"),
        (dict(u_max=np.nan), "u_max"),
        (dict(du_max=0.0), "du_max"),
        (dict(tracking_s=1e-4), "tracking_s"),
    ],
)
def test_pid_validation(kwargs, field):
    args = dict(kp=1.0, ki=1.0, kd=0.0, period_s=T)
    args.update(kwargs)
    with pytest.raises(ConfigError) as exc:
        PID(**args)
    assert exc.value.field == field
    assert field in str(exc.value)


def test_step_validation():
    pid = PID(1.0, 1.0, 0.0, T, n_axes=3)
    with pytest.raises(ConfigError, match="y_measured"):
        pid.step(np.zeros(2), np.zeros(3))
    with pytest.raises(MeasurementError, match=r"^y_measured\[1\] is nan$"):
        pid.step(np.array([0.0, np.nan, 0.0]), np.zeros(3))
    with pytest.raises(ConfigError, match="reference"):
        pid.step(np.zeros(3), np.zeros((4, 2)))
    with pytest.raises(ConfigError, match="reference"):
        pid.step(np.zeros(3), np.zeros(4))
    assert pid.k == 0  # rejected samples do not touch the state


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(period_s=0.0), "period_s"),
        (dict(u_limit=-1.0), "u_limit"),
        (dict(n_samples=1), "n_samples"),
        (dict(trajectory=np.ones((3, 2))), "trajectory"),
        (dict(step_response=np.ones((5, 2, 2))), "step_response"),
        (dict(step_response=-first_order_step(0.9, 50)), "step_response"),
        (dict(max_sensitivity=0.5), "max_sensitivity"),
    ],
)
def test_tune_pid_validation(kwargs, field):
    args = dict(step_response=first_order_step(0.9, 50), period_s=T)
    args.update(kwargs)
    with pytest.raises(ConfigError) as exc:
        tune_pid(**args)
    assert exc.value.field == field
    assert field in str(exc.value)
