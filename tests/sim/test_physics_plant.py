"""The closed loop on the physics plant (plant.kind = "mujoco"): against the kinematic plant, and its errors."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.errors import ConfigError

BIG = [1e5] * 6


def test_computed_torque_drives_without_friction_reproduce_the_kinematic_plant():
    """Every joint driven as exactly the kinematic servo (computed torque, no friction, no torque or speed limits):
    the paper's metrics agree with the kinematic plant's to 1 % (RMS, every axis, DMC and PID with the same
    gains) and 0.01 mm (largest error after the transient); measured 0.3 % and 0.004 mm at 10 substeps."""
    base = load_scenario("paper").with_overrides({
        "timing.samples": 1000, "servo.max_velocity_rad_s": 1e3, "servo.max_acceleration_rad_s2": 1e6,
        "pid.tune": False, "pid.kp": 6.0, "pid.ki": 124.0,
    })
    phys = base.with_overrides({
        "plant.kind": "mujoco", "plant.drive": "computed_torque", "plant.friction": False, "plant.substeps": 10,
        "slave.dynamics.torque_limit_N_m": BIG, "master.dynamics.torque_limit_N_m": BIG,
    })
    r0, r1 = simulate(base), simulate(phys)
    unit_mm = 100.0
    for c in ("dmc", "pid"):
        for ax in "xyz":
            a, b = r0.metrics["controllers"][c]["axes"][ax], r1.metrics["controllers"][c]["axes"][ax]
            assert abs(a["rms_error"] - b["rms_error"]) <= 0.01 * a["rms_error"], (c, ax)
            assert abs(a["max_abs_error_after_transient"] - b["max_abs_error_after_transient"]) * unit_mm <= 0.01, (c, ax)
    run = r1.runs["dmc"]
    assert run.torque_slave.shape == (1001, 6) and np.isfinite(run.torque_slave).all()
    assert r0.runs["dmc"].torque_slave is None


def test_fused_and_stepwise_runners_agree_bit_for_bit_on_the_physics_plant():
    """Both runners call the one compiled period (MuJoCo's C library from numba): every recorded array equal, torques too,
    through a protective stop (the braked posture as the slave's set-point) and on the computed-torque drive."""
    sc = load_scenario("paper").with_overrides({
        "plant.kind": "mujoco", "timing.samples": 300, "dmc.model_length": 150, "dmc.identification_step_mm": 10.0,
        "run.controllers": ["dmc"], "supervisor.enabled": True,
        "faults": [{"kind": "blackout", "start_s": 0.1, "duration_s": 0.15}], "supervisor.max_data_age_ms": 50.0,
    })
    for drive in ("pd", "computed_torque"):
        s = sc.with_overrides({"plant.drive": drive})
        a, b = simulate(s, engine="fused").runs["dmc"], simulate(s, engine="stepwise").runs["dmc"]
        for f in ("actual", "command", "q_slave", "q_master", "torque_slave", "torque_master"):
            assert np.array_equal(getattr(a, f), getattr(b, f)), (drive, f)
        assert (a.supervisor_state == 2).any()  # the stop was taken


@pytest.mark.parametrize("override, field", [
    ({"slave.dynamics.torque_limit_N_m": [1.0, 2.0, 3.0]}, "slave.dynamics.torque_limit_N_m"),
    ({"master.dynamics.coulomb_N_m": [-1.0, 0, 0, 0, 0, 0]}, "master.dynamics.coulomb_N_m"),
    ({"plant.kind": "bullet"}, "plant.kind"),
    ({"plant.drive": "computed_torque", "plant.integrator": "RK4"}, "plant"),
])
def test_bad_plant_settings_name_their_key(override, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_scenario("paper").with_overrides(override)


def test_scenario_dynamics_replace_the_models_and_say_so():
    from dualarm.robot import Arm
    from dualarm.robot.dynamics import arm_dynamics

    sc = load_scenario("paper").with_overrides({"slave.dynamics.mass_kg": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
                                                "slave.dynamics.torque_limit_N_m": [50.0] * 6})
    dyn = arm_dynamics(Arm("UR5"), sc.slave.dynamics)
    assert dyn.mass.tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0] and dyn.sources["mass"] == "scenario"
    assert dyn.torque_limit.tolist() == [50.0] * 6 and dyn.sources["com"] == "toolbox"
    # the UR5's estimated cylinders follow the new masses: I scales with m
    ref = arm_dynamics(Arm("UR5"))
    assert np.allclose(dyn.inertia[1] / 2.0, ref.inertia[1] / ref.mass[1], rtol=1e-12)


def test_the_masters_run_replayed_in_the_loop_is_its_drive_stepped_and_the_kept_arms_change_nothing():
    """The master's run (computed once per cell, sim.physics_stage.master_run) equals stepping its drive period by period
    (PhysicsArm.step, bit for bit) and is what the loop records; a second simulate() (arms and run kept) and one with
    nothing kept (uncached) give the same records bit for bit."""
    from dualarm.sim.cell_cache import cell_for, uncached
    from dualarm.sim.physics_stage import CellPhysics, _build_arm

    sc = load_scenario("paper-dynamics").with_overrides({"timing.samples": 200, "dmc.model_length": 150, "run.controllers": ["dmc"]})
    cell, _ = cell_for(sc)
    ph = CellPhysics(cell)
    m = _build_arm(cell, "master", cell.q_master_plan[0])
    for k in range(200):
        m.step(ph.m_target[k], ph.m_ff[k])
        assert np.array_equal(m.q, ph.m_run[0, k + 1]) and np.array_equal(m.qd, ph.m_run[1, k + 1]), k
        assert np.array_equal(m.torque, ph.m_run[2, k + 1]), k
    assert np.abs(ph.m_run[1, 200]).max() > 0.1  # it moved
    runs = [simulate(sc).runs["dmc"], simulate(sc).runs["dmc"]]
    with uncached():
        runs.append(simulate(sc).runs["dmc"])
    assert np.array_equal(runs[0].q_master, ph.m_run[0, :201]) and np.array_equal(runs[0].torque_master, ph.m_run[2, :201])
    for r in runs[1:]:
        for f in ("actual", "command", "q_slave", "q_master", "torque_slave", "torque_master"):
            assert np.array_equal(getattr(runs[0], f), getattr(r, f)), f
