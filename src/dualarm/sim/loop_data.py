"""The closed loop's run data: the statuses, the three named tuples of a run's arrays, their set-up, and the clock.

:class:`Plan` (constants), :class:`State` (what changes) and :class:`Record`
(what is kept) carry every array of a run between the body and the runners
of :mod:`dualarm.sim.loop`; :func:`prepare` fills them from a cell, a sensor
and an estimator.  :func:`now_ns` (CLOCK_MONOTONIC from compiled code, by an
intrinsic) times the controller's steps in the fused runner, and
:func:`_copy_rows` copies without a temporary (the loop runs without NRT).
"""

from __future__ import annotations

import ctypes
from collections import namedtuple

import numpy as np
from llvmlite import binding as llvm_binding
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from dualarm.control._kernels import workspace_layout
from dualarm.coordination.supervisor import SUP_SIZE, supervisor_state
from dualarm.sim._laser_between import laser_grid

#: status of observe, actuate and the runners: ok, the slave's IK failed
#: (State.fail = [sample, residual, x, y, z]), the controller's input not finite
#: (fail = [sample, 0 (y) or 1 (reference), row, column, value]), a controller
#: that does not fit the loop's shapes, a runner that stopped before the last sample
#: (fail[0] = the rows recorded; the real-time runner of :mod:`dualarm.realtime.drive`)
OK, IK_FAILED, BAD_MEASUREMENT, BAD_SHAPE, STOPPED = 0, 1, 2, 3, 4
#: controllers the fused runner runs
DMC_KIND, PID_KIND, QDMC_KIND = 0, 1, 2
#: the IK's tolerance and iteration limit (the toolbox's LM, as Arm.ik)
IK_TOL, IK_ITERATIONS = 1e-9, 60

#: constants of a run (m, rad, s; world frame unless named otherwise)
Plan = namedtuple(
    "Plan",
    [
        "s_consts", "s_jtype", "s_qlim", "m_consts", "m_jtype", "m_qlim",  # kinematics tables (kin_table)
        "phi", "gam", "vmax", "amax",  # joint servos (both arms)
        "q_ff",  # (n, 6) the master's joint commands
        "dist",  # (n, 3) the master end's unplanned displacement (m); (n, 6) with its rotation vector (rad) after it
        "T_me_st_path", "p_me_plan", "R_me_plan", "R_st_plan", "off_plan",  # plans, (>= n + P) rows
        "T_w_task", "R0", "mount",  # task frame, the tool's home orientation, the sensor on the tool
        "noise", "rot_noise", "drop", "fault",  # the laser's draws by acquisition, its faults by sample
        "est_cfg",  # the estimator's settings (MasterEndEstimator.settings)
        # [every, latency_samples, P, pose (0/1), supervised (0/1), physics plant (0/1), plant periods per control period n,
        #  the laser's period in plant periods, some acquisitions between samples (0/1; sim/_laser_between.py)]
        "cfg_i",
        "cfg_f",  # [period_s, max_range_m, orientation_noise_std_rad, the plant's period_s]
        # the supervisor region: the laser's fault modes by sample, latency by acquisition (samples), the supervisor's settings,
        # the gate's plan transient rate by sample (n, 3) m/s
        "laser_mode", "lat_acq", "sup_cfg", "sup_tr",
        # the physics plant (plant.kind = "mujoco"; dummies otherwise): [slave model, slave data] addresses, the
        # slave's period settings (4,) (plant._mj_kernel.arm_period's cfg), the master's run (3, n, 6): joint
        # positions, velocities and torques by sample (sim.physics_stage.master_run)
        "ph_addr", "ph_cfg", "m_run",
        "ph_cfg1",  # the slave's period settings (4,) for one plant period (ph_cfg: for the control period's n)
        # pose outputs: the planned tool orientation relative to home in task axes, Rw^T R_st_plan[k] R0^T Rw (Rw the task
        # frame's rotation), by plan row (the reference's orientations: log(Rw^T dev_R Rw Q_task[k])); (1, 3, 3) otherwise
        "Q_task",
    ],
)
#: what changes during a run
State = namedtuple(
    "State",
    [
        # joint states; limited: the servos' limit flags (6,), scratch: each servo call overwrites them (the master's comes
        # last, and the loop steps one plant period a call when frames fall between samples), nothing reads them
        "q_s", "qd_s", "q_m", "qd_m", "limited",
        "T_st", "T_me", "T_des", "T_cmd", "R_a", "R_b", "dev_R", "v3",  # scratch
        "sensor_hist",  # (n, 4, 4) sensor pose by sample
        "m_valid", "m_pos", "m_rot", "counts",  # the laser's frames by acquisition sample, its counts
        "est",  # the estimator's state
        "y", "ref", "u", "q_new",  # controller input and output, the IK's solution
        "fail", "steps",  # why a run stopped; controller steps taken
        "laser_last", "sup",  # the supervisor region: the laser's last frame (a frozen laser repeats it), the supervisor's state,
        "sup_J", "sup_JJ", "sup_q", "sup_b3",  # and scratch: the command check's (Jacobian (6, n), 6x6, a posture), the gate's bounds
        # the physics plant: the slave's MjData (ctrl, qpos, qvel, qfrc_bias, qfrc_actuator), its own memory; scratch
        "ph_s", "ph_acc", "ph_tau", "ph_zero",
        # a laser frame acquired between samples (stamped at the next): its sensor pose (n, 4, 4), the master's plan there (n, 3) m
        # and (n, 3, 3) orientation, whether the frame of a sample is one (n,); (1, ...) when the laser's instants are all samples
        "acq_Ts", "acq_plan", "acq_R", "acq_off",
        "ik_work", "ik_piv",  # the slave IK's scratch (robot._kin_ik.arm_ik_ws): floats (ik_work_size(6),), pivots (6,) int64
        # the IK's warm start: the last two solutions (2, 6) rad (row 0 the last), the seed (6,) (scratch), int64 [samples solved
        # in a row (0 after a brake), samples whose answer came from the warm seed]
        "ik_prev", "ik_seed", "ik_hist",
    ],
)
#: what a run keeps, one row per sample 0..K (step_time: 0..K-1)
Record = namedtuple(
    "Record",
    [
        "reference", "actual", "predicted", "command", "master_actual", "deviation",
        "R_actual", "R_desired", "q_m", "q_s", "q_s_cmd", "step_time",
        "sup_state", "sup_reason", "frame_flag",  # the supervisor region: state, transition reason, frame screening (int8)
        "tau_s", "tau_m",  # the physics plant: joint torques (n, 6) N m at the end of each period (row 0: at rest); (1, 6) otherwise
    ],
)


# the monotonic clock for step times, called from compiled code by name (a ctypes
# pointer would stop numba from caching the kernel): the symbol is registered
# with LLVM's JIT once per process, the call is emitted by an intrinsic
_libc = ctypes.CDLL(None)
llvm_binding.add_symbol("clock_gettime", ctypes.cast(_libc.clock_gettime, ctypes.c_void_p).value)
_CLOCK_MONOTONIC = 1


@intrinsic
def _clock_ns(typingctx):  # pragma: no cover - compiled
    def codegen(context, builder, signature, args):
        i32, i64 = ir.IntType(32), ir.IntType(64)
        ts_t = ir.LiteralStructType([i64, i64])
        fnty = ir.FunctionType(i32, [i32, ts_t.as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "clock_gettime")
        ts = cgutils.alloca_once(builder, ts_t)
        builder.call(fn, [ir.Constant(i32, _CLOCK_MONOTONIC), ts])
        sec = builder.load(cgutils.gep_inbounds(builder, ts, 0, 0))
        nsec = builder.load(cgutils.gep_inbounds(builder, ts, 0, 1))
        return builder.add(builder.mul(sec, ir.Constant(i64, 1000000000)), nsec)

    return types.int64(), codegen


@njit(cache=True, nogil=True)
def _copy_rows(src, dst):  # pragma: no cover - compiled
    """dst[...] = src for arrays of one shape (1-D or 2-D), element by element: no temporary (the loop runs without NRT)."""
    if src.ndim == 1:
        for i in range(src.shape[0]):
            dst[i] = src[i]
    else:
        for i in range(src.shape[0]):
            for j in range(src.shape[1]):
                dst[i, j] = src[i, j]


@njit(cache=True, nogil=True)
def now_ns():  # pragma: no cover - compiled
    """CLOCK_MONOTONIC in ns, from compiled code."""
    return _clock_ns()


# ------------------------------------------------------------------ set-up
def dmc_offsets(controller, P: int) -> np.ndarray:
    """Where :func:`~dualarm.sim.loop.dmc_record` and :func:`~dualarm.sim.loop.run_fused` find a, u, du, free, err in a DMC workspace, then N, nu, P."""
    lay = workspace_layout(controller.N, controller.ny, controller.nu, P)
    return np.array([lay["a"].start, lay["u"].start, lay["du"].start, lay["free"].start, lay["err"].start,
                     controller.N, controller.nu, P], dtype=np.int64)


def _physics_arrays(physics, n: int):
    """The physics plant's Plan, State and Record arrays from a :class:`~dualarm.sim.physics_stage.CellPhysics` (or dummies of the same types)."""
    z = np.zeros
    if physics is None:
        views = (z(12), z(6), z(6), z(6), z(6))
        return (z(2, dtype=np.int64), z(4), z((3, 1, 6))), (views, z(6), z(6), z(6)), (z((1, 6)), z((1, 6)))
    s = physics.slave
    a = s.kernel_args
    views = (s.data.ctrl, s.data.qpos, s.data.qvel, s.data.qfrc_bias, s.data.qfrc_actuator)
    tau_s = z((n, 6))
    tau_s[0] = s.data.qfrc_actuator
    m_run = np.ascontiguousarray(physics.m_run[:, :n], dtype=float)
    return (a[0], a[5], m_run), (views, z(6), z(6), z(6)), (tau_s, m_run[2].copy())


def _per_plant_period(ph_cfg, n_p: int) -> np.ndarray:
    """The physics plant's settings for one plant period: ``ph_cfg``'s physics steps (a control period's) over ``n_p``."""
    out = np.array(ph_cfg, dtype=float)
    out[0] = max(round(out[0] / max(n_p, 1)), 1.0)
    return out


def _plan_in_task(cell) -> np.ndarray:
    """The slave tool's planned orientation relative to home in task axes by plan row, Rw^T R_st R0^T Rw (see Plan.Q_task)."""
    Rw = np.asarray(cell.T_w_task, dtype=float)[:3, :3]
    return np.ascontiguousarray(Rw.T @ np.asarray(cell.R_slave_tool, dtype=float) @ (np.asarray(cell.R_home, dtype=float).T @ Rw))


def prepare(cell, outputs: str, sensor, estimator, faults=None, physics=None) -> tuple[Plan, State, Record]:
    """The run's arrays: constants from the cell, a fresh state, empty records.

    ``sensor`` is the run's fresh, seeded :class:`~dualarm.coordination.sensor.LaserSensor`
    (its random numbers are drawn here, in the order :meth:`~LaserSensor.acquire`
    draws them; the run counts into its :attr:`~LaserSensor.counts`);
    ``estimator`` a fresh :class:`~dualarm.coordination.estimator.MasterEndEstimator`
    (the run updates its :attr:`~MasterEndEstimator.state`).  ``faults``:
    None (no supervisor), or (the supervisor's settings
    (:func:`~dualarm.coordination.supervisor.supervisor_settings`), the
    laser's fault mode (n,), offsets (n, 3) and latency by acquisition (n,),
    see :func:`dualarm.sim.faults.laser_fault_arrays`, and the gate's plan
    transient rate (n, 3) m/s, :func:`dualarm.sim.faults.plan_transient_rate`).  Raises
    NotImplementedError for an arm the compiled kinematics do not handle.
    ``physics``: the run's :class:`~dualarm.sim.physics_stage.CellPhysics`
    (both arms at rest at their starts) for ``plant.kind = "mujoco"``.
    """
    from dualarm.robot._kin_ik import ik_work_size
    from dualarm.robot._kin_kernels import kin_table

    K, T = cell.samples, cell.period_s
    P = cell.scenario.dmc.P
    pose = outputs == "pose"
    ny = 6 if pose else 3
    n = K + 1
    s_c, s_j, s_q = kin_table(cell.slave, exact=True)
    m_c, m_j, m_q = kin_table(cell.master, exact=True)
    servo = cell.servo()
    n_p = servo.substeps
    every_p, between = laser_grid(sensor.config.rate_hz, T, n_p, sensor.every)
    noise, rot_noise, drop = sensor.draws((K * n_p) // every_p + 1 if n_p > 1 else K // sensor.every + 1)
    cfg = sensor.config
    c = np.ascontiguousarray
    ph_plan, ph_state, ph_rec = _physics_arrays(physics, n)
    if faults is None:
        sup_cfg, mode, fault_off, lat_acq = np.zeros(1), sensor.frame_modes(n), sensor.frame_fault_offsets(n), np.zeros(1, dtype=np.int64)
        tr = np.zeros((1, 3))
    else:
        sup_cfg, mode, fault_off, lat_acq, tr = faults
    pl = Plan(
        s_c, s_j, s_q, m_c, m_j, m_q,
        c(servo.phi), c(servo.gamma), c(servo.max_velocity, dtype=float), c(servo.max_acceleration, dtype=float),
        c(cell.master_feedforward(), dtype=float),
        c(cell.disturbance_w if cell.disturbance_rotvec_w is None else np.hstack([cell.disturbance_w, cell.disturbance_rotvec_w]), dtype=float),
        c(cell.T_me_st_path, dtype=float), c(cell.master_plan[:, :3, 3]), c(cell.master_plan[:, :3, :3]),
        c(cell.R_slave_tool, dtype=float), c(cell.offset_plan, dtype=float),
        c(cell.T_w_task, dtype=float), c(cell.R_home, dtype=float), c(sensor.mount, dtype=float),
        c(noise), c(rot_noise), c(drop), c(fault_off, dtype=float),
        c(estimator.settings),
        np.array([sensor.every, sensor.latency_samples, P, 1 if pose else 0, 0 if faults is None else 1,
                  1 if cell.scenario.plant.kind == "mujoco" else 0, n_p, every_p, 1 if between else 0], dtype=np.int64),
        np.array([T, cfg.max_range_m, cfg.orientation_noise_std_rad, servo.plant_period_s], dtype=float),
        c(mode, dtype=np.int64), c(lat_acq, dtype=np.int64), c(sup_cfg, dtype=float), c(tr, dtype=float),
        *ph_plan,
        _per_plant_period(ph_plan[1], n_p),
        _plan_in_task(cell) if pose else np.zeros((1, 3, 3)),
    )
    st = State(
        np.array(cell.q_slave_home, dtype=float), np.zeros(6), np.array(cell.q_master_plan[0], dtype=float), np.zeros(6),
        np.zeros(6, dtype=np.bool_),
        np.zeros((4, 4)), np.zeros((4, 4)), np.zeros((4, 4)), np.eye(4), np.zeros((3, 3)), np.zeros((3, 3)), np.eye(3), np.zeros(3),
        np.zeros((n, 4, 4)),
        np.zeros(n, dtype=np.bool_), np.zeros((n, 3)), np.zeros((n, 3, 3)), sensor.counts,
        estimator.state,
        np.zeros(ny), np.zeros((P, ny)), np.zeros(ny), np.zeros(6),
        np.zeros(5), np.zeros(1, dtype=np.int64),
        sensor.last_frame, supervisor_state() if faults is not None else np.zeros(SUP_SIZE),
        np.zeros((6, 6)), np.zeros((6, 6)), np.zeros(6), np.zeros(3),
        *ph_state,
        np.zeros((n if between else 1, 4, 4)), np.zeros((n if between else 1, 3)), np.zeros((n if between else 1, 3, 3)),
        np.zeros(n if between else 1, dtype=np.bool_),
        np.zeros(ik_work_size(6)), np.zeros(6, dtype=np.int64),
        np.zeros((2, 6)), np.zeros(6), np.zeros(2, dtype=np.int64),
    )
    rc = Record(
        np.zeros((n, 3)), np.zeros((n, 3)), np.full((n, ny), np.nan), np.zeros((n, ny)), np.zeros((n, 3)), np.zeros((n, 3)),
        np.zeros((n, 3, 3)), np.zeros((n, 3, 3)), np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6)), np.zeros(K),
        np.zeros(n, dtype=np.int8), np.zeros(n, dtype=np.int8), np.zeros(n, dtype=np.int8),
        *ph_rec,
    )
    return pl, st, rc


__all__ = [
    "BAD_MEASUREMENT", "BAD_SHAPE", "DMC_KIND", "IK_FAILED", "IK_ITERATIONS", "IK_TOL", "OK", "PID_KIND", "Plan", "QDMC_KIND", "Record",
    "STOPPED", "State", "dmc_offsets", "now_ns", "prepare",
]
