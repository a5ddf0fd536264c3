"""The closed loop: master on its plan, laser sensor, estimator, slave controller, slave arm.

Order of one sample k (period T):

1. the slave tool's pose from its joint states (encoders): the measured
   output y(k), its position in the task frame (and, for ``pose`` outputs,
   its orientation as a rotation vector relative to the home orientation);
2. the laser acquires the master's end relative to the sensor; delivered
   measurements update the master-end deviation estimate (latency
   compensated, :mod:`dualarm.coordination.estimator`);
3. the reference y_r(k+1..k+P) is the master plan's preview through the
   relative-pose law, corrected by the estimated deviation;
4. the controller returns u(k); the slave's IK and servos move to k+1, the
   master's servos follow their planned joint path (with feedforward).

For ``position`` outputs the torch orientation is commanded open loop: the
desired orientation of the next sample, straight to IK.
"""

from __future__ import annotations

import math
import threading
import time
from contextlib import contextmanager
from functools import lru_cache

import numpy as np
from threadpoolctl import threadpool_limits

from dualarm.control import DMC, PID, QDMC, tune_pid
from dualarm.coordination.estimator import MasterEndEstimator
from dualarm.coordination.frames import exp_so3, log_so3, rotation_angle
from dualarm.coordination.sensor import LaserSensor
from dualarm.errors import ConfigError, UnreachableTarget
from dualarm.sim.cell import Cell, build_cell
from dualarm.sim.identify import identify_step_response
from dualarm.sim.result import ControllerRun, SimResult
from dualarm.task.scenario import parse_controller

SNAPSHOT_EVERY = 100


def controller_outputs(name: str, scenario) -> str:
    """'position' or 'pose' for a controller name such as ``qdmc:pose``."""
    try:
        _, outputs = parse_controller(name)
    except ValueError as exc:
        raise ConfigError(str(exc), "controller") from None
    return outputs or scenario.dmc.outputs


def make_controller(name: str, cell: Cell, a: np.ndarray):
    """Build the named controller from the scenario and the identified (N, ny, ny) model."""
    sc = cell.scenario
    kind, _ = parse_controller(name)
    ny = a.shape[1]
    d = sc.dmc
    if kind == "dmc":
        return DMC(a, d.P, d.M, Q=d.Q, R=d.R, h=d.h, alpha=d.alpha)
    if kind == "qdmc":
        return QDMC(a, d.P, d.M, Q=d.Q, R=d.R, h=d.h, alpha=d.alpha, **qdmc_limits(cell, ny))
    p = sc.pid
    if p.tune:
        a00 = np.ascontiguousarray(a[:, 0, 0], dtype=float)
        kp, ki, kd, tf = _tuned(a00.tobytes(), cell.period_s)
    else:
        kp, ki, kd, tf = p.kp, p.ki, p.kd, None
    du = np.full(ny, p.max_speed_m_s * cell.period_s)
    if ny == 6:
        # the rotational loops: the same gains (the servo response is the same), rate limit 1 rad/s
        du[3:] = cell.period_s
    return PID(kp, ki, kd, cell.period_s, n_axes=ny, derivative_filter_s=tf, du_max=du)


@lru_cache(maxsize=32)
def _tuned(step_response_bytes: bytes, period_s: float) -> tuple[float, float, float, float]:
    """PID gains tuned for one axis's step response (see tune_pid), remembered per model.

    Tuning costs about a second (hundreds of closed-loop evaluations); runs of
    the same cell (a study varying the sensor, the DMC weights, ...) reuse it.
    """
    g = tune_pid(np.frombuffer(step_response_bytes, dtype=float).copy(), period_s)
    return g.kp, g.ki, g.kd, g.derivative_filter_s


def qdmc_limits(cell: Cell, ny: int) -> dict:
    """The QDMC keyword arguments from the scenario's ``[limits]`` (task-frame units: m, rad)."""
    lim = cell.scenario.limits
    T = cell.period_s
    kw: dict = {"slack_weight": lim.slack_weight}
    if lim.slave_speed_m_s is not None or lim.slave_angular_speed_deg_s is not None:
        du = np.full(ny, 1e30)  # no limit on an axis without one
        if lim.slave_speed_m_s is not None:
            du[:3] = lim.slave_speed_m_s * T
        if ny == 6 and lim.slave_angular_speed_deg_s is not None:
            du[3:] = math.radians(lim.slave_angular_speed_deg_s) * T
        kw["du_max"] = du
    for key, arg in (("workspace_min_mm", "u_min"), ("workspace_max_mm", "u_max"), ("output_min_mm", "y_min"), ("output_max_mm", "y_max")):
        v = getattr(lim, key)
        if v is not None:
            full = np.full(ny, -1e30 if arg.endswith("min") else 1e30)
            full[:3] = np.asarray(v) * 1e-3
            kw[arg] = full
    if lim.joint_velocity:
        kw["move_matrix"] = np.zeros((6, ny))
        kw["move_matrix_limit"] = np.full(6, cell.scenario.servo.max_velocity_rad_s * lim.joint_velocity_margin * T)
    return kw


def joint_move_matrix(cell: Cell, q, ny: int) -> np.ndarray:
    """G with dq = G du: the slave's inverse Jacobian at q for task-frame moves (position, or position + rotation)."""
    J = cell.slave.jacobian(q)
    Rt = cell.T_w_task[:3, :3]
    B = np.zeros((6, ny))
    B[:3, :3] = Rt
    if ny == 6:
        B[3:, 3:] = Rt
    return np.linalg.solve(J, B)


#: closed-loop engines: "auto" compiles when the controller allows it (see dualarm.sim._fast_loop)
ENGINES = ("auto", "compiled", "python")


def _check_engine(engine: str) -> None:
    if engine not in ENGINES:
        raise ConfigError(f"must be one of {', '.join(ENGINES)}, got {engine!r}", "engine")


def _engine(engine: str, controller, cell: Cell) -> str:
    _check_engine(engine)
    if engine == "python":
        return "python"
    if not (cell.slave.fast and cell.master.fast):  # pragma: no cover - a toolbox without its C++ extension
        # the compiled kinematics replicate the toolbox's C++ routines, not its Python IK
        if engine == "compiled":
            raise ConfigError("the compiled loop needs the Robotics Toolbox's compiled kinematics", "engine")
        return "python"
    try:
        from dualarm.sim import _fast_loop
    except ImportError:  # pragma: no cover - numba is pinned; the Python loop is the safety net
        _fast_loop = None
    ok = _fast_loop is not None and _fast_loop.supports(controller)
    if engine == "compiled" and not ok:
        raise ConfigError(
            f"the compiled loop runs DMC on its compiled backend and PID, not {type(controller).__name__}"
            + (" with backend='numpy'" if isinstance(controller, DMC) else ""),
            "engine",
        )
    return "compiled" if ok else "python"


def run_loop(cell: Cell, controller, name: str, seed: int, outputs: str = "position", engine: str = "auto") -> ControllerRun:
    """Run one closed loop over the scenario's samples with ``controller``.

    ``engine``: "python" runs the loop below, sample by sample in Python (the
    reference); "compiled" runs the same arithmetic in one numba function
    (:mod:`dualarm.sim._fast_loop`, DMC and PID; the tests hold the two
    equal to 1e-9); "auto" (default) compiles whenever the controller allows.
    """
    use = _engine(engine, controller, cell)
    K, T = cell.samples, cell.period_s
    P = cell.scenario.dmc.P
    pose = outputs == "pose"
    ny = 6 if pose else 3
    slave = cell.slave_plant()
    master = cell.master_plant()
    slave.reset(cell.q_slave_home)
    master.reset(cell.q_master_plan[0])
    q_ff = cell.master_feedforward()
    sensor = LaserSensor(cell.sensor, T, seed=seed)
    sn = cell.scenario.sensor
    estimator = MasterEndEstimator(sn.compensate_latency, sn.deviation_filter_hz or None, T, sn.deviation_filter_order)
    horizon_s = np.arange(1, P + 1) * T
    mount = np.asarray(cell.sensor.mount)
    T_me_st_path = cell.T_me_st_path
    dist = cell.disturbance_w
    R_task = cell.T_w_task[:3, :3]
    R0 = cell.R_home
    to_task = cell.world_to_task
    p_me_plan = cell.master_plan[:, :3, 3]
    R_me_plan = cell.master_plan[:, :3, :3]
    R_st_plan = cell.R_slave_tool
    off_plan = cell.offset_plan
    uses_G = isinstance(controller, QDMC) and controller._G is not None

    n = K + 1
    n_ok = n  # rows recorded: all, or up to the sample whose command could not be reached
    failure: UnreachableTarget | None = None
    reference = np.empty((n, 3))
    actual = np.empty((n, 3))
    predicted = np.full((n, ny), np.nan)
    command = np.empty((n, ny))
    master_actual = np.empty((n, 3))
    deviation = np.empty((n, 3))
    R_actual = np.empty((n, 3, 3))  # torch orientation, and its desired one, for the orientation error
    R_desired = np.empty((n, 3, 3))
    q_m = np.empty((n, 6))
    q_s = np.empty((n, 6))
    q_s_cmd = np.empty((n, 6))
    step_time = np.empty(K)
    snapshots: dict[int, np.ndarray] = {}
    sensor_pose_hist = np.empty((n, 4, 4))

    def measured(T_st):
        p = to_task(T_st[:3, 3])
        if not pose:
            return p
        return np.concatenate([p, R_task.T @ log_so3(T_st[:3, :3] @ R0.T)])

    y0 = measured(slave.tool_pose())
    controller.reset(y0, y0)
    has_pred = hasattr(controller, "prediction")
    if has_pred:
        predicted[0] = y0

    if use == "compiled":
        from dualarm.sim._fast_loop import run_compiled

        arrays = {
            "reference": reference, "actual": actual, "predicted": predicted, "command": command,
            "master_actual": master_actual, "deviation": deviation, "R_actual": R_actual, "R_desired": R_desired,
            "q_m": q_m, "q_s": q_s, "q_s_cmd": q_s_cmd, "step_time": step_time, "snap_every": SNAPSHOT_EVERY,
        }
        est = (sn.compensate_latency, sn.deviation_filter_hz or None, sn.deviation_filter_order)
        try:
            sensor_stats = run_compiled(cell, controller, outputs, sensor, est, arrays)
        except UnreachableTarget as exc:
            failure = exc
            n_ok = int(exc.sample) if exc.sample is not None else 1
            sensor_stats = dict(arrays.get("sensor_stats", {}))
        snapshots = arrays.get("snapshots", {})
    for k in range(n if use == "python" else 0):
        T_st = slave.tool_pose()
        T_me = master.tool_pose()
        T_me[:3, 3] += dist[k]  # what the plan does not know (vibration, drift)
        y = measured(T_st)
        actual[k] = y[:3]
        q_s[k] = slave.q
        q_m[k] = master.q
        T_des = T_me @ T_me_st_path[k]
        reference[k] = to_task(T_des[:3, 3])
        R_actual[k] = T_st[:3, :3]
        R_desired[k] = T_des[:3, :3]
        master_actual[k] = to_task(T_me[:3, 3])
        T_sensor = T_st @ mount
        sensor_pose_hist[k] = T_sensor
        sensor.acquire(k, T_sensor, T_me[:3, 3], T_me[:3, :3])
        meas = sensor.poll(k)
        dev_w = estimator.update(k, meas, sensor_pose_hist.__getitem__, p_me_plan.__getitem__, R_me_plan.__getitem__)
        dev_R = estimator.deviation_R
        deviation[k] = R_task.T @ dev_w
        if k == K:
            command[k] = command[k - 1]
            q_s_cmd[k] = q_s_cmd[k - 1]
            break
        sl = slice(k + 1, k + 1 + P)
        # desired torch over the horizon: (deviation applied to the master plan) @ T_me_st
        p_ref_w = p_me_plan[sl] + estimator.deviation_at(horizon_s) + off_plan[sl] @ dev_R.T
        ref = to_task(p_ref_w)
        if pose:
            R_ref = dev_R @ R_st_plan[sl] @ R0.T
            ref = np.hstack([ref, log_so3(R_ref) @ R_task])
        if uses_G:
            controller.update_move_matrix(joint_move_matrix(cell, slave.q, ny))
        t0 = time.perf_counter_ns()
        u = controller.step(y, ref)
        step_time[k] = (time.perf_counter_ns() - t0) * 1e-9
        command[k] = u
        if has_pred:
            predicted[k + 1] = controller.next_prediction
            if k % SNAPSHOT_EVERY == 0:
                snapshots[k] = controller.prediction[:, :3].copy()
        T_cmd = np.eye(4)
        # position outputs: the desired orientation of the next sample, open loop
        T_cmd[:3, :3] = exp_so3(R_task @ u[3:]) @ R0 if pose else dev_R @ R_st_plan[k + 1]
        T_cmd[:3, 3] = cell.task_to_world(u[:3])
        try:
            q_s_cmd[k] = slave.solve(T_cmd, sample=k + 1, period_s=T)
        except UnreachableTarget as exc:
            failure, n_ok = exc, k + 1
            break
        slave.command_joints(q_s_cmd[k])
        master.command_joints(q_ff[k])

    if use == "python":
        sensor_stats = {
            "acquired": sensor.acquired,
            "dropped": sensor.dropped,
            "non_finite": sensor.non_finite,  # of dropped: frames with a NaN or inf, never delivered
            "out_of_range": sensor.out_of_range,
            "estimator_updates": estimator.updates,
        }
    extra = {}
    if isinstance(controller, QDMC):
        extra = {"qp_solves": controller.solves, "qp_fallbacks": controller.fallbacks}
    failed = None
    if failure is not None:
        # keep what was recorded up to the failed command: rows 0..k (k = n_ok - 1);
        # the joint command of row k is the one IK could not find
        q_s_cmd[n_ok - 1] = q_s_cmd[n_ok - 2] if n_ok > 1 else q_s[0]
        failed = failure_report(failure, name, command[:n_ok], cell)
        snapshots = {k: v for k, v in snapshots.items() if k < n_ok}
    m = n_ok
    return ControllerRun(
        controller=name,
        t_s=np.arange(m) * T,
        reference=reference[:m],
        planned_reference=cell.ref_task[:m].copy(),
        actual=actual[:m],
        predicted=predicted[:m, :3].copy(),
        command=command[:m, :3].copy(),
        master_actual=master_actual[:m],
        master_planned=to_task(p_me_plan[:m]),
        deviation_estimate=deviation[:m],
        q_master=q_m[:m],
        q_slave=q_s[:m],
        step_time_s=step_time[: min(m, K)],
        prediction_snapshots=snapshots,
        sensor_stats=sensor_stats,
        outputs=outputs,
        orientation_error_rad=rotation_angle(R_actual[:m], R_desired[:m]),
        command_full=command[:m],
        q_slave_command=q_s_cmd[:m],
        controller_stats=extra,
        failure=failed,
        R_actual=R_actual[:m],
        R_desired=R_desired[:m],
    )


def failure_report(exc: UnreachableTarget, name: str, command: np.ndarray, cell: Cell) -> dict:
    """What went wrong when a controller's command could not be reached, and the likely cause.

    ``command``: the Cartesian commands u(0..k) (task frame, m; rotation
    vector, rad) up to the failed one.  The cause is the command's last jump
    compared with the path's own speed, or else the slave's IK (a joint limit
    or a singularity near the current posture).
    """
    T = cell.period_s
    k = int(exc.sample) if exc.sample is not None else len(command)
    plan = cell.master_plan[:, :3, 3]
    path_step_m = float(np.linalg.norm(np.diff(plan, axis=0), axis=1).max()) if len(plan) > 1 else 0.0
    moves = np.linalg.norm(np.diff(command[:, :3], axis=0), axis=1)
    at = int(np.argmax(moves)) + 1 if moves.size else 0
    jump_m = float(moves.max()) if moves.size else 0.0
    if jump_m > max(10 * path_step_m, 1e-3):
        cause = (
            f"the command jumped {jump_m * 1e3:.1f} mm in one sample (at sample {at}; the path moves at most "
            f"{path_step_m * 1e3:.2f} mm a sample): increase dmc.R or dmc.alpha, or use qdmc with limits"
        )
    else:
        cause = "the slave's IK found no solution near its posture (a joint limit or a singularity on the way)"
    msg = f"{name}: {exc}; likely cause: {cause}"
    return {
        "controller": name,
        "error": msg,
        "sample": k,
        "time_s": k * T,
        "command_jump_mm": jump_m * 1e3,
        "cause": cause,
    }


def simulate(scenario, controllers: list[str] | None = None, engine: str = "auto") -> SimResult:
    """Run the scenario: identify the slave's step response, then one closed loop per controller.

    ``controllers`` overrides ``scenario.run.controllers`` (names: dmc, qdmc,
    pid, each optionally ``:position`` or ``:pose``); ``engine`` picks the
    closed loop's implementation (see :func:`run_loop`).  Returns a
    :class:`SimResult` whose ``metrics`` is the dict written to metrics.json.
    """
    with single_thread_blas():
        return _simulate(scenario, controllers, engine)


_blas_lock = threading.Lock()
_blas_users = 0
_blas_limiter = None


@contextmanager
def single_thread_blas():
    """BLAS on one thread while inside (re-entrant, and safe for overlapping calls from threads).

    Every matrix here is small: BLAS threads only add latency (on a busy
    2-core machine one 3x3 LAPACK call took milliseconds instead of
    microseconds).  The first caller in sets the limit, the last one out
    restores what was there.
    """
    global _blas_users, _blas_limiter
    with _blas_lock:
        if _blas_users == 0:
            _blas_limiter = threadpool_limits(limits=1, user_api="blas")
        _blas_users += 1
    try:
        yield
    finally:
        with _blas_lock:
            _blas_users -= 1
            if _blas_users == 0:
                _blas_limiter.restore_original_limits()
                _blas_limiter = None


def _simulate(scenario, controllers, engine) -> SimResult:
    from dualarm.report.metrics import compute_metrics

    names = list(controllers) if controllers is not None else list(scenario.run.controllers)
    outs = {nm: controller_outputs(nm, scenario) for nm in names}
    _check_engine(engine)
    if engine == "compiled":  # before any work: which controllers the compiled loop cannot run
        bad = [nm for nm in names if parse_controller(nm)[0] == "qdmc"]
        if bad:
            raise ConfigError(f"the compiled loop runs DMC and PID, not {', '.join(bad)}; use engine 'auto' or 'python'", "engine")
    if len(set(names)) != len(names):
        raise ConfigError("controllers must not repeat", "controller")
    cell = build_cell(scenario)
    d = scenario.dmc
    models: dict[str, np.ndarray] = {}
    for o in sorted(set(outs.values())):
        models[o] = identify_step_response(
            cell.slave_plant(),
            cell.q_slave_home,
            d.model_length,
            d.identification_step_mm * 1e-3,
            cell.T_w_task[:3, :3],
            outputs=o,
            step_rad=math.radians(d.identification_step_deg),
        )
    runs = {}
    for nm in names:
        a = models[outs[nm]]
        ctrl = make_controller(nm, cell, a)
        runs[nm] = run_loop(cell, ctrl, nm, scenario.seed, outs[nm], engine=engine)
    result = SimResult(
        scenario=scenario,
        runs=runs,
        metrics={},
        step_response=models[outs[names[0]]],
        unit_m=cell.unit_m,
        period_s=cell.period_s,
        cell=cell,
        step_responses=models,
        transient_s=cell.transient_s,
    )
    result.metrics = compute_metrics(result)
    failures = [r.failure for r in runs.values() if r.failure is not None]
    if failures:
        # the results up to the failure travel with the error, so that they can be written and looked at
        first = failures[0]
        exc = UnreachableTarget(first["error"], first["sample"], first["time_s"])
        exc.result = result
        raise exc
    return result
