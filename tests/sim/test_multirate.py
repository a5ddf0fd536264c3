"""The multi-rate loop: the controller every timing.period_s, both arms' plants every plant.period_s (a whole fraction), the command held.

Closed forms: the kinematic servo's zero-order hold is exact, so while no
joint reaches a limit the multi-rate run is the single-rate run (to
rounding); the physics plant's set-point is held over the control period, so
n plant periods of s physics steps are n s physics steps.  The two runners
agree bit for bit on a multi-rate run (also tests/sim/test_compiled_loop.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.errors import ConfigError

FIELDS = ("actual", "command", "q_slave", "q_master", "master_actual", "deviation_estimate")


def _paper(**over):
    base = {"timing.period_s": 0.002, "sensor.rate_hz": 500.0, "timing.samples": 250, "path.x_period_samples": 1000.0, "dmc.model_length": 120,
            "run.controllers": ["dmc", "pid"]}
    return load_scenario("paper").with_overrides({**base, **over})


@pytest.mark.parametrize("over, msg", [
    ({"plant.period_s": 0.0007}, r"plant\.period_s=0\.0007 must divide timing\.period_s=0\.002"),
    ({"plant.period_s": 0.004}, r"plant\.period_s=0\.004 is longer than the control period timing\.period_s=0\.002"),
    ({"plant.period_s": 1e-5}, r"plant\.period_s=1e-05 gives 200 plant periods per control period; at most 100"),
    ({"plant.period_s": -0.001}, r"plant\.period_s"),
])
def test_bad_plant_periods_are_refused_in_one_line_naming_the_key(over, msg):
    with pytest.raises(ConfigError, match=msg) as e:
        _paper(**over)
    assert "\n" not in str(e.value)


def test_the_plant_period_splits_the_control_period():
    sc = _paper(**{"plant.period_s": 0.0005})
    assert sc.plant_periods == 4 and sc.plant_period_s == pytest.approx(0.0005, rel=1e-15)
    assert _paper().plant_periods == 1 and _paper().plant_period_s == 0.002
    assert _paper(**{"plant.period_s": 0.002}).plant_periods == 1


def test_unsaturated_multi_rate_run_is_the_single_rate_run_and_a_saturated_one_is_not():
    """No joint at a limit (the paper's start from rest reaches the default 50 rad/s^2): the exact ZOH makes 4 plant periods of 0.5 ms one period of 2 ms (rounding apart).
    Acceleration limited to 3 rad/s^2 (reached in the paper's start-up): the clipped rule is not exact and the plant period shows."""
    for lim, same in ((1e6, True), (3.0, False)):
        over = {"servo.max_acceleration_rad_s2": lim, "servo.max_velocity_rad_s": 1e3}
        one, four = simulate(_paper(**over)), simulate(_paper(**over, **{"plant.period_s": 0.0005}))
        for c in ("dmc", "pid"):
            a, b = one.runs[c], four.runs[c]
            gap = max(float(np.abs(getattr(a, f) - getattr(b, f)).max()) for f in ("actual", "q_slave", "q_master"))
            if same:
                assert gap < 1e-10, c
            else:
                assert gap > 1e-6, c


def test_both_runners_agree_bit_for_bit_on_a_multi_rate_run_with_limits_and_a_protective_stop():
    sc = _paper(**{"plant.period_s": 0.0005, "servo.max_acceleration_rad_s2": 3.0, "supervisor.enabled": True,
                   "faults": [{"kind": "blackout", "start_s": 0.1, "duration_s": 0.3}], "supervisor.max_data_age_ms": 60.0})
    a, b = simulate(sc, engine="fused"), simulate(sc, engine="stepwise")
    for c in ("dmc", "pid"):
        for f in FIELDS:
            assert np.array_equal(getattr(a.runs[c], f), getattr(b.runs[c], f)), (c, f)
        assert (a.runs[c].supervisor_state == 2).any()  # the braked slave, the master on its servos


def test_physics_plant_periods_of_s_substeps_are_n_s_substeps():
    """MuJoCo's set-point is held over the control period: plant.period_s = T/2 with 1 physics step each is 2 substeps at T, step for step."""
    base = {"plant.kind": "mujoco", "run.controllers": ["dmc"], "dmc.identification_step_mm": 10.0}
    a = simulate(_paper(**base, **{"plant.substeps": 2}))
    b = simulate(_paper(**base, **{"plant.substeps": 1, "plant.period_s": 0.001}), engine="stepwise")
    for f in FIELDS + ("torque_slave", "torque_master"):
        assert np.array_equal(getattr(a.runs["dmc"], f), getattr(b.runs["dmc"], f)), f


def _between(**over):
    """seam-line at a 4 ms controller, 1 ms plant, 100 Hz laser: every 10 plant periods, every other frame half-way between two samples."""
    base = {"timing.period_s": 0.004, "plant.period_s": 0.001, "sensor.rate_hz": 100.0, "path.start_mm": [0.0, -5.0, 0.0],
            "path.end_mm": [0.0, 5.0, 0.0], "run.controllers": ["dmc"]}
    return load_scenario("seam-line").with_overrides({**base, **over})


def test_laser_grid_is_the_plants():
    from dualarm.sim._laser_between import laser_grid

    assert laser_grid(100.0, 0.004, 4, 2) == (10, True)  # 10 ms: 2.5 control periods (on the control grid: 8 ms, 125 Hz)
    assert laser_grid(50.0, 0.002, 2, 10) == (20, False)  # 20 ms: every 10th sample, as without plant periods
    assert laser_grid(300.0, 0.001, 1, 3) == (3, False)  # one plant period a sample: the control grid's rounding, unchanged
    assert laser_grid(400.0, 0.004, 4, 1) == (2, True)  # 2.5 plant periods: Python's round, the half to the even neighbour (README)


def test_frames_every_is_the_control_grids_rounding():
    from dualarm.coordination.sensor import LaserSensor, SensorConfig, frames_every

    assert frames_every(100.0, 0.004) == 2  # 2.5 control periods: the half to the even neighbour (8 ms, 125 Hz)
    assert frames_every(125.0, 0.004) == 2 and frames_every(50.0, 0.002) == 10
    assert frames_every(3000.0, 0.001) == 1  # a laser faster than the controller: every sample, never 0
    assert LaserSensor(SensorConfig(rate_hz=300.0), 0.001, seed=0).every == frames_every(300.0, 0.001) == 3


def test_a_frame_between_samples_sees_the_master_at_its_own_instant():
    """Ideal laser, no latency, the hold estimator (the deviation is the last frame's): at the sample after a frame acquired
    half-way between two samples, the estimate is the master's actual end minus its plan at that instant, the master's joints
    replayed independently (JointServo at the 1 ms plant period on the plan's joint commands, the toolbox's forward kinematics,
    the unplanned displacement and the plan interpolated between the samples); it is not the deviation at either sample."""
    from dualarm.robot import JointServo
    from dualarm.sim.cell import build_cell

    sc = _between(**{"sensor.estimator": "hold", "sensor.noise_std_mm": 0.0, "sensor.latency_ms": 0.0, "sensor.dropout_probability": 0.0})
    res = simulate(sc)
    run = res.runs["dmc"]
    assert res.metrics["controllers"]["dmc"]["sensor"]["acquired"] == (len(run.t_s) - 1) * 4 // 10 + 1
    cell = build_cell(sc)
    s = sc.servo
    sv = JointServo(6, s.natural_frequency_hz, s.damping, 0.001, s.max_velocity_rad_s, s.max_acceleration_rad_s2)
    sv.reset(cell.q_master_plan[0])
    q_ff, dist, plan, R = cell.master_feedforward(), cell.disturbance_w, cell.master_plan[:, :3, 3], cell.T_w_task[:3, :3]
    checked = 0
    for k in range(len(run.t_s) - 1):
        for i in range(1, 5):
            sv.step(q_ff[k])
            if i == 2 and (4 * k + 2) % 10 == 0:  # the frame of tick 4k+2, half-way: the controller's at sample k+1
                dev = cell.master.fk(sv.q)[:3, 3] + 0.5 * (dist[k] + dist[k + 1]) - 0.5 * (plan[k] + plan[k + 1])
                np.testing.assert_allclose(run.deviation_estimate[k + 1], dev @ R, rtol=0, atol=1e-9)
                at_samples = [(run.master_actual[j] - cell.world_to_task(plan[j])) for j in (k, k + 1)]
                assert min(np.abs(run.deviation_estimate[k + 1] - a).max() for a in at_samples) > 1e-7
                checked += 1
    assert checked > 30


def test_both_runners_agree_bit_for_bit_with_frames_between_samples():
    """Kinematic (supervised, through a protective stop: the master stepped on, the slave braked) and physics plants."""
    sc = _between(**{"supervisor.enabled": True, "faults": [{"kind": "blackout", "start_s": 0.1, "duration_s": 0.3}],
                     "supervisor.max_data_age_ms": 60.0})
    a, b = simulate(sc, engine="fused"), simulate(sc, engine="stepwise")
    for f in FIELDS:
        assert np.array_equal(getattr(a.runs["dmc"], f), getattr(b.runs["dmc"], f)), f
    assert (a.runs["dmc"].supervisor_state == 2).any()
    ph = _between(**{"plant.kind": "mujoco", "dmc.identification_step_mm": 10.0, "dmc.model_length": 100})
    a, b = simulate(ph, engine="fused"), simulate(ph, engine="stepwise")
    for f in FIELDS + ("torque_slave", "torque_master"):
        assert np.array_equal(getattr(a.runs["dmc"], f), getattr(b.runs["dmc"], f)), f


def test_a_frame_between_samples_sees_the_master_orientation_at_its_own_instant():
    """The orientation twin of the test above, on a master that turns (paper-orientation: 10 deg of roll and pitch, about
    0.5 mrad a 4 ms sample): after a frame acquired half-way between two samples, the hold estimator's deviation rotation
    (read after each sample's observation) is the master's actual orientation then, its joints replayed independently
    (JointServo at 1 ms, the toolbox's forward kinematics), times the transpose of the plan half-way along the geodesic
    between the samples (scipy's Slerp); it is not the deviation against the plan at either sample."""
    from scipy.spatial.transform import Rotation, Slerp

    from dualarm.coordination.estimator import DEV_R
    from dualarm.robot import JointServo
    from dualarm.sim import loop
    from dualarm.sim.cell import build_cell

    sc = load_scenario("paper-orientation").with_overrides({
        "timing.period_s": 0.004, "plant.period_s": 0.001, "sensor.rate_hz": 100.0, "timing.samples": 60, "run.transient_s": 0.1, "run.controllers": ["dmc"],
        "sensor.estimator": "hold", "sensor.noise_std_mm": 0.0, "sensor.latency_ms": 0.0, "sensor.dropout_probability": 0.0})
    dev_R = {}

    def runner(pl, st, rc, controller, before_step, *a):
        def seen(q):  # after observe(k): st.steps[0] == k
            dev_R[int(st.steps[0])] = st.est[DEV_R:DEV_R + 9].reshape(3, 3).copy()
            if before_step is not None:
                before_step(q)
        return loop.run_stepwise(pl, st, rc, controller, seen, *a)

    run = simulate(sc, runner=runner).runs["dmc"]
    K = len(run.t_s) - 1
    cell = build_cell(sc)
    s = sc.servo
    sv = JointServo(6, s.natural_frequency_hz, s.damping, 0.001, s.max_velocity_rad_s, s.max_acceleration_rad_s2)
    sv.reset(cell.q_master_plan[0])
    q_ff, R_plan = cell.master_feedforward(), cell.master_plan[:, :3, :3]
    checked = 0
    for k in range(K - 1):
        for i in range(1, 5):
            sv.step(q_ff[k])
            if i == 2 and (4 * k + 2) % 10 == 0:  # the frame of tick 4k+2, half-way: the controller's at sample k+1
                R_half = Slerp([0.0, 1.0], Rotation.from_matrix(R_plan[k:k + 2]))([0.5]).as_matrix()[0]
                R_m = cell.master.fk(sv.q)[:3, :3]
                np.testing.assert_allclose(dev_R[k + 1], R_m @ R_half.T, rtol=0, atol=1e-9)
                assert min(np.abs(dev_R[k + 1] - R_m @ R_plan[j].T).max() for j in (k, k + 1)) > 1e-5
                checked += 1
    assert checked > 8


def test_the_supervisor_waits_for_the_lasers_real_period_between_samples():
    """A 100 Hz laser at 4 ms / 1 ms: its frames come every 10 ms, 3 and 2 samples apart in turn (the control grid's rounding
    says every 2).  With no margin (supervisor.stale_after_ms = 0) and no frame lost the data is never stale: no hold, every
    frame used.  (A threshold of 2 samples held from the first 3-sample gap on, for the whole run.)"""
    sc = _between(**{"supervisor.enabled": True, "supervisor.stale_after_ms": 0.0, "sensor.dropout_probability": 0.0,
                     "sensor.latency_ms": 0.0, "timing.samples": 160})
    run = simulate(sc).runs["dmc"]
    assert (run.supervisor_state == 0).all()
    assert (run.frame_flag == 1).sum() == 65  # a frame every 10 ms in 0.64 s (t = 0, ..., 640 ms), all used


def test_physics_slave_with_frames_between_samples_is_the_plant_period_arm_stepped_by_hand():
    """The physics plant on the between-samples path (the slave one plant period at a time, the laser between the samples):
    the slave's joints are those of a MuJoCo arm built at the 1 ms plant period (plant.substeps physics steps a step),
    stepped by hand 4 times a sample towards the run's own joint commands (held), from rest at home."""
    from dualarm.plant.physics import PhysicsArm
    from dualarm.robot.dynamics import arm_dynamics
    from dualarm.sim.cell import build_cell

    sc = _between(**{"plant.kind": "mujoco", "dmc.identification_step_mm": 10.0, "dmc.model_length": 100})
    run = simulate(sc).runs["dmc"]
    cell, p = build_cell(sc), sc.plant
    arm = PhysicsArm(arm_dynamics(cell.slave, sc.slave.dynamics), 0.001, cell.q_slave_home, substeps=p.substeps, integrator=p.integrator,
                     bandwidth_hz=p.bandwidth_hz if p.bandwidth_hz is not None else sc.servo.natural_frequency_hz,
                     damping=p.damping if p.damping is not None else sc.servo.damping, friction=p.friction, drive=p.drive)
    gap = 0.0
    for k in range(len(run.t_s) - 1):
        for _ in range(4):
            q = arm.step(run.q_slave_command[k])
        gap = max(gap, float(np.abs(q - run.q_slave[k + 1]).max()))
    assert gap < 1e-12
