"""The closed loop: master on its plan, laser sensor, estimator, slave controller, slave arm.

Order of one sample k (period T):

1. the slave's tool position y(k) from its joint states (encoders);
2. the laser acquires the master's end relative to the sensor; delivered
   measurements update the master-end deviation estimate (latency
   compensated, :mod:`dualarm.coordination.estimator`);
3. the reference y_r(k+1..k+P) is the master plan's preview through the
   relative-pose law, shifted by the estimated deviation;
4. the controller returns u(k); the slave's IK and servos move to k+1, the
   master's servos follow their planned joint path (with feedforward).
"""

from __future__ import annotations

import time

import numpy as np

from dualarm.control import DMC, PID, tune_pid
from dualarm.coordination.estimator import MasterEndEstimator
from dualarm.coordination.sensor import LaserSensor
from dualarm.errors import ConfigError
from dualarm.sim.cell import Cell, build_cell
from dualarm.sim.identify import identify_step_response
from dualarm.sim.result import ControllerRun, SimResult

SNAPSHOT_EVERY = 100


def make_controller(name: str, cell: Cell, a: np.ndarray):
    """Build the named controller from the scenario and the identified (N, 3, 3) model."""
    sc = cell.scenario
    if name == "dmc":
        d = sc.dmc
        return DMC(a, d.P, d.M, Q=d.Q, R=d.R, h=d.h, alpha=d.alpha)
    if name == "pid":
        p = sc.pid
        if p.tune:
            g = tune_pid(np.ascontiguousarray(a[:, 0, 0]), cell.period_s)
            kp, ki, kd, tf = g.kp, g.ki, g.kd, g.derivative_filter_s
        else:
            kp, ki, kd, tf = p.kp, p.ki, p.kd, None
        return PID(kp, ki, kd, cell.period_s, n_axes=3, derivative_filter_s=tf, du_max=p.max_speed_m_s * cell.period_s)
    raise ConfigError(f"unknown controller {name!r}; choose dmc or pid", "controller")


def run_loop(cell: Cell, controller, name: str, seed: int) -> ControllerRun:
    """Run one closed loop over the scenario's samples with ``controller``."""
    K, T = cell.samples, cell.period_s
    P = cell.scenario.dmc.P
    slave = cell.slave_plant()
    master = cell.master_plant()
    slave.reset(cell.q_slave_home)
    master.reset(cell.q_master_plan[0])
    q_ff = cell.master_feedforward()
    sensor = LaserSensor(cell.sensor, T, seed=seed)
    estimator = MasterEndEstimator(cell.scenario.sensor.compensate_latency)
    mount = np.asarray(cell.sensor.mount)
    T_me_st = cell.chain.T_me_st
    R_task = cell.T_w_task[:3, :3]

    n = K + 1
    reference = np.empty((n, 3))
    actual = np.empty((n, 3))
    predicted = np.full((n, 3), np.nan)
    command = np.empty((n, 3))
    master_actual = np.empty((n, 3))
    deviation = np.empty((n, 3))
    q_m = np.empty((n, 6))
    q_s = np.empty((n, 6))
    step_time = np.empty(K)
    snapshots: dict[int, np.ndarray] = {}
    sensor_pose_hist = np.empty((n, 4, 4))
    master_plan_pos = cell.master_plan[:, :3, 3]

    y0 = cell.world_to_task(slave.tool_pose()[:3, 3])
    controller.reset(y0, y0)
    has_pred = hasattr(controller, "prediction")
    if has_pred:
        predicted[0] = y0

    for k in range(n):
        T_st = slave.tool_pose()
        T_me = master.tool_pose()
        y = R_task.T @ (T_st[:3, 3] - cell.T_w_task[:3, 3])
        actual[k] = y
        q_s[k] = slave.q
        q_m[k] = master.q
        reference[k] = cell.world_to_task((T_me @ T_me_st)[:3, 3])
        master_actual[k] = cell.world_to_task(T_me[:3, 3])
        T_sensor = T_st @ mount
        sensor_pose_hist[k] = T_sensor
        sensor.acquire(k, T_sensor, T_me[:3, 3])
        meas = sensor.poll(k)
        dev_w = estimator.update(k, meas, sensor_pose_hist.__getitem__, master_plan_pos.__getitem__)
        dev = R_task.T @ dev_w
        deviation[k] = dev
        if k == K:
            command[k] = command[k - 1]
            break
        ref = cell.ref_task[k + 1 : k + 1 + P] + dev
        t0 = time.perf_counter_ns()
        u = controller.step(y, ref)
        step_time[k] = (time.perf_counter_ns() - t0) * 1e-9
        command[k] = u
        if has_pred:
            pr = controller.prediction
            predicted[k + 1] = pr[0]
            if k % SNAPSHOT_EVERY == 0:
                snapshots[k] = pr.copy()
        T_cmd = np.eye(4)
        T_cmd[:3, :3] = cell.R_slave_tool[k + 1]
        T_cmd[:3, 3] = cell.task_to_world(u)
        slave.command_pose(T_cmd, sample=k + 1, period_s=T)
        master.command_joints(q_ff[k])

    planned_ref = cell.ref_task[:n].copy()
    return ControllerRun(
        controller=name,
        t_s=np.arange(n) * T,
        reference=reference,
        planned_reference=planned_ref,
        actual=actual,
        predicted=predicted,
        command=command,
        master_actual=master_actual,
        master_planned=np.array([cell.world_to_task(p) for p in master_plan_pos[:n]]),
        deviation_estimate=deviation,
        q_master=q_m,
        q_slave=q_s,
        step_time_s=step_time,
        prediction_snapshots=snapshots,
        sensor_stats={
            "acquired": sensor.acquired,
            "dropped": sensor.dropped,
            "out_of_range": sensor.out_of_range,
            "estimator_updates": estimator.updates,
        },
    )


def simulate(scenario, controllers: list[str] | None = None) -> SimResult:
    """Run the scenario: identify the slave's step response, then one closed loop per controller.

    ``controllers`` overrides ``scenario.run.controllers``.  Returns a
    :class:`SimResult` whose ``metrics`` is the dict written to metrics.json.
    """
    from dualarm.report.metrics import compute_metrics

    cell = build_cell(scenario)
    names = list(controllers) if controllers is not None else list(scenario.run.controllers)
    for nm in names:
        if nm not in ("dmc", "pid"):
            raise ConfigError(f"unknown controller {nm!r}; choose dmc or pid", "controller")
    plant = cell.slave_plant()
    a = identify_step_response(
        plant, cell.q_slave_home, scenario.dmc.model_length, scenario.dmc.identification_step_mm * 1e-3, cell.T_w_task[:3, :3]
    )
    runs = {}
    for nm in names:
        ctrl = make_controller(nm, cell, a)
        runs[nm] = run_loop(cell, ctrl, nm, scenario.seed)
    result = SimResult(scenario=scenario, runs=runs, metrics={}, step_response=a, unit_m=cell.unit_m, period_s=cell.period_s, cell=cell)
    result.metrics = compute_metrics(result)
    return result
