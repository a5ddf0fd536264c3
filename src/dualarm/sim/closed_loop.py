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

The loop's body is written once, in :mod:`dualarm.sim.loop`; the
controllers are built in :mod:`dualarm.sim.controllers` (which also says
which runner a controller takes); this module runs the runner (fused or
stepwise) and turns the recorded arrays into a
:class:`~dualarm.sim.result.ControllerRun`.
"""

from __future__ import annotations

import threading
from contextlib import contextmanager

import numpy as np
from threadpoolctl import ThreadpoolController

from dualarm.control import DMC, PID, QDMC, _qp
from dualarm.control._kernels import HEADER, time_major
from dualarm.coordination.estimator import MasterEndEstimator
from dualarm.coordination.frames import rotation_angle
from dualarm.coordination.sensor import LaserSensor
from dualarm.coordination.supervisor import F_FROZEN, F_GATED, F_REACQUIRED, S_FINAL, S_WHY_J, S_WHY_V, supervisor_settings
from dualarm.errors import ConfigError, MeasurementError, RobotConnectionLost, UnreachableTarget
from dualarm.sim import loop
from dualarm.sim._laser_between import laser_grid
from dualarm.sim._qdmc_fused import joint_move_matrix_into
from dualarm.sim.cell import Cell, build_cell  # noqa: F401 - build_cell importable from here as before
from dualarm.sim.cell_cache import CACHE, cell_for
from dualarm.sim.controllers import (  # noqa: F401 - the controllers, importable from here as before
    _ALIASES, ENGINES, _check_engine, _engine, _entries, _tuned, controller_outputs, fusable, fusable_name, joint_move_matrix,
    make_controller, qdmc_limits,
)
from dualarm.sim.faults import faulted_cell, laser_fault_arrays, plan_transient_rate, supervisor_events
from dualarm.sim.result import ControllerRun, SimResult
from dualarm.sim.runs import check_workers, run_all, threads_for
from dualarm.task.scenario import parse_controller

SNAPSHOT_EVERY = 100


def run_loop(cell: Cell, controller, name: str, seed: int, outputs: str = "position", engine: str = "auto", runner=None) -> ControllerRun:
    """Run one closed loop over the scenario's samples with ``controller`` (see :mod:`dualarm.sim.loop`).

    ``engine``: "fused" runs every sample in one compiled call (DMC on its
    compiled backend, PID); "stepwise" calls the same compiled stages from
    a Python loop, sample by sample, with ``controller.step`` in between
    (any controller: QDMC, yours); "auto" (default) fuses whenever the
    controller allows.  "compiled" and "python" are accepted as the former
    names of "fused" and "stepwise".  Both runners run the same kernels: the
    results agree bit for bit.

    ``controller`` follows :class:`~dualarm.control.protocol.Controller`;
    it is reset here with y0 = u0 = the slave's output at home.  A NaN or
    inf in its input raises :class:`~dualarm.errors.MeasurementError` before
    it is called; an unreachable command ends the run early (the returned
    run's ``failure`` says where and why).

    ``runner``: instead of :func:`~dualarm.sim.loop.run_stepwise` (same
    arguments and status), e.g. the real-time runner of
    :mod:`dualarm.realtime.drive`; it may return ``loop.STOPPED`` with
    ``fail[0]`` = the rows recorded, and say why in its ``failure`` (a dict
    like :func:`failure_report`'s, or None).
    """
    if runner is not None and cell.physics:
        raise ConfigError("a real-time runner drives robots, not the physics plant: use plant.kind = kinematic", "plant.kind")
    use = "stepwise" if runner is not None else _engine(engine, controller)
    cell = faulted_cell(cell)  # the master's faults (a slip, a stop) change what the master does
    K, T = cell.samples, cell.period_s
    P = cell.scenario.dmc.P
    pose = outputs == "pose"
    ny = 6 if pose else 3
    sensor = LaserSensor(cell.sensor, T, seed=seed)
    sn = cell.scenario.sensor
    estimator = MasterEndEstimator.from_spec(sn, T, P)
    physics = None  # the physics plant (plant.kind = "mujoco"): both arms in MuJoCo, at rest at their starts
    if cell.physics:
        from dualarm.sim.physics_stage import CellPhysics

        physics = CellPhysics(cell)
    try:
        pl, st, rc = loop.prepare(cell, outputs, sensor, estimator, supervision(cell, sensor), physics)
    except NotImplementedError as exc:  # an arm the compiled kinematics do not handle
        raise ConfigError(str(exc), "robot") from None
    y0 = loop.output_now(pl, st)
    controller.reset(y0, y0)
    if hasattr(controller, "prediction"):
        rc.predicted[0] = y0
    n_snap = (K - 1) // SNAPSHOT_EVERY + 1
    on_ws = type(controller) is DMC and controller._ws is not None  # predictions read from the workspace
    ws_off = loop.dmc_offsets(controller, P) if on_ws else np.zeros(8, dtype=np.int64)
    snap_free = np.zeros((n_snap, P * ny) if on_ws else (1, 1))
    snap_err = np.zeros_like(snap_free)
    snapshots: dict[int, np.ndarray] = {}
    is_qdmc = isinstance(controller, QDMC)
    qp_iters = np.zeros(K, dtype=np.int64)  # QDMC: the QP's iterations per sample
    q_cfg = np.zeros(2, dtype=np.int64)
    fused_qdmc = use == "fused" and type(controller) is QDMC
    if fused_qdmc:
        if controller.P != P or controller.ny != ny:
            raise ConfigError(f"must have shape ({controller.P}, {controller.ny}), got ({P}, {ny})", "reference")
        q_cfg[0] = controller._G is not None
        qd = (controller._F, controller._I, np.zeros((6, 6)), q_cfg, qp_iters)
        snap_free = np.zeros((n_snap, P * ny))
        snap_err = np.zeros((n_snap, controller.M * controller.nu))  # the moves dU
    else:
        qd = (np.zeros(1), np.zeros(1, dtype=np.int64), np.zeros((6, 6)), q_cfg, qp_iters)
    if use == "fused" and not fused_qdmc:
        # a controller that does not fit the scenario: the error its own step() would raise, before the run
        if type(controller) is DMC and (controller.P != P or controller.ny != ny):
            raise ConfigError(f"must have shape ({controller.P}, {controller.ny}), got ({P}, {ny})", "reference")
        if type(controller) is PID and controller.ny != ny:
            raise ConfigError(f"must have {controller.ny} elements, got {ny}", "y_measured")
        if type(controller) is DMC:
            kind, ws, pid_f, pid_st = loop.DMC_KIND, controller._ws, np.zeros(1), np.zeros(1)
        else:
            kind, ws, pid_f, pid_st = loop.PID_KIND, np.zeros(HEADER), controller._f, controller.state
        status = loop.run_fused(pl, st, rc, kind, ws, ws_off, pid_f, pid_st, snap_free, snap_err, SNAPSHOT_EVERY, qd)
        controller.k += int(st.steps[0])  # the kernels changed the controller's own arrays; its step count too
    elif fused_qdmc:
        status = loop.run_fused(pl, st, rc, loop.QDMC_KIND, np.zeros(HEADER), ws_off, np.zeros(1), np.zeros(1), snap_free, snap_err,
                                SNAPSHOT_EVERY, qd)
        done = int(st.steps[0])
        controller.k += done
        controller.solves += done
        controller.fallbacks += int(q_cfg[1])
        if done:
            controller.last_iterations = int(qp_iters[done - 1])
        for i in range(n_snap):
            if i * SNAPSHOT_EVERY < done:  # as QDMC.prediction: free + A dU
                snapshots[i * SNAPSHOT_EVERY] = (snap_free[i] + controller.A @ snap_err[i]).reshape(P, ny)[:, :3].copy()
    else:
        hook = None
        if is_qdmc:
            J6, G6 = np.zeros((6, 6)), np.zeros((6, ny))
            count = [0]

            def hook(q):  # the QP's iterations of the last sample; the joint-speed limit's move matrix at the slave's posture
                if count[0]:
                    qp_iters[count[0] - 1] = controller.last_iterations
                count[0] += 1
                if controller._G is not None:
                    joint_move_matrix_into(pl.s_consts, pl.s_jtype, q, pl.T_w_task, J6, G6)
                    controller.update_move_matrix(G6)
        status = (runner or loop.run_stepwise)(pl, st, rc, controller, hook, (controller._ws, ws_off, snap_free, snap_err) if on_ws else None,
                                               snapshots, SNAPSHOT_EVERY, name)
        if is_qdmc and st.steps[0]:
            qp_iters[int(st.steps[0]) - 1] = controller.last_iterations
    steps = int(st.steps[0])
    if on_ws:
        for i in range(n_snap):
            if i * SNAPSHOT_EVERY < steps:
                err, free = time_major(snap_err[i], P, ny), time_major(snap_free[i], P, ny)
                snapshots[i * SNAPSHOT_EVERY] = (free + controller.A @ (controller.K @ err)).reshape(P, ny)[:, :3].copy()
    fail = st.fail
    if status == loop.BAD_MEASUREMENT:  # refused before the controller saw it, in the controllers' own words
        arg = "y_measured" if fail[1] == 0.0 else "reference"
        where = f"[{int(fail[2])}]" if fail[1] == 0.0 else f"[{int(fail[2])}, {int(fail[3])}]"
        raise MeasurementError(f"{arg}{where} is {float(fail[4])!r}", arg)
    if status == loop.BAD_SHAPE:  # pragma: no cover - the shapes are checked before the run
        raise ConfigError(f"must have shape ({controller.P}, {controller.ny}), got ({P}, {ny})", "reference")
    n = K + 1
    n_ok = n  # rows recorded: all, or up to the sample whose command could not be reached
    failed = None
    if status == loop.IK_FAILED:
        k = int(fail[0])
        exc = UnreachableTarget(
            f"{cell.slave.name}: no IK solution within joint limits for target position "
            f"{np.round(fail[2:5], 4).tolist()} m (residual {fail[1]:.2e}) at sample {k} (t={k * T:.3f} s)",
            k,
            k * T,
        )
        # keep what was recorded up to the failed command: rows 0..k-1; the joint command of
        # the last row is the one IK could not find
        n_ok = k
        rc.q_s_cmd[n_ok - 1] = rc.q_s_cmd[n_ok - 2] if n_ok > 1 else rc.q_s[0]
        failed = failure_report(exc, name, rc.command[:n_ok], cell)
        snapshots = {j: v for j, v in snapshots.items() if j < n_ok}
    if status == loop.STOPPED:  # the runner ended early (its duration, or a robot was lost): rows 0..fail[0]-1
        n_ok = int(fail[0])
        failed = getattr(runner, "failure", None)
        snapshots = {j: v for j, v in snapshots.items() if j < n_ok}
    sensor_stats = {
        "acquired": sensor.acquired,
        "dropped": sensor.dropped,
        "non_finite": sensor.non_finite,  # of dropped: frames with a NaN or inf, never delivered
        "out_of_range": sensor.out_of_range,
        "estimator_updates": estimator.updates,
    }
    supervised = cell.scenario.supervised
    if supervised:
        sensor_stats.update(blacked_out=sensor.blacked_out, frozen=sensor.frozen,
                            gated=int(np.sum(rc.frame_flag == F_GATED)), frozen_rejected=int(np.sum(rc.frame_flag == F_FROZEN)),
                            reacquired=int(np.sum(rc.frame_flag == F_REACQUIRED)))
    extra = {}
    if is_qdmc:
        it = qp_iters[: int(st.steps[0])]
        extra = {"qp_solves": controller.solves, "qp_fallbacks": controller.fallbacks, "qp_solver": controller.solver,
                 "qp_iterations": qp_iteration_stats(it)}
    m = n_ok
    to_task = cell.world_to_task
    why = (int(st.sup[S_WHY_J]), float(st.sup[S_WHY_V])) if supervised and st.sup[S_FINAL] != 0.0 else None
    torques = {}
    if physics is not None:
        torques = {"torque_slave": rc.tau_s[:m].copy(), "torque_master": rc.tau_m[:m].copy(), "torque_limits": physics.torque_limits}
    return ControllerRun(
        controller=name,
        t_s=np.arange(m) * T,
        reference=rc.reference[:m],
        planned_reference=cell.ref_task[:m].copy(),
        actual=rc.actual[:m],
        predicted=rc.predicted[:m, :3].copy(),
        command=rc.command[:m, :3].copy(),
        master_actual=rc.master_actual[:m],
        master_planned=to_task(cell.master_plan[:m, :3, 3]),
        deviation_estimate=rc.deviation[:m],
        q_master=rc.q_m[:m],
        q_slave=rc.q_s[:m],
        step_time_s=rc.step_time[: min(m, K)],
        prediction_snapshots=snapshots,
        sensor_stats=sensor_stats,
        outputs=outputs,
        orientation_error_rad=rotation_angle(rc.R_actual[:m], rc.R_desired[:m]),
        command_full=rc.command[:m],
        q_slave_command=rc.q_s_cmd[:m],
        controller_stats=extra,
        failure=failed,
        R_actual=rc.R_actual[:m],
        R_desired=rc.R_desired[:m],
        no_tracking_orientation_rad=None if cell.disturbance_rotvec_w is None else rotation_angle(cell.R_slave_tool[:m], rc.R_desired[:m]),
        supervisor_state=rc.sup_state[:m].copy() if supervised else None,
        supervisor_reason=rc.sup_reason[:m].copy() if supervised else None,
        frame_flag=rc.frame_flag[:m].copy() if supervised else None,
        events=supervisor_events(cell.scenario, np.arange(m) * T, rc.sup_state[:m], rc.sup_reason[:m], rc.frame_flag[:m], why)
        if supervised else [],
        supervisor_why=why,
        **torques,
    )


def qp_iteration_stats(it: np.ndarray) -> dict:
    """The QP's iterations per sample (all blocks): median, p99, max, max after the first sample, and a histogram."""
    if it.size == 0:
        return {}
    edges = [0, 1, 2, 5, 10, 20, 50, 100, 200, 500, 10**9]
    s = np.sort(it)
    # counts in [lo, hi), the last bin closed (np.histogram's bins); the median of integers is percentile 50 exactly
    at = np.searchsorted(s, edges[:-1], side="left").tolist() + [int(np.searchsorted(s, edges[-1], side="right"))]
    med, p99 = np.percentile(s, [50, 99])
    return {
        "median": float(med), "p99": float(p99), "max": int(s[-1]),
        "max_after_first": int(it[1:].max()) if it.size > 1 else int(s[-1]),
        "histogram": {f"{lo}-{hi - 1}" if hi < 10**9 else f">={lo}": b - a for lo, hi, a, b in zip(edges[:-1], edges[1:], at[:-1], at[1:])},
    }


def supervision(cell: Cell, sensor: LaserSensor):
    """The loop's supervisor arrays (see :func:`dualarm.sim.loop.prepare`), or None when the scenario is not supervised."""
    sc = cell.scenario
    if not sc.supervised:
        return None
    n = cell.samples + 1
    mode, off, lat = laser_fault_arrays(sc, n, cell.period_s, sensor.latency_samples)
    # the longest gap between two frames' samples: on the plant's grid (sim/_laser_between.py) the gaps of a laser every e plant
    # periods, n a sample, alternate between floor and ceil(e / n) samples (the control grid's rounding: sensor.every)
    every_p, _ = laser_grid(sensor.config.rate_hz, cell.period_s, sc.plant_periods, sensor.every)
    gap = -(-every_p // sc.plant_periods)
    cfg = supervisor_settings(sc.supervisor, cell.period_s, sensor.latency_samples, gap, cell.sensor.noise_std_m)
    return cfg, mode, off + sensor.frame_fault_offsets(n), lat, plan_transient_rate(cell)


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


def simulate(scenario, controllers: list | None = None, engine: str = "auto", runner=None, workers: int | None = None) -> SimResult:
    """Run the scenario: identify the slave's step response, then one closed loop per controller.

    ``controllers`` overrides ``scenario.run.controllers``: names (dmc,
    qdmc, pid, each optionally ``:position`` or ``:pose``) and/or your own
    controller objects (see :class:`~dualarm.control.protocol.Controller`:
    ``reset(y0, u0)``, ``step(y_measured, reference) -> u``, optionally
    ``name``, ``outputs`` and ``setup(step_response, period_s, horizon)``),
    each scored like the built-in ones.  ``engine`` picks the runner (see
    :func:`run_loop`; ``runner`` replaces the stepwise runner there).

    ``workers``: how many closed loops run at the same time, in threads
    (:mod:`dualarm.sim.runs`): None (default) as many as there are runs
    that take the fused runner, at most the CPUs this process may use; 1
    one after another.  Only built-in controllers on the fused runner run
    in threads (the compiled loop releases the GIL); yours and stepwise runs
    run in the calling thread.  The results are the same bit for bit
    whatever ``workers`` is; with more than one, a run that raises does not
    stop the runs already started, and the first error in the controllers'
    order is raised when they end.  Runs side by side share the cores, so
    their step times are not those of a run alone: each run's
    ``step_time_us.runs_at_once`` in the metrics says how many ran at once.
    Returns a :class:`SimResult` whose ``metrics`` is the dict written to
    metrics.json.
    """
    workers = check_workers(workers)
    with single_thread_blas():
        return _simulate(scenario, controllers, engine, runner, workers)


def _simulate(scenario, controllers, engine, runner=None, workers=None) -> SimResult:
    # the cell and its identified models, built once per set of cell-defining parameters (sim.cell_cache)
    return simulate_on(scenario, controllers, lambda: cell_for(scenario), CACHE, engine, runner, workers)


def simulate_on(scenario, controllers, get_cell, cache, engine="auto", runner=None, workers=None,
                raise_failure: bool = True) -> SimResult:
    """:func:`simulate` on a given cell: ``get_cell()`` gives the cell and its step responses by outputs (as
    :func:`~dualarm.sim.cell_cache.cell_for` does; called once the request was checked, so that a refused one costs
    nothing), ``cache`` is the CellCache that identifies a model not among them.  ``raise_failure`` False: a run that
    failed part-way does not raise, its failure is in its run and metrics (a sweep's row).  The caller holds
    :func:`single_thread_blas`."""
    from dualarm.report.metrics import compute_metrics, run_metrics

    entries = _entries(list(controllers) if controllers is not None else list(scenario.run.controllers), scenario)
    if _check_engine(engine) == "fused":  # before any work: what the fused loop cannot run
        bad = [nm for nm, obj, _ in entries if (obj is None and parse_controller(nm)[0] == "qdmc" and not _qp.HAVE_NUMBA)
               or (obj is not None and not fusable(obj))]
        if bad:
            raise ConfigError(f"the fused loop runs DMC, QDMC (compiled) and PID, not {', '.join(bad)}; use engine 'auto' or 'stepwise'", "engine")
    cell, cached_models = get_cell()
    d = scenario.dmc
    models: dict[str, np.ndarray] = {}
    for o in sorted({outputs for _, _, outputs in entries}):
        models[o] = cache.model(cell, cached_models, o).copy()  # a copy: the result's own, the cache's stays as it was
    tr = cell.transient_s if cell.transient_s is not None else (scenario.run.transient_s or 0.3)  # as compute_metrics
    jobs, concurrent = [], []
    objs = [id(obj) for _, obj, _ in entries if obj is not None]
    for nm, obj, outputs in entries:
        a = models[outputs]

        def job(nm=nm, obj=obj, outputs=outputs, a=a):
            if obj is not None and callable(getattr(obj, "setup", None)):  # in the job: its errors come in the controllers' order
                obj.setup(a.copy(), cell.period_s, d.P)
            ctrl = make_controller(nm, cell, a) if obj is None else obj
            run = run_loop(cell, ctrl, nm, scenario.seed, outputs, engine=engine, runner=runner)
            return run, run_metrics(run, tr, cell.unit_m, scenario)

        jobs.append(job)
        # in a thread: a built-in controller (its own object, built in the job) or one of our classes given once, on the fused runner
        fused = runner is None and _check_engine(engine) != "stepwise" and (
            fusable_name(nm) if obj is None else (fusable(obj) and objs.count(id(obj)) == 1))
        concurrent.append(fused)
    done = run_all(jobs, concurrent, workers)
    at_once = threads_for(concurrent, workers)
    for (_, m), c in zip(done, concurrent):  # the step times of runs side by side share the cores: say so
        if "step_time_us" in m:
            m["step_time_us"]["runs_at_once"] = at_once if c else 1
    runs = {nm: run for (nm, _, _), (run, _) in zip(entries, done)}
    result = SimResult(
        scenario=scenario,
        runs=runs,
        metrics={},
        step_response=models[entries[0][2]],
        unit_m=cell.unit_m,
        period_s=cell.period_s,
        cell=cell,
        step_responses=models,
        transient_s=cell.transient_s,
    )
    result.metrics = compute_metrics(result, {nm: m for (nm, _, _), (_, m) in zip(entries, done)})
    failures = [r.failure for r in runs.values() if r.failure is not None]
    if failures and raise_failure:
        # the results up to the failure travel with the error, so that they can be written and looked at
        first = failures[0]
        kind = RobotConnectionLost if first.get("kind") == "robot_lost" else UnreachableTarget
        exc = kind(first["error"], first["sample"], first["time_s"])
        exc.result = result
        raise exc
    return result


_blas_lock = threading.Lock()
_blas_users = 0
_blas_limiter = None
_blas_controller = None  # threadpoolctl's view of the loaded libraries: found once (scanning them took 10-20 ms a call)


@contextmanager
def single_thread_blas():
    """BLAS on one thread while inside (re-entrant, and safe for overlapping calls from threads).

    Every matrix here is small: BLAS threads only add latency (on a busy
    2-core machine one 3x3 LAPACK call took milliseconds instead of
    microseconds).  The first caller in sets the limit, the last one out
    restores what was there.
    """
    global _blas_users, _blas_limiter, _blas_controller
    with _blas_lock:
        if _blas_users == 0:
            if _blas_controller is None:
                _blas_controller = ThreadpoolController()
            _blas_limiter = _blas_controller.limit(limits=1, user_api="blas")
        _blas_users += 1
    try:
        yield
    finally:
        with _blas_lock:
            _blas_users -= 1
            if _blas_users == 0:
                _blas_limiter.restore_original_limits()
                _blas_limiter = None
