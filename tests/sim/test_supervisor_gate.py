"""The supervisor's gate: the Kalman bank's prediction std, the plan's transient, and fault-free runs that reject nothing."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.coordination.estimator import MasterEndEstimator
from dualarm.coordination.kalman import C0, C_R
from dualarm.coordination.sensor import Measurement
from dualarm.coordination.supervisor import (
    F_GATED,
    F_USED,
    TRACKING,
    screen_frame,
    supervisor_settings,
    supervisor_state,
)
from dualarm.robot.servo import JointServo
from dualarm.sim.closed_loop import make_controller, run_loop
from dualarm.sim.faults import laser_fault_arrays, plan_transient_rate
from dualarm.task.scenario import FaultSpec, SupervisorSpec, preset_names

T = 1e-3


def test_kalman_gate_is_its_prediction_std():
    """A frame gamma standard deviations off the bank's forecast for its acquisition: used below gate_sigma, rejected above."""
    noise, lat = 2e-5, 3
    rng = np.random.default_rng(4)
    est = MasterEndEstimator(kind="kalman", period_s=T, noise_std_m=noise, horizon_samples=20, latency_samples=lat)
    dev = lambda j: np.array([1e-4 * math.sin(2 * math.pi * 3.0 * j * T), 2e-5 * j * T, -3e-5])  # vibration, drift, offset
    k_now = 300
    for k in range(k_now):
        j = k - lat
        m = Measurement(j, dev(j) + rng.normal(size=3) * noise) if j >= 0 else None
        est.update(k, m, lambda j: np.eye(4), lambda j: np.zeros(3))
    # the loop screens the frame acquired at k - lat before the estimator's step of sample k
    k, j = k_now, k_now - lat
    h = np.array([(j - (k - 1)) * T])
    mean = est.forecast(h)[0]
    std = np.sqrt(est.prediction_std(h)[0] ** 2 + est.settings[C0 + C_R])
    assert np.all(std < 3 * noise)  # the bank is sure of itself: far tighter than the fallback's 0.3 mm
    spec = SupervisorSpec()
    cfg = supervisor_settings(spec, T, lat, 1, noise)
    for gamma, want in [(0.97 * spec.gate_sigma, F_USED), (1.03 * spec.gate_sigma, F_GATED)]:
        for axis in range(3):
            pos = mean.copy()
            pos[axis] += gamma * std[axis]
            st = est.state.copy()
            flag = screen_frame(supervisor_state(), cfg, st, est.settings, k, j, pos, np.eye(4), np.zeros(3), np.zeros(3),
                                np.zeros(3), np.zeros(3))
            assert flag == want, (gamma, axis)
    # the fallback of the tracker that has no std: 6 x sqrt(noise^2 + floor^2 + (growth x age)^2) = 0.30 mm here
    poly = MasterEndEstimator(filter_hz=20.0, period_s=T)
    for kk in range(k_now):
        jj = kk - lat
        poly.update(kk, Measurement(jj, dev(jj)) if jj >= 0 else None, lambda j: np.eye(4), lambda j: np.zeros(3))
    off = poly.deviation_at(h)[0] + np.array([0.28e-3, 0.0, 0.0])
    assert screen_frame(supervisor_state(), cfg, poly.state.copy(), poly.settings, k, j, off, np.eye(4), np.zeros(3), np.zeros(3),
                        np.zeros(3), np.zeros(3)) == F_USED


def test_kalman_gate_rejects_what_the_fallback_lets_through(fault_base):
    """Spatter of 0.2 mm: inside the fallback's 0.3 mm gate, 20 standard deviations of the bank's prediction."""
    sc, cell, a = fault_base
    faults = [FaultSpec(kind="outliers", start_s=0.3, duration_s=0.3, probability=0.3, magnitude_mm=0.2)]
    runs = {}
    for kind in ("polynomial", "kalman"):
        sn = sc.sensor.model_copy(update={"estimator": kind, "deviation_filter_hz": 20.0 if kind == "polynomial" else 0.0})
        s2 = sc.model_copy(update={"faults": faults, "supervisor": SupervisorSpec(), "sensor": sn})
        c2 = dataclasses.replace(cell, scenario=s2)
        runs[kind] = run_loop(c2, make_controller("dmc", c2, a), "dmc", s2.seed, "position")
    hit = int(np.sum(np.linalg.norm(laser_fault_arrays(s2, len(runs["kalman"].t_s), T, 2)[1], axis=1) > 0))
    assert hit > 50
    assert runs["polynomial"].sensor_stats["gated"] < 0.1 * hit
    assert runs["kalman"].sensor_stats["gated"] >= 0.95 * hit
    assert np.all(runs["kalman"].supervisor_state == TRACKING)


def test_plan_transient_rate_against_the_toolbox(fault_base):
    """The master's lag behind its plan, again with the toolbox's forward kinematics and the servo's Python face."""
    sc, cell, _ = fault_base
    tr = plan_transient_rate(cell)
    s = sc.servo
    servo = JointServo(6, s.natural_frequency_hz, s.damping, T, s.max_velocity_rad_s, s.max_acceleration_rad_s2)
    servo.reset(cell.q_master_plan[0])
    ff = cell.master_feedforward()
    n = cell.samples + 1
    lag = np.zeros((n, 3))
    for k in range(n):
        lag[k] = cell.master.fk(servo.q)[:3, 3] - cell.master_plan[k, :3, 3]
        servo.step(ff[k])
    rate = np.vstack([np.zeros((1, 3)), np.abs(np.diff(lag, axis=0)) / T])
    W = 50
    want = np.array([rate[max(0, k - W + 1):k + 1].max(axis=0) for k in range(n)])
    assert np.allclose(tr, want, rtol=1e-6, atol=1e-9)
    # the paper's path starts at speed from rest: 0.3 mm a sample at first, the lag settled after 0.15 s
    assert tr[1:5].max() > 0.2 and tr[200:].max() < 5e-3


@pytest.mark.parametrize("preset", preset_names())
def test_fault_free_supervised_run_rejects_nothing(preset):
    """Every preset with the supervisor watching and no fault: no frame rejected or frozen, tracking throughout (the first controller)."""
    sc = load_scenario(preset)
    sc = sc.model_copy(update={"faults": [], "supervisor": sc.supervisor.model_copy(update={"enabled": True}),
                               "run": sc.run.model_copy(update={"controllers": sc.run.controllers[:1]})})
    run = next(iter(simulate(sc).runs.values()))
    assert run.sensor_stats["gated"] == 0 and run.sensor_stats["frozen_rejected"] == 0 and run.sensor_stats["reacquired"] == 0
    assert np.all(run.supervisor_state == TRACKING) and run.events == []
