"""The closed loop's two runners: fused (one compiled call) against stepwise (a Python loop over the same kernels).

They run the same stage kernels on the same arrays, so every recorded array,
the sensor counts, the prediction snapshots, the controller's final state
and the metrics (timings aside) agree: to 1e-12 as required, and in fact
bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dualarm import load_scenario, simulate
from dualarm.coordination.frames import exp_so3, exp_so3_into, log_so3_into
from dualarm.coordination.sensor import LaserSensor, SensorConfig
from dualarm.errors import ConfigError, MeasurementError
from dualarm.report.metrics import without_timing
from dualarm.sim.cell import build_cell
from dualarm.sim.closed_loop import fusable, make_controller, run_loop
from dualarm.sim.identify import identify_step_response
from dualarm.task.scenario import AngularVibrationSpec

ARRAYS = (
    "reference", "actual", "predicted", "command", "command_full", "master_actual", "deviation_estimate",
    "q_master", "q_slave", "q_slave_command", "orientation_error_rad",
)


def _short(name: str, samples: int, **sections):
    sc = load_scenario(name)
    upd = {"timing": sc.timing.model_copy(update={"samples": samples})} if samples else {}
    for sec, vals in sections.items():
        upd[sec] = getattr(sc, sec).model_copy(update=vals)
    return sc.model_copy(update=upd)


def _cell_and_model(sc):
    """The scenario's cell and its identified (N, 3, 3) step response."""
    cell = build_cell(sc)
    return cell, identify_step_response(cell.slave_plant(), cell.q_slave_home, sc.dmc.model_length, 1e-3, cell.T_w_task[:3, :3])


def _same_runs(a, b, atol=1e-12):
    for nm in a.runs:
        ra, rb = a.runs[nm], b.runs[nm]
        for f in ARRAYS:
            np.testing.assert_allclose(getattr(ra, f), getattr(rb, f), atol=atol, rtol=0, err_msg=f"{nm}.{f}")
        assert ra.sensor_stats == rb.sensor_stats
        assert set(ra.prediction_snapshots) == set(rb.prediction_snapshots)
        for k in ra.prediction_snapshots:
            np.testing.assert_allclose(ra.prediction_snapshots[k], rb.prediction_snapshots[k], atol=atol, rtol=0)
        assert np.all(ra.step_time_s > 0) and np.all(rb.step_time_s > 0)


def _same_metrics(a, b, path="metrics"):
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _same_metrics(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=1e-12, abs=1e-15), path
    else:
        assert a == b, path


CASES = {
    # the paper's experiment, both controllers
    "paper": ("paper", 600, ["dmc", "pid"], {}),
    # noise, latency, the order-2 tracker, a vibrating master, 6D pose outputs
    "seam-line": ("seam-line", None, ["dmc:pose", "dmc:position"], {"path": {"start_mm": [0.0, -5.0, 0.0], "end_mm": [0.0, 5.0, 0.0]}}),
    # dropouts, a slower sensor, the order-1 tracker, naive latency handling
    "lossy": (
        "paper",
        400,
        ["dmc"],
        {"sensor": {"rate_hz": 500.0, "latency_ms": 6.0, "dropout_probability": 0.2, "noise_std_mm": 0.05,
                    "deviation_filter_hz": 15.0, "deviation_filter_order": 1, "compensate_latency": False}},
    ),
    # multi-rate: the controller at 2 ms, both plants at 0.5 ms (the command held), a 50 Hz laser 10 ms late
    "multirate": ("paper", 300, ["dmc", "pid"], {"timing": {"period_s": 0.002}, "plant": {"period_s": 0.0005},
                                               "sensor": {"rate_hz": 50.0, "latency_ms": 10.0}}),
    # the master's end turns (angular vibration) with the laser's frames between samples (plant at 0.5 ms, frames every 1.5 ms)
    "angular": ("seam-line", None, ["dmc:pose", "dmc:position"], {
        "path": {"start_mm": [0.0, -5.0, 0.0], "end_mm": [0.0, 5.0, 0.0]}, "plant": {"period_s": 0.0005},
        "sensor": {"rate_hz": 1.0 / 0.0015, "latency_ms": 20.0},
        "disturbance": {"angular_vibrations": [AngularVibrationSpec(frequency_hz=3.0, amplitude_deg=0.2, axis=[1.0, 0.0, 1.0])]}}),
    # the same with the orientation's Kalman bank (its forecast over the horizon, the lever turned by it)
    "angular-bank": ("seam-line", None, ["dmc:pose", "dmc:position"], {
        "path": {"start_mm": [0.0, -5.0, 0.0], "end_mm": [0.0, 5.0, 0.0]}, "plant": {"period_s": 0.0005},
        "sensor": {"rate_hz": 1.0 / 0.0015, "latency_ms": 20.0, "kalman_orientation": True, "orientation_noise_std_deg": 0.01},
        "disturbance": {"angular_vibrations": [AngularVibrationSpec(frequency_hz=3.0, amplitude_deg=0.2, axis=[1.0, 0.0, 1.0])]}}),
    # a torch whose orientation swings: pose DMC and orientation noise
    "orientation": ("paper-orientation", 700, ["dmc:pose", "pid"], {"sensor": {"orientation_noise_std_deg": 0.02}}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_fused_equals_stepwise(case):
    name, samples, ctrls, sections = CASES[case]
    sc = _short(name, samples, **sections)
    sw = simulate(sc, ctrls, engine="stepwise")
    fu = simulate(sc, ctrls, engine="fused")
    _same_runs(fu, sw)
    _same_metrics(without_timing(fu.metrics), without_timing(sw.metrics))
    for nm in ctrls:  # the same kernels on the same arrays: bit for bit
        for f in ARRAYS:
            np.testing.assert_array_equal(getattr(fu.runs[nm], f), getattr(sw.runs[nm], f), err_msg=f"{nm}.{f}")


def test_the_former_engine_names_are_the_runners():
    sc = _short("paper", 120)
    _same_runs(simulate(sc, ["dmc"], engine="compiled"), simulate(sc, ["dmc"], engine="fused"), atol=0.0)
    _same_runs(simulate(sc, ["dmc"], engine="python"), simulate(sc, ["dmc"], engine="stepwise"), atol=0.0)


def test_custom_dh_scenario_file_fused_equals_stepwise():
    from pathlib import Path

    sc = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "custom-dh-slave.toml")
    sc = sc.model_copy(update={"timing": sc.timing.model_copy(update={"samples": 300})})
    _same_runs(simulate(sc, ["dmc"], engine="fused"), simulate(sc, ["dmc"], engine="stepwise"))


def test_unreachable_command_fails_alike_in_both_runners():
    """A controller that commands the torch out of reach: the same failure, at the same sample, the same rows."""
    sc = _short("paper", 200, dmc={"R": 1e-4, "alpha": 0.0}, servo={"max_acceleration_rad_s2": 5.0})
    cell, a = _cell_and_model(sc)
    errs, ctrls, runs = [], [], []
    for engine in ("stepwise", "fused"):
        ctrl = make_controller("dmc", cell, a)
        run = run_loop(cell, ctrl, "dmc", sc.seed, engine=engine)
        assert run.failure is not None and len(run.t_s) == run.failure["sample"]
        errs.append(run.failure)
        ctrls.append(ctrl)
        runs.append(run)
    # the same sample, target and residual (one IK kernel runs in both), and the rows up to it
    assert errs[0] == errs[1] and "at sample" in errs[0]["error"]
    assert errs[0]["sample"] == len(runs[1].t_s) >= 1
    for f in ARRAYS:
        np.testing.assert_array_equal(getattr(runs[0], f), getattr(runs[1], f), err_msg=f)
    # the controller stopped where the other runner's did
    assert ctrls[0].k == ctrls[1].k > 0
    np.testing.assert_array_equal(ctrls[1].u, ctrls[0].u)
    np.testing.assert_array_equal(ctrls[1].last_move, ctrls[0].last_move)


def test_engine_choice_is_checked():
    sc = _short("paper-limited", 50)
    cell, a = _cell_and_model(sc)
    from dualarm.control import DMC, QDMC
    from dualarm.sim.closed_loop import qdmc_limits

    qdmc = QDMC(a, 50, 50, solver="daqp", **qdmc_limits(cell, 3))  # daqp runs only stepwise
    for engine in ("fused", "compiled"):
        with pytest.raises(ConfigError, match="engine"):
            run_loop(cell, qdmc, "qdmc", 0, engine=engine)
    with pytest.raises(ConfigError, match="engine"):
        run_loop(cell, make_controller("dmc", cell, a), "dmc", 0, engine="fast")
    # auto fuses DMC (on its compiled workspace), QDMC (its compiled solver, joint-speed limits included) and PID
    assert not fusable(qdmc) and fusable(make_controller("qdmc", cell, a))
    assert fusable(make_controller("dmc", cell, a)) and fusable(make_controller("pid", cell, a))

    assert not fusable(DMC(a, 50, 5, backend="numpy"))


def test_sensor_draws_are_the_acquisitions_random_numbers():
    cfg = SensorConfig(noise_std_m=1e-4, dropout_probability=0.3, orientation_noise_std_rad=1e-3)
    a, b = LaserSensor(cfg, 1e-3, seed=5), LaserSensor(cfg, 1e-3, seed=5)
    noise, rot, drop = b.draws(200)
    T = np.eye(4)
    delivered = 0
    for k in range(200):
        a.acquire(k, T, np.array([0.0, 0.0, 0.1]), np.eye(3))
        m = a.poll(k)
        assert (m is None) == bool(drop[k])
        if m is not None:
            delivered += 1
            np.testing.assert_array_equal(m.position_m, np.array([0.0, 0.0, 0.1]) + noise[k])
            np.testing.assert_allclose(m.rotation, exp_so3(rot[k]), atol=1e-15)
    assert a.dropped == int(drop.sum()) and 100 < delivered < 180
    ideal = LaserSensor(SensorConfig(), 1e-3).draws(3)
    assert not ideal[0].any() and not ideal[1].any() and not ideal[2].any()


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 0.7, 2.5, math.pi - 2e-3, math.pi - 1e-4, math.pi - 1e-9])
def test_the_loops_rotation_kernels_against_scipy(angle):
    """exp_so3_into / log_so3_into (what the loop runs) against scipy's Rotation, near 0 and near pi too."""
    rng = np.random.default_rng(int(angle * 1e6) % 1000)
    for _ in range(5):
        ax = rng.normal(size=3)
        w = angle * ax / np.linalg.norm(ax)
        R = np.empty((3, 3))
        exp_so3_into(w[0], w[1], w[2], R)
        np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-15)
        out = np.empty(3)
        log_so3_into(R, out)
        if angle > math.pi - 1e-6:  # +-w are the same rotation there; compare as rotations
            np.testing.assert_allclose(Rotation.from_rotvec(out).as_matrix(), R, atol=1e-12)
            assert np.linalg.norm(out) == pytest.approx(angle, abs=1e-9)
        else:
            np.testing.assert_allclose(out, Rotation.from_matrix(R).as_rotvec(), atol=1e-12)


@pytest.mark.parametrize("engine", ["fused", "stepwise"])
def test_both_runners_report_controller_step_times(engine):
    sc = _short("paper", 400)
    r = simulate(sc, ["dmc"], engine=engine).runs["dmc"]
    assert r.step_time_s.shape == (400,)
    assert np.all(np.isfinite(r.step_time_s)) and np.all(r.step_time_s > 0)  # how fast: `make bench` (compiled loop, DMC step inside)


@pytest.mark.parametrize("preset", ["paper", "seam-circle"])
def test_compiled_ik_path_equals_arm_ik_sample_by_sample(preset):
    from dualarm.sim.cell import _ik_path

    sc = _short(preset, 300) if preset == "paper" else load_scenario(preset)
    cell = build_cell(sc)
    poses = cell.master_plan[:301]
    q0 = cell.q_master_plan[0]
    fast = _ik_path(cell.master, poses, q0, cell.period_s, "master", 300, compiled=True)
    ref = _ik_path(cell.master, poses, q0, cell.period_s, "master", 300, compiled=False)
    np.testing.assert_allclose(fast, ref, atol=1e-12, rtol=0)


def test_compiled_ik_path_names_the_failing_sample_as_the_reference_does():
    from dualarm.sim.cell import _ik_path

    cell = build_cell(_short("paper", 100))
    poses = cell.master_plan[:40].copy()
    poses[25:, 0, 3] += 5.0  # 5 m away from sample 25 on
    msgs = []
    for compiled in (True, False):
        with pytest.raises(ConfigError) as ei:
            _ik_path(cell.master, poses, cell.q_master_plan[0], cell.period_s, "master", 40, compiled=compiled)
        msgs.append(str(ei.value))
    assert msgs[0] == msgs[1] and "sample 25" in msgs[0]


def test_pid_state_after_a_fused_run_is_the_stepwise_runs():
    sc = _short("paper", 300)
    cell, a = _cell_and_model(sc)
    pids = []
    for engine in ("stepwise", "fused"):
        pid = make_controller("pid", cell, a)
        run_loop(cell, pid, "pid", sc.seed, engine=engine)
        pids.append(pid)
    for attr in ("u", "last_move", "last_error", "integral"):
        np.testing.assert_array_equal(getattr(pids[1], attr), getattr(pids[0], attr), err_msg=attr)
    assert pids[0].k == pids[1].k == 300


def test_a_controller_that_does_not_fit_the_scenario_fails_alike():
    from dualarm.control import DMC

    sc = _short("paper", 100)
    cell, a = _cell_and_model(sc)
    msgs = []
    for engine in ("stepwise", "fused"):
        with pytest.raises(ConfigError) as ei:
            run_loop(cell, DMC(a, 20, 5), "dmc", sc.seed, engine=engine)  # P = 20, the scenario's horizon is 50
        msgs.append(str(ei.value))
    assert msgs[0] == msgs[1] and "reference" in msgs[0]


def test_fused_engine_refuses_qdmc_before_any_work(monkeypatch):
    from dualarm.sim import closed_loop

    monkeypatch.setattr(closed_loop, "cell_for", lambda sc: pytest.fail("work was done before the refusal"))
    class Hold:  # a user's controller: the fused loop cannot run it
        def reset(self, y0, u0):
            self.u = u0

        def step(self, y, r):
            return self.u

    for engine in ("fused", "compiled"):
        with pytest.raises(ConfigError, match="engine"):
            simulate(_short("paper-limited", 100), ["dmc", Hold()], engine=engine)


def test_single_thread_blas_restores_the_limits_after_overlapping_uses():
    import threading

    from threadpoolctl import threadpool_info

    from dualarm.sim.closed_loop import single_thread_blas

    def blas_threads():
        return sorted(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

    before = blas_threads()
    inside = []
    gate = threading.Barrier(2)

    def user():
        with single_thread_blas():
            gate.wait()  # both inside at once
            inside.append(blas_threads())
            gate.wait()

    ts = [threading.Thread(target=user) for _ in range(2)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert all(all(n == 1 for n in x) for x in inside)
    assert blas_threads() == before


# ------------------------------------------------------- non-finite laser frames and controller inputs
#: frames corrupted on purpose (LaserSensor.set_frame_faults): NaN, inf, -inf, and one finite offset
FRAME_FAULTS = {60: [np.nan, 0.0, 0.0], 61: [0.0, np.inf, 0.0], 62: [0.0, 0.0, -np.inf], 150: [np.nan] * 3,
                151: [2e-4, 0.0, -1e-4], 300: [np.inf, np.nan, 0.0]}


@pytest.mark.parametrize("controllers", [["dmc", "pid"], ["dmc:pose"]])
def test_non_finite_frames_are_dropped_alike_by_both_runners(monkeypatch, controllers):
    """A frame with a NaN or inf is a dropped measurement in both runners; the commands stay finite."""
    from dualarm.sim import closed_loop

    class FaultyLaser(LaserSensor):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.set_frame_faults(FRAME_FAULTS)

    sc = _short("paper", 400, sensor={"latency_ms": 3.0, "noise_std_mm": 0.02, "deviation_filter_hz": 20.0})
    clean = simulate(sc, controllers, engine="fused")
    monkeypatch.setattr(closed_loop, "LaserSensor", FaultyLaser)
    py = simulate(sc, controllers, engine="stepwise")
    cp = simulate(sc, controllers, engine="fused")
    _same_runs(cp, py)
    _same_metrics(without_timing(cp.metrics), without_timing(py.metrics))
    n_bad = 5  # the NaN or inf frames; all acquired (1 kHz laser, no dropouts, in range)
    for nm in controllers:
        st, st0 = cp.runs[nm].sensor_stats, clean.runs[nm].sensor_stats
        assert st["non_finite"] == n_bad and st0["non_finite"] == 0
        assert st["dropped"] == st0["dropped"] + n_bad and st["acquired"] == st0["acquired"]
        assert st["estimator_updates"] == st0["estimator_updates"] - n_bad
        for f in ("command_full", "deviation_estimate", "q_slave_command", "actual") + (("predicted",) if "dmc" in nm else ()):
            assert np.all(np.isfinite(getattr(cp.runs[nm], f))), f
        # the run saw the faults (a dropped frame leaves the tracker to carry the estimate on), and nothing before them
        d = np.abs(cp.runs[nm].deviation_estimate - clean.runs[nm].deviation_estimate).max(axis=1)
        lat = 3  # samples: the first faulty frame would have been delivered at 63
        assert d[: 60 + lat].max() == 0.0 and d[60 + lat :].max() > 0.0


@pytest.mark.parametrize("ctrl", ["dmc", "pid"])
def test_a_non_finite_controller_input_fails_alike_in_both_runners(ctrl):
    """A NaN in the master's plan reaches the reference over the horizon: both runners refuse it at the same sample."""
    sc = _short("paper", 200)
    errs, ctrls = [], []
    for engine in ("stepwise", "fused"):
        cell, a = _cell_and_model(sc)
        cell.master_plan[150, 0, 3] = np.nan  # first seen at sample 100, horizon row 49
        c = make_controller(ctrl, cell, a)
        with pytest.raises(MeasurementError) as ei:
            run_loop(cell, c, ctrl, sc.seed, engine=engine)
        errs.append(ei.value)
        ctrls.append(c)
    assert str(errs[0]) == str(errs[1]) == "reference[49, 0] is nan"
    assert errs[0].argument == errs[1].argument == "reference"
    # the controller took the samples before and never saw this one, in both runners
    assert ctrls[0].k == ctrls[1].k == 100
    np.testing.assert_allclose(ctrls[1].u, ctrls[0].u, atol=1e-9)
    assert np.all(np.isfinite(ctrls[1].u))


def test_pose_reference_orientations_against_scipy_in_a_turned_task_frame():
    """The pose reference's orientations (observe, from the plan's rows in task axes, Plan.Q_task) equal
    Rw^T rotvec(dev_R R_st_plan R0^T) by scipy, in a task frame turned against the world, with a noisy
    orientation deviation, over the whole horizon of a few samples."""
    import dataclasses

    from dualarm.coordination.estimator import MasterEndEstimator
    from dualarm.sim import loop

    sc = _short("paper-orientation", 6, sensor={"orientation_noise_std_deg": 0.5})
    cell = build_cell(sc)
    T_w_task = cell.T_w_task.copy()
    T_w_task[:3, :3] = Rotation.from_rotvec([0.3, -0.5, 0.9]).as_matrix()
    cell = dataclasses.replace(cell, T_w_task=T_w_task)
    sensor = LaserSensor(cell.sensor, cell.period_s, seed=sc.seed)
    est = MasterEndEstimator.from_spec(sc.sensor, cell.period_s, sc.dmc.P)
    pl, st, rc = loop.prepare(cell, "pose", sensor, est)
    Rw, P = T_w_task[:3, :3], sc.dmc.P
    checked = 0
    for k in range(4):
        assert loop.observe(k, pl, st, rc) == loop.OK
        assert not np.allclose(st.dev_R, np.eye(3), atol=1e-6)  # the noisy laser's orientation deviation
        R = st.dev_R @ cell.R_slave_tool[k + 1 : k + 1 + P] @ cell.R_home.T
        want = Rotation.from_matrix(R).as_rotvec() @ Rw  # Rw^T v, row by row
        np.testing.assert_allclose(st.ref[:, 3:], want, atol=1e-12, rtol=0)
        checked += P
        st.u[:] = st.y  # stay: the command is where the slave is
        assert loop.actuate(k, pl, st, rc) == loop.OK
    assert checked == 4 * P


def test_the_slave_ik_starts_from_the_extrapolation_of_its_last_two_solutions():
    """actuate's IK: from sample 2 on, the toolbox's C++ LM from 2 q(k-1) - q(k-2) gives the joint command to the bit;
    before that, Arm.ik from the slave's joints; every command puts the toolbox's tool within 1e-9 of the commanded pose."""
    from dualarm.coordination.estimator import MasterEndEstimator
    from dualarm.sim import loop

    sc = _short("paper", 120)
    cell, a = _cell_and_model(sc)
    ctrl = make_controller("dmc", cell, a)
    sensor = LaserSensor(cell.sensor, cell.period_s, seed=sc.seed)
    est = MasterEndEstimator.from_spec(sc.sensor, cell.period_s, sc.dmc.P)
    pl, st, rc = loop.prepare(cell, "position", sensor, est)
    y0 = loop.output_now(pl, st)
    ctrl.reset(y0, y0)
    arm, K = cell.slave, cell.samples
    for k in range(K):
        assert loop.observe(k, pl, st, rc) == loop.OK
        st.u[:] = ctrl.step(st.y.copy(), st.ref.copy())
        q_before = st.q_s.copy()
        assert loop.actuate(k, pl, st, rc) == loop.OK
        T = st.T_cmd.copy()
        if k >= 2:
            want, ok, _res = arm._ik_lm(T, 2.0 * rc.q_s_cmd[k - 1] - rc.q_s_cmd[k - 2], 60, 0.5 * 1e-9**2)
            assert ok
        else:
            want = arm.ik(T, q_before)
        assert np.array_equal(rc.q_s_cmd[k], want), k
        np.testing.assert_allclose(arm.fk(rc.q_s_cmd[k]), T, atol=2e-9, rtol=0)
    assert st.ik_hist.tolist() == [K, K - 2]  # solved every sample, all but the first two from the warm seed


def test_log_left_rows_is_mul3_then_log_to_the_bit():
    """log_left_rows_into (the pose reference's horizon) gives mul3_into then log_so3_into's numbers bit for bit, near pi,
    at the identity (signed zeros) and in between, and scipy's rotation vectors to 1e-12."""
    from dualarm.coordination.frames import log_left_rows_into, mul3_into

    rng = np.random.default_rng(3)
    angles = np.r_[0.0, 1e-9, rng.uniform(0, 3.1, 20), math.pi - 2e-3, math.pi - 1e-4]
    ax = rng.normal(size=(angles.size, 3))
    Q = Rotation.from_rotvec(angles[:, None] * ax / np.linalg.norm(ax, axis=1)[:, None]).as_matrix()
    Q[2] = np.eye(3)  # the first row used: with D = I, a product of exact zeros
    for D in (np.eye(3), Rotation.from_rotvec([0.01, -0.02, 0.005]).as_matrix(), Rotation.from_rotvec([0.0, 0.0, 3.0]).as_matrix()):
        out = np.full((angles.size - 2, 6), np.nan)
        log_left_rows_into(D, Q, 2, out, 3)
        R, v = np.empty((3, 3)), np.empty(3)
        for i in range(out.shape[0]):
            mul3_into(D, Q[2 + i], R)
            log_so3_into(R, v)
            assert out[i, 3:].tobytes() == v.tobytes(), i  # bit for bit, signs of zeros too
            if np.linalg.norm(v) < math.pi - 1e-6:
                np.testing.assert_allclose(out[i, 3:], Rotation.from_matrix(D @ Q[2 + i]).as_rotvec(), atol=1e-12)
        assert np.isnan(out[:, :3]).all()  # the other columns untouched
