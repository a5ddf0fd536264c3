"""The closed loop's body, written once, and its two runners.

One sample k (period T) is split at the controller:

:func:`observe` (compiled)
    both arms' forward kinematics (encoders), the master's unplanned
    displacement, the recorded arrays, the laser (acquisition, delivery
    after its latency), the master-end estimator, and, before the last
    sample, the reference over the horizon and the measured output y(k);
    a NaN or inf in either is refused here, before any controller sees it;
the controller
    ``u(k) = step(y(k), y_r(k+1..k+P))``;
:func:`actuate` (compiled)
    the commanded tool pose (position outputs: the desired orientation of
    the next sample, open loop), the slave's IK, both arms' joint servos.

Every stage is the stage's own kernel: the servo
(:func:`dualarm.robot.servo.servo_period`: ``[plant] period_s`` finer than
T is several plant periods per sample, the command held), the laser
(:func:`dualarm.coordination.sensor.laser_frame`), the estimator
(:func:`dualarm.coordination.estimator.estimator_step`), the frames
(:mod:`dualarm.coordination.frames`), the kinematics
(:mod:`dualarm.robot._kin_kernels`), DMC
(:func:`dualarm.control._kernels.dmc_ws_step`) and PID
(:func:`dualarm.control.pid.pid_step`).

Two runners of the one body:

* :func:`run_fused`: one compiled call runs every sample, the controller
  inside (DMC on its compiled workspace, PID);
* :func:`run_stepwise`: a Python loop calls :func:`observe` and
  :func:`actuate` per sample and ``controller.step`` in between: any
  controller (QDMC, yours).

They run the same kernels on the same arrays, so they agree bit for bit
(the tests compare every recorded array).  The run's arrays travel in three
named tuples: :class:`Plan` (constants), :class:`State` (what changes) and
:class:`Record` (what is kept), made by :func:`prepare`
(:mod:`dualarm.sim.loop_data`, with the statuses and the clock; all
importable from here).

The body and the fused runner are compiled without numba's reference
counting (``_nrt=False``): they allocate nothing (every array is in the
tuples), and with reference counting each use of a tuple's array cost an
atomic increment and decrement, which made the fused paper loop 40 % slower
than the former single function (measured).  A body that needs a temporary
array fails to compile ("NRT required but not enabled"): keep it in
:class:`State`.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from dualarm._jitcache import drop_stale
from dualarm.control._kernels import dmc_ws_step
from dualarm.control.pid import pid_step
from dualarm.coordination.estimator import DEV, DEV_R, deviation_at_into, estimator_state, estimator_step, orientation_rows_into
from dualarm.coordination.frames import exp_so3_into, log_left_rows_into, log_so3_into, mul3_into, mul3t_into, mul4_into, to_task_into
from dualarm.coordination.sensor import ACQUIRED, laser_frame
from dualarm.coordination.supervisor import (  # noqa: F401 - the supervisor region (see observe, actuate); SUP_SIZE, supervisor_state as before
    C_LEAD, C_LOOK, C_MARGIN, C_MIN_W, F_NONE, F_REACQUIRED, F_USED, PROTECTIVE_STOP, R_CHECK0, R_IK, S_STATE, SUP_SIZE, TRACKING,
    brake_step, deliver_newest, enter_stop, hold_forecast_into, screen_frame, supervise, supervisor_settings, supervisor_state,
)
from dualarm.robot._command_check import CHECK_OK, command_check
from dualarm.robot._kin_ik import arm_ik_warm_ws
from dualarm.robot._kin_kernels import fk_into
from dualarm.plant._mj_kernel import arm_period
from dualarm.robot.servo import servo_period
from dualarm.sim._laser_between import laser_between, turn_end
from dualarm.sim._qdmc_fused import qdmc_fused_step, qdmc_record
from dualarm.sim.loop_data import (  # noqa: F401 - the run's data, importable from here as before
    _CLOCK_MONOTONIC, BAD_MEASUREMENT, BAD_SHAPE, DMC_KIND, IK_FAILED, IK_ITERATIONS, IK_TOL, OK, PID_KIND, QDMC_KIND, STOPPED, Plan, Record, State,
    _clock_ns, _copy_rows, dmc_offsets, now_ns, prepare,
)

# ------------------------------------------------------------------ the body
@njit(cache=True, nogil=True, _nrt=False)
def measure(pl, st):  # pragma: no cover - compiled
    """The measured output y(k) into st.y from the slave's joint states: tool position (task frame, m), and for pose outputs its rotation vector relative to home (rad, task axes)."""
    fk_into(pl.s_consts, pl.s_jtype, st.q_s, st.T_st)
    to_task_into(st.T_st[:3, 3], pl.T_w_task, st.y, 0)
    if pl.cfg_i[3] != 0:
        R_task = pl.T_w_task
        mul3t_into(st.T_st[:3, :3], pl.R0, st.R_a)
        log_so3_into(st.R_a, st.v3)
        v = st.v3
        for c in range(3):
            st.y[3 + c] = R_task[0, c] * v[0] + R_task[1, c] * v[1] + R_task[2, c] * v[2]


@njit(cache=True, nogil=True)
def _first_non_finite(y, ref, fail):  # pragma: no cover - compiled
    """The first NaN or inf of y (ny,), then of ref (P, ny), named as MeasurementError.check names it.

    Returns True and sets fail[1:5] = [0 (y) or 1 (reference), row, column, value] if there is one.
    """
    for c in range(y.shape[0]):
        if not math.isfinite(y[c]):
            fail[1], fail[2], fail[3], fail[4] = 0.0, c, 0.0, y[c]
            return True
    for i in range(ref.shape[0]):
        for c in range(ref.shape[1]):
            if not math.isfinite(ref[i, c]):
                fail[1], fail[2], fail[3], fail[4] = 1.0, i, c, ref[i, c]
                return True
    return False


@njit(cache=True, nogil=True, _nrt=False)
def observe(k, pl, st, rc):  # pragma: no cover - compiled
    """Sample k up to the controller (see the module docstring); returns OK or BAD_MEASUREMENT.

    At the last sample (k = K) it only records, and repeats the last command.
    """
    # the arrays out of the tuples once (each access of a tuple's field would count a reference)
    T_st, T_me, T_des, R_a, R_b, dev_R, v3 = st.T_st, st.T_me, st.T_des, st.R_a, st.R_b, st.dev_R, st.v3
    y, ref, est, fail, counts = st.y, st.ref, st.est, st.fail, st.counts
    sensor_hist, m_valid, m_pos, m_rot = st.sensor_hist, st.m_valid, st.m_pos, st.m_rot
    p_me_plan, off_plan, Tw = pl.p_me_plan, pl.off_plan, pl.T_w_task
    K = rc.reference.shape[0] - 1
    cfg_i = pl.cfg_i
    lat, P = cfg_i[1], cfg_i[2]
    pose = cfg_i[3] != 0
    T = pl.cfg_f[0]
    measure(pl, st)
    fk_into(pl.m_consts, pl.m_jtype, st.q_m, T_me)
    dist = pl.dist
    for c in range(3):
        T_me[c, 3] += dist[k, c]  # what the plan does not know (vibration, drift)
    turn_end(dist, k, 0.0, T_me, R_a, R_b)  # and its rotation, if any
    actual = rc.actual
    for c in range(3):
        actual[k, c] = y[c]
    _copy_rows(st.q_s, rc.q_s[k])
    _copy_rows(st.q_m, rc.q_m[k])
    mul4_into(T_me, pl.T_me_st_path[k], T_des)
    to_task_into(T_des[:3, 3], Tw, rc.reference[k], 0)
    _copy_rows(T_st[:3, :3], rc.R_actual[k])
    _copy_rows(T_des[:3, :3], rc.R_desired[k])
    to_task_into(T_me[:3, 3], Tw, rc.master_actual[k], 0)
    Ts = sensor_hist[k]
    mul4_into(T_st, pl.mount, Ts)
    # the laser looks at the master's end (on the plant's grid: its acquisitions between samples are laser_between's)
    if (k * cfg_i[6]) % cfg_i[7] == 0:
        ai = counts[ACQUIRED]
        m_valid[k] = laser_frame(
            Ts, T_me[:3, 3], T_me[:3, :3], True, pl.cfg_f[1], pl.cfg_f[2],
            pl.noise[ai], pl.rot_noise[ai], pl.drop[ai], pl.fault[k], pl.laser_mode[k], st.laser_last, counts,
            m_pos[k], m_rot[k], R_a,
        )
    # the measurement acquired lat samples ago is delivered now
    ja = k - lat
    delivered = ja >= 0 and m_valid[ja]
    # ---- supervisor region: delivery with the faults' latencies, gating, a frozen laser
    supervised = cfg_i[4] != 0
    if supervised:
        ja, delivered = deliver_newest(st.sup, k, m_valid, pl.lat_acq)
        flag = F_NONE
        if delivered:
            js = ja if pl.est_cfg[0] != 0.0 else k
            Ts_j, p_j = sensor_hist[js], p_me_plan[js]
            if cfg_i[8] != 0 and js == ja and st.acq_off[js]:  # acquired between samples: its own instant's sensor pose and plan
                Ts_j, p_j = st.acq_Ts[js], st.acq_plan[js]
            flag = screen_frame(st.sup, pl.sup_cfg, est, pl.est_cfg, k, ja, m_pos[ja], Ts_j, p_j, pl.sup_tr[ja], v3, st.sup_b3)
            delivered = flag == F_USED or flag == F_REACQUIRED
        rc.frame_flag[k] = flag
    # ---- end of the supervisor region
    ja_i = max(ja, 0)
    j = ja_i if pl.est_cfg[0] != 0.0 else k
    Ts_j, p_j, R_j = sensor_hist[j], p_me_plan[j], pl.R_me_plan[j]
    if cfg_i[8] != 0 and j == ja_i and st.acq_off[j]:  # acquired between samples: its own instant's sensor pose and plan
        Ts_j, p_j, R_j = st.acq_Ts[j], st.acq_plan[j], st.acq_R[j]
    estimator_step(est, pl.est_cfg, k, delivered, ja_i, m_pos[ja_i], m_rot[ja_i], True, Ts_j, p_j, R_j, True, R_a)
    # ---- supervisor region: the state machine on the estimator's data age
    hold = False
    stop = False
    if supervised:
        sup = st.sup
        rc.sup_reason[k] = supervise(sup, pl.sup_cfg, est)
        rc.sup_state[k] = int(sup[S_STATE])
        hold = sup[S_STATE] != TRACKING
        stop = sup[S_STATE] == PROTECTIVE_STOP
    # ---- end of the supervisor region
    for r in range(3):
        for c in range(3):
            dev_R[r, c] = est[DEV_R + 3 * r + c]
    deviation = rc.deviation
    for c in range(3):
        deviation[k, c] = Tw[0, c] * est[DEV] + Tw[1, c] * est[DEV + 1] + Tw[2, c] * est[DEV + 2]
    if k == K:
        _copy_rows(rc.command[k - 1], rc.command[k])
        _copy_rows(rc.q_s_cmd[k - 1], rc.q_s_cmd[k])
        return OK
    # reference over the horizon: the deviation applied to the master plan, through T_me_st; for pose outputs the
    # orientation log(Rw^T dev_R R_st_plan R0^T Rw) = log((Rw^T dev_R Rw) Q_task): the deviation in task axes once (R_b)
    if pose:
        mul3_into(dev_R, Tw, R_a)
        for r in range(3):
            for c in range(3):
                R_b[r, c] = Tw[0, r] * R_a[0, c] + Tw[1, r] * R_a[1, c] + Tw[2, r] * R_a[2, c]
    for i in range(P):
        kk = k + 1 + i
        if hold:  # supervisor region: the forecast decays toward the plan while the data is stale
            hold_forecast_into(st.sup, pl.sup_cfg, est, (i + 1) * T, v3)
        else:
            deviation_at_into(est, (i + 1) * T, v3, 0)
        for c in range(3):
            off = off_plan[kk, 0] * dev_R[c, 0] + off_plan[kk, 1] * dev_R[c, 1] + off_plan[kk, 2] * dev_R[c, 2]
            v3[c] = p_me_plan[kk, c] + v3[c] + off
        to_task_into(v3, Tw, ref[i], 0)
    rows = not hold and orientation_rows_into(est, pl.est_cfg, Tw, pl.Q_task, off_plan, k + 1, T, ref, pose, R_a, R_b)
    if pose and not rows:  # without the orientation's bank (or while the supervisor holds): the deviation now, held
        log_left_rows_into(R_b, pl.Q_task, k + 1, ref, 3)
    if stop:  # supervisor region: in a protective stop the controller is asked to stay where the slave is
        for i in range(P):
            for c in range(y.shape[0]):
                ref[i, c] = y[c]
    # no NaN or inf reaches a controller
    if _first_non_finite(y, ref, fail):
        fail[0] = k
        return BAD_MEASUREMENT
    return OK


@njit(cache=True, nogil=True, _nrt=False)
def actuate(k, pl, st, rc):  # pragma: no cover - compiled
    """Sample k from the command st.u on: the commanded pose, the slave's IK, both arms' servos; returns OK or IK_FAILED."""
    pose = pl.cfg_i[3] != 0
    Tw, R0 = pl.T_w_task, pl.R0
    u, T_cmd, R_a, R_b, v3, fail, q_s, q_new = st.u, st.T_cmd, st.R_a, st.R_b, st.v3, st.fail, st.q_s, st.q_new
    phi, gam, vmax, amax, limited = pl.phi, pl.gam, pl.vmax, pl.amax, st.limited
    command = rc.command
    for c in range(u.shape[0]):
        command[k, c] = u[c]
    if pose:
        for c in range(3):
            v3[c] = Tw[c, 0] * u[3] + Tw[c, 1] * u[4] + Tw[c, 2] * u[5]
        exp_so3_into(v3[0], v3[1], v3[2], R_a)
        mul3_into(R_a, R0, R_b)
    else:
        mul3_into(st.dev_R, pl.R_st_plan[k + 1], R_b)  # the desired orientation of the next sample, open loop
    _copy_rows(R_b, T_cmd[:3, :3])
    for c in range(3):
        T_cmd[c, 3] = u[0] * Tw[c, 0] + u[1] * Tw[c, 1] + u[2] * Tw[c, 2] + Tw[c, 3]
    # ---- supervisor region: a protective stop brakes the slave's drives (the command is not used)
    supervised = pl.cfg_i[4] != 0
    if supervised and st.sup[S_STATE] == PROTECTIVE_STOP:
        return _brake(k, pl, st, rc)
    # ---- end of the supervisor region
    # the IK starts from the last two solutions' extrapolation, 2 q(k-1) - q(k-2) (2 evaluations where the slave's joints take
    # 3-4), once two samples in a row were solved; without them, or if that fails, at the slave's joints: their tool pose is
    # the measurement's (observe's st.T_st) if they are still the recorded ones
    q_rec = rc.q_s[k]
    same = True
    for c in range(q_s.shape[0]):
        same &= q_s[c] == q_rec[c]
    prev, seed, hist = st.ik_prev, st.ik_seed, st.ik_hist
    for c in range(q_s.shape[0]):
        seed[c] = 2.0 * prev[0, c] - prev[1, c]
    ok, res, warm = arm_ik_warm_ws(pl.s_consts, pl.s_jtype, pl.s_qlim, T_cmd, seed, hist[0] >= 2, q_s, st.T_st, same, IK_TOL, IK_ITERATIONS,
                                   q_new, st.ik_work, st.ik_piv)
    if ok:
        hist[0] += 1
        hist[1] += warm
        for c in range(q_s.shape[0]):
            prev[1, c] = prev[0, c]
            prev[0, c] = q_new[c]
    if not ok and supervised:  # supervisor region: an unreachable command stops the slave for good
        enter_stop(st.sup, R_IK, -1, res)
        return _brake(k, pl, st, rc)
    if supervised:  # supervisor region: so does a target that must not be sent (a singularity ahead, beyond the limits)
        sc = pl.sup_cfg
        chk, joint, value = command_check(pl.s_consts, pl.s_jtype, pl.s_qlim, q_s, st.qd_s, q_new, amax, vmax, sc[C_MIN_W], sc[C_LOOK],
                                          sc[C_MARGIN], sc[C_LEAD], st.sup_J, st.sup_JJ, st.sup_q)
        if chk != CHECK_OK:
            enter_stop(st.sup, R_CHECK0 + chk, joint, value)
            return _brake(k, pl, st, rc)
    if not ok:
        fail[0] = k + 1
        fail[1] = res
        fail[2] = T_cmd[0, 3]
        fail[3] = T_cmd[1, 3]
        fail[4] = T_cmd[2, 3]
        return IK_FAILED
    _copy_rows(q_new, rc.q_s_cmd[k])
    if pl.cfg_i[5] != 0:  # the physics plant: both arms in MuJoCo
        _physics(k, pl, st, rc, q_new)
        return OK
    n_p, T_p = pl.cfg_i[6], pl.cfg_f[3]  # the plant's periods in this one, the command held over them
    if pl.cfg_i[8] != 0:  # a laser acquisition may fall between the samples: one plant period at a time
        for i in range(1, n_p + 1):
            servo_period(q_s, st.qd_s, q_new, phi, gam, vmax, amax, T_p, 1, limited)
            servo_period(st.q_m, st.qd_m, pl.q_ff[k], phi, gam, vmax, amax, T_p, 1, limited)
            if i < n_p and (k * n_p + i) % pl.cfg_i[7] == 0:
                laser_between(k, i, pl, st, q_s, st.q_m)
        return OK
    servo_period(q_s, st.qd_s, q_new, phi, gam, vmax, amax, T_p, n_p, limited)
    servo_period(st.q_m, st.qd_m, pl.q_ff[k], phi, gam, vmax, amax, T_p, n_p, limited)
    return OK


@njit(cache=True, nogil=True)
def _brake(k, pl, st, rc):  # pragma: no cover - compiled
    """Supervisor region: the slave decelerates to rest (:func:`~dualarm.coordination.supervisor.brake_step`), the master goes on."""
    q_s = st.q_s
    st.ik_hist[0] = 0  # the IK's warm start begins again after the slave was braked
    brake_step(st.sup, q_s, st.qd_s, pl.amax, pl.s_qlim, pl.cfg_f[0])
    _copy_rows(q_s, rc.q_s_cmd[k])
    if pl.cfg_i[5] != 0:  # the physics plant: the braked posture is the slave's set-point
        _physics(k, pl, st, rc, rc.q_s_cmd[k])
    elif pl.cfg_i[8] != 0:  # the master one plant period at a time, the laser between the samples (the slave braked at once)
        n_p = pl.cfg_i[6]
        for i in range(1, n_p + 1):
            servo_period(st.q_m, st.qd_m, pl.q_ff[k], pl.phi, pl.gam, pl.vmax, pl.amax, pl.cfg_f[3], 1, st.limited)
            if i < n_p and (k * n_p + i) % pl.cfg_i[7] == 0:
                laser_between(k, i, pl, st, q_s, st.q_m)
    else:
        servo_period(st.q_m, st.qd_m, pl.q_ff[k], pl.phi, pl.gam, pl.vmax, pl.amax, pl.cfg_f[3], pl.cfg_i[6], st.limited)
    return OK


@njit(cache=True, nogil=True)
def _physics(k, pl, st, rc, q_set):  # pragma: no cover - compiled
    """The physics plant, period k -> k+1: the slave towards ``q_set`` (:func:`~dualarm.plant._mj_kernel.arm_period`),
    the master from its run (its drive follows the plan whatever the slave does: computed once per cell by the
    same kernel, :func:`dualarm.sim.physics_stage.master_run`); joint states into ``st``, the slave's torques into ``rc``."""
    if pl.cfg_i[8] != 0:  # a laser acquisition may fall between the samples: the slave one plant period at a time
        _physics_between(k, pl, st, rc, q_set)
        return
    v = st.ph_s
    arm_period(pl.ph_addr, v[0], v[1], v[2], v[3], q_set, st.ph_zero, pl.ph_cfg, st.ph_acc, st.ph_tau)
    _copy_rows(v[1], st.q_s)
    _copy_rows(v[2], st.qd_s)
    _copy_rows(v[4], rc.tau_s[k + 1])
    _copy_rows(pl.m_run[0, k + 1], st.q_m)
    _copy_rows(pl.m_run[1, k + 1], st.qd_m)


@njit(cache=True, nogil=True)
def _physics_between(k, pl, st, rc, q_set):  # pragma: no cover - compiled
    """:func:`_physics` with the slave one plant period (``ph_cfg1``) at a time and the laser between the samples
    (:func:`laser_between`); the master's joints there interpolated between the samples of its run (kept by sample)."""
    v, run, q_m = st.ph_s, pl.m_run, st.q_m
    n_p = pl.cfg_i[6]
    for i in range(1, n_p + 1):
        arm_period(pl.ph_addr, v[0], v[1], v[2], v[3], q_set, st.ph_zero, pl.ph_cfg1, st.ph_acc, st.ph_tau)
        if i < n_p and (k * n_p + i) % pl.cfg_i[7] == 0:
            f = i / n_p
            for c in range(q_m.shape[0]):
                q_m[c] = run[0, k, c] + f * (run[0, k + 1, c] - run[0, k, c])
            laser_between(k, i, pl, st, v[1], q_m)  # the slave's joints are MuJoCo's qpos
    _copy_rows(v[1], st.q_s)
    _copy_rows(v[2], st.qd_s)
    _copy_rows(v[4], rc.tau_s[k + 1])
    _copy_rows(run[0, k + 1], q_m)
    _copy_rows(run[1, k + 1], st.qd_m)


@njit(cache=True, nogil=True, _nrt=False)
def dmc_record(k, ws, ws_off, predicted, snap_free, snap_err, snap_every):  # pragma: no cover - compiled
    """After a DMC step on workspace ``ws``: y(k+1|k) = free(k+1) + a_1 du(k) into predicted[k+1], and every snap_every samples the horizon's free response and error."""
    o_a, o_d, o_f, o_r, N, nu, P = ws_off[0], ws_off[2], ws_off[3], ws_off[4], ws_off[5], ws_off[6], ws_off[7]
    ny = predicted.shape[1]
    for o in range(ny):
        s = 0.0
        for jj in range(nu):
            s += ws[o_a + (o * nu + jj) * 2 * N] * ws[o_d + jj]  # a is stored twice over (2N)
        predicted[k + 1, o] = ws[o_f + o * P] + s  # free is output-major
    if k % snap_every == 0:
        i = k // snap_every
        for r in range(P * ny):
            snap_free[i, r] = ws[o_f + r]
            snap_err[i, r] = ws[o_r + r]


@njit(cache=True, nogil=True, _nrt=False)
def run_fused(pl, st, rc, kind, ws, ws_off, pid_f, pid_st, snap_free, snap_err, snap_every, qd):  # pragma: no cover - compiled
    """Every sample in one compiled call: observe, the controller (DMC on ``ws``, PID on ``pid_f``, ``pid_st``, or QDMC on ``qd``), actuate.

    ``qd`` = (F, I, J, cfg, iters): QDMC's pack (:class:`dualarm.control._qp.QDMCPack`), a (6, 6)
    Jacobian scratch, cfg int64 [joint-speed move matrix (0/1), fallbacks (out)], iterations per
    sample (K,); for QDMC snap_free / snap_err take the free response / the moves dU.  The QDMC
    step's time includes forming the move matrix from the Jacobian.
    Returns the status of the sample that stopped the run, or OK.
    """
    K = rc.reference.shape[0] - 1
    u = st.u
    ny = u.shape[0]
    o_u = ws_off[1]
    for k in range(K):
        status = observe(k, pl, st, rc)
        if status != OK:
            return status
        t0 = now_ns()
        if kind == DMC_KIND:
            if dmc_ws_step(ws, st.ref, st.y) != 0:
                return BAD_SHAPE
            for c in range(ny):
                u[c] = ws[o_u + c]
        elif kind == QDMC_KIND:
            qs = qdmc_fused_step(pl.s_consts, pl.s_jtype, st.q_s, pl.T_w_task, st.ref, st.y, qd[0], qd[1], qd[2], qd[3][0] != 0)
            if qs < -99:  # the kernel's BAD_INPUT (no NaN reaches it: observe refuses)
                return BAD_SHAPE
            if qs != 1:
                qd[3][1] += 1
        else:
            pid_step(pid_f, pid_st, st.y, st.ref[0], u)
        rc.step_time[k] = (now_ns() - t0) * 1e-9
        st.steps[0] += 1
        if kind == DMC_KIND:
            dmc_record(k, ws, ws_off, rc.predicted, snap_free, snap_err, snap_every)
        elif kind == QDMC_KIND:
            qdmc_record(k, qd[0], qd[1], u, rc.predicted, qd[4], snap_free, snap_err, snap_every)
        status = actuate(k, pl, st, rc)
        if status != OK:
            return status
    return observe(K, pl, st, rc)


def run_stepwise(pl, st, rc, controller, before_step=None, dmc_ws=None, snapshots=None, snap_every: int = 100, name: str = "controller") -> int:
    """Every sample from Python: :func:`observe`, ``controller.step(y, reference)``, :func:`actuate`.

    ``before_step(q_slave)``, if given, runs before each step (QDMC's
    joint-speed move matrix).  ``dmc_ws`` = (workspace, offsets, snap_free,
    snap_err) for a DMC on its compiled workspace: its predictions are read
    as :func:`run_fused` reads them; otherwise a controller with
    ``prediction`` gives ``next_prediction`` and, every ``snap_every``
    samples, ``prediction[:, :3]`` into ``snapshots``.  Returns the status.
    """
    K = rc.reference.shape[0] - 1
    ny = st.u.shape[0]
    has_pred = dmc_ws is None and hasattr(controller, "prediction")
    clock = time.perf_counter_ns
    for k in range(K):
        status = observe(k, pl, st, rc)
        if status != OK:
            return status
        if before_step is not None:
            before_step(st.q_s.copy())
        y, ref = st.y.copy(), st.ref.copy()  # the controller's to keep
        t0 = clock()
        u = controller.step(y, ref)
        rc.step_time[k] = (clock() - t0) * 1e-9
        st.steps[0] += 1
        st.u[:] = checked_command(u, ny, name)
        if dmc_ws is not None:
            dmc_record(k, dmc_ws[0], dmc_ws[1], rc.predicted, dmc_ws[2], dmc_ws[3], snap_every)
        elif has_pred:
            rc.predicted[k + 1] = controller.next_prediction
            if k % snap_every == 0 and snapshots is not None:
                snapshots[k] = np.array(controller.prediction, dtype=float)[:, :3].copy()
        status = actuate(k, pl, st, rc)
        if status != OK:
            return status
    return observe(K, pl, st, rc)


def checked_command(u, ny: int, name: str) -> np.ndarray:
    """A controller's command as (ny,) finite floats, or a one-line ConfigError naming the controller."""
    from dualarm.errors import ConfigError

    try:
        v = np.asarray(u, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: step() must return {ny} numbers (the task-frame command), got {type(u).__name__}", "controller") from None
    if v.shape != (ny,):
        if v.size == ny:
            v = v.reshape(ny)
        else:
            raise ConfigError(f"{name}: step() must return {ny} numbers (the task-frame command), got shape {v.shape}", "controller")
    if not np.isfinite(v).all():
        i = int(np.argwhere(~np.isfinite(v))[0][0])
        raise ConfigError(f"{name}: step() returned u[{i}] = {float(v[i])!r}; a command must be finite", "controller")
    return v


def output_now(pl: Plan, st: State) -> np.ndarray:
    """y at the current joint states (the controller's y0), as :func:`observe` measures it."""
    measure(pl, st)
    return st.y.copy()


__all__ = [
    "BAD_MEASUREMENT", "BAD_SHAPE", "DMC_KIND", "IK_FAILED", "OK", "PID_KIND", "Plan", "QDMC_KIND", "Record", "STOPPED", "State",
    "actuate", "checked_command", "dmc_offsets", "dmc_record", "estimator_state", "observe", "output_now", "prepare",
    "run_fused", "run_stepwise", "supervisor_settings",
]

# the kernels above call the stages' kernels in other files: a change there must recompile them
drop_stale(
    observe,
    __file__,
    ["control/_kernels.py", "control/pid.py", "coordination/estimator.py", "coordination/frames.py", "coordination/kalman.py", "coordination/kalman_model.py", "coordination/kalman_orientation.py", "coordination/sensor.py",
     "coordination/supervisor.py", "robot/_command_check.py", "robot/_kin_kernels.py", "robot/_kin_fk.py", "robot/_kin_ik.py", "robot/servo.py", "control/_qp.py", "control/_qp_solver.py", "control/_qp_factor.py", "sim/_qdmc_fused.py", "sim/_laser_between.py", "sim/loop_data.py", "plant/_mj_kernel.py", "control/_qp_dynamic.py"],
)
