"""The safety supervisor: between the estimator and the slave's reference.

It watches the laser's data and decides, every sample, what the slave may do:

``tracking``
    the reference is the master's plan corrected by the estimated deviation;
``hold``
    the data is stale (older than the laser's latency and period plus
    ``stale_after``) but younger than ``max_data_age``: the estimator
    predicts, and the deviation's forecast decays (time constant
    ``hold_decay``) toward the plan plus the deviation's slow mean (a
    first-order mean of the tracked deviation, time constant
    :data:`MEAN_TIME_CONSTANT_S`), so that a long prediction never runs away;
``protective_stop``
    the data is older than ``max_data_age``, or the slave's next joint
    command must not be sent: its IK failed, or
    :func:`dualarm.robot._command_check.command_check` finds a singularity
    ahead (manipulability below ``min_manipulability`` at the target or
    ``singularity_lookahead`` ahead), a command beyond the joint limits (the
    target, or where the braked joints would come to rest, within
    ``joint_limit_margin`` of a limit) or beyond the joint speed limit (a
    target farther than ``max_command_lead`` at full speed): the slave's
    drives decelerate every joint to rest at a constant rate, all joints
    together, the slowest at its acceleration limit (:func:`brake_step`);
    commands stay finite and inside the joint limits.

Back to ``tracking`` after ``resume_after`` of good data (from a protective
stop also only once the slave is at rest; a stop because of the command
(IK, singularity, limits) is final, as is any stop with ``resume = false``).

Frames are screened before the estimator sees them (:func:`screen_frame`):

* gating: a frame whose innovation (its deviation from the plan minus the
  estimator's forecast for its acquisition) exceeds ``gate_sigma`` standard
  deviations on an axis is rejected.  With the Kalman bank
  (:mod:`dualarm.coordination.kalman`) the forecast is the bank's mixture
  mean at the acquisition and the standard deviation its prediction's:
  ``sqrt(var + R)``, the mixture's predicted variance (each model's plus the
  spread of their means) and the laser's noise variance.  The hold and
  polynomial estimators carry no uncertainty, so there it is
  ``sqrt(noise_std^2 + gate_floor^2 + (gate_growth x data age)^2)``: the
  laser's noise, a floor for what they do not model (vibration between
  frames), and a growth with the data's age (the master may have moved
  while no data came).  Both add the plan's transient, ``(rate x data
  age)^2`` per axis, where ``rate`` is the fastest change, over the last
  :data:`TRANSIENT_WINDOW_S`, of the master's own lag behind its plan (its
  servos on their feedforward without disturbance,
  :func:`dualarm.sim.faults.plan_transient_rate`): a deviation no estimator
  here models, which the plan makes (the paper's path starts at speed from
  rest: 0.3 mm a sample at first).  ``reacquire_frames`` consecutive
  rejected frames that agree with each other (within the gate) are a real
  step (a workpiece slip): the last is accepted and the estimator restarts
  from it (the tracker, or the bank);
* a frozen laser: ``freeze_frames`` bit-identical frames in a row, while
  the sensor has noise or has moved, are stale data (never used);
* a non-finite frame never arrives (the laser drops it).

One implementation: compiled kernels on flat arrays (layouts below), called
by the closed loop (:mod:`dualarm.sim.loop`) in both runners.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dualarm._jitcache import drop_stale
from dualarm.coordination import kalman as kb
from dualarm.coordination.estimator import AGE, DEV, HAS_FILT, UPDATES, deviation_at_into

#: supervisor states, as recorded per sample (ControllerRun.supervisor_state)
TRACKING, HOLD, PROTECTIVE_STOP = 0, 1, 2
STATE_NAMES = ("tracking", "hold", "protective_stop")
#: why a transition happened (ControllerRun.supervisor_reason, 0 where none)
R_NONE, R_STALE, R_DATA_AGE, R_IK, R_RESUMED, R_SINGULAR, R_JOINT_LIMIT, R_SPEED = 0, 1, 2, 3, 4, 5, 6, 7
REASONS = ("", "data stale", "data older than max_data_age_ms", "the slave's IK failed (a command beyond the limits)",
           "good data for resume_after_ms", "a singularity ahead (manipulability below min_manipulability)",
           "a command beyond the joint limits (within joint_limit_margin_deg of a limit)",
           "a command beyond the joint speed limit (farther than max_command_lead_ms at full speed)")
#: the command checks' codes (dualarm.robot._command_check.CHECK_*) are these reasons less R_CHECK0
R_CHECK0 = 4
#: what happened to the frame delivered at a sample (ControllerRun.frame_flag)
F_NONE, F_USED, F_GATED, F_FROZEN, F_REACQUIRED = 0, 1, 2, 3, 4
#: time constant of the deviation's slow mean, toward which a hold decays (s)
MEAN_TIME_CONSTANT_S = 0.5
#: the gate's plan transient: the fastest change of the master's lag behind its plan over this window before a frame (s),
#: the estimators' memory of a rate (the polynomial tracker's at 20 Hz is 8 ms; the Kalman bank's drift rate longer)
TRANSIENT_WINDOW_S = 0.05

#: the state array (float64)
S_STATE, S_GOOD, S_DELIV, S_SAME, S_MOVED, S_REJ_RUN, S_CONS = 0, 1, 2, 3, 4, 5, 6
S_LASTF, S_LASTTS, S_REJD, S_MEAN, S_DECEL = 7, 10, 13, 16, 19
S_DECEL_SET, S_AT_REST, S_PENDING, S_FINAL, S_HAS_LAST = 25, 26, 27, 28, 29
#: the first command stop's joint (-1: none) and the value that failed its check (manipulability, rad, s)
S_WHY_J, S_WHY_V = 30, 31
SUP_SIZE = 32
#: the settings array (float64): max data age (samples), stale after (samples), resume after (samples),
#: resume (0/1), hold decay (s), gate sigma, gate floor (m), gate growth (m/s), reacquire frames,
#: freeze frames, laser noise std (m), period (s); the command checks: min manipulability, its look-ahead (s),
#: joint limit margin (rad), max command lead (s)
C_MAX_AGE, C_STALE, C_RESUME, C_RESUME_ON, C_DECAY, C_SIGMA, C_FLOOR, C_GROWTH, C_REACQ, C_FREEZE, C_NOISE, C_T = range(12)
C_MIN_W, C_LOOK, C_MARGIN, C_LEAD = 12, 13, 14, 15
CFG_SIZE = 16


def supervisor_state() -> np.ndarray:
    """A fresh state: tracking, nothing delivered yet."""
    s = np.zeros(SUP_SIZE)
    s[S_DELIV] = -1.0
    s[S_WHY_J] = -1.0
    return s


def supervisor_settings(spec, period_s: float, latency_samples: int, every: int, noise_std_m: float) -> np.ndarray:
    """The kernels' settings from a :class:`~dualarm.task.scenario.SupervisorSpec` and the laser's timing (samples).

    ``every``: the longest gap between two frames, samples (on a multi-rate loop's plant grid the gaps alternate,
    e.g. 3 and 2 samples for a 100 Hz laser at 4 ms / 1 ms: 3).
    """
    T = period_s
    nominal = latency_samples + every - 1  # the data's age just before the next frame arrives, samples
    cfg = np.zeros(CFG_SIZE)
    cfg[C_MAX_AGE] = spec.max_data_age_ms * 1e-3 / T
    cfg[C_STALE] = nominal + spec.stale_after_ms * 1e-3 / T
    cfg[C_RESUME] = round(spec.resume_after_ms * 1e-3 / T)
    cfg[C_RESUME_ON] = 1.0 if spec.resume else 0.0
    cfg[C_DECAY] = spec.hold_decay_ms * 1e-3
    cfg[C_SIGMA] = spec.gate_sigma
    cfg[C_FLOOR] = spec.gate_floor_mm * 1e-3
    cfg[C_GROWTH] = spec.gate_growth_mm_s * 1e-3
    cfg[C_REACQ] = spec.reacquire_frames
    cfg[C_FREEZE] = spec.freeze_frames
    cfg[C_NOISE] = noise_std_m
    cfg[C_T] = T
    cfg[C_MIN_W] = spec.min_manipulability
    cfg[C_LOOK] = spec.singularity_lookahead_ms * 1e-3
    cfg[C_MARGIN] = math.radians(spec.joint_limit_margin_deg)
    cfg[C_LEAD] = spec.max_command_lead_ms * 1e-3
    return cfg


@njit(cache=True, nogil=True)
def deliver_newest(sup, k, m_valid, lat_acq):  # pragma: no cover - compiled
    """The newest valid frame due by sample k (acquired at j, due at j + lat_acq[j]) not yet delivered: (j, True), or (-1, False).

    Older frames still in flight are discarded when a newer one arrives
    first (as :meth:`LaserSensor.poll` does).
    """
    best = -1
    j0 = int(sup[S_DELIV]) + 1
    for j in range(max(j0, 0), k + 1):
        if m_valid[j] and j + lat_acq[j] <= k:
            best = j
    if best < 0:
        return -1, False
    sup[S_DELIV] = best
    return best, True


@njit(cache=True, nogil=True)
def screen_frame(sup, cfg, est, est_cfg, k, j_acq, pos, Ts, p_plan, tr, v3, b3):  # pragma: no cover - compiled
    """A delivered frame (acquired at ``j_acq``, position ``pos`` in the sensor frame ``Ts``, plan ``p_plan``, world, m): use it?

    ``est_cfg``: the estimator's settings (the Kalman bank's, if it has one);
    ``tr`` (3,): the plan's transient rate at the acquisition (m/s, see the
    module docstring).  Returns F_USED, F_GATED, F_FROZEN or F_REACQUIRED
    (``v3``: the forecast, ``b3``: the bounds, 3 scratch each).
    """
    # a frozen laser: bit-identical frames while the sensor has noise or moves
    same = sup[S_HAS_LAST] != 0.0 and pos[0] == sup[S_LASTF] and pos[1] == sup[S_LASTF + 1] and pos[2] == sup[S_LASTF + 2]
    if same:
        sup[S_SAME] += 1.0
        for c in range(3):
            if abs(Ts[c, 3] - sup[S_LASTTS + c]) > 1e-12:
                sup[S_MOVED] = 1.0
    else:
        sup[S_SAME] = 0.0
        sup[S_MOVED] = 0.0
    sup[S_HAS_LAST] = 1.0
    for c in range(3):
        sup[S_LASTF + c] = pos[c]
        sup[S_LASTTS + c] = Ts[c, 3]
    if sup[S_SAME] >= cfg[C_FREEZE] - 1.0 and (cfg[C_NOISE] > 0.0 or sup[S_MOVED] != 0.0):
        return F_FROZEN
    if est[UPDATES] == 0.0:
        return F_USED
    # the innovation against the estimator's forecast for the frame's acquisition, and its standard deviation per axis
    T = cfg[C_T]
    bank = est[kb.KB] != 0.0 and est[kb.KB + kb.K_HAS] != 0.0
    if bank:
        tau = (j_acq - est[kb.KB + kb.K_J]) * T
        R = est_cfg[kb.C0 + kb.C_R]
        age_s = max(tau, T)
        mo = kb.mixture_all(est, est_cfg, tau)  # means (3), variances (3)
        for c in range(3):
            g = tr[c] * age_s
            v3[c] = est[mo + c]
            b3[c] = cfg[C_SIGMA] * math.sqrt(est[mo + 3 + c] + R + g * g)
    else:
        deviation_at_into(est, (j_acq - (k - 1)) * T, v3, 0)
        age_s = (est[AGE] + 1.0) * T
        g = cfg[C_GROWTH] * age_s
        base = cfg[C_NOISE] * cfg[C_NOISE] + cfg[C_FLOOR] * cfg[C_FLOOR] + g * g
        for c in range(3):
            t = tr[c] * age_s
            b3[c] = cfg[C_SIGMA] * math.sqrt(base + t * t)
    d0 = Ts[0, 0] * pos[0] + Ts[0, 1] * pos[1] + Ts[0, 2] * pos[2] + Ts[0, 3] - p_plan[0]
    d1 = Ts[1, 0] * pos[0] + Ts[1, 1] * pos[1] + Ts[1, 2] * pos[2] + Ts[1, 3] - p_plan[1]
    d2 = Ts[2, 0] * pos[0] + Ts[2, 1] * pos[1] + Ts[2, 2] * pos[2] + Ts[2, 3] - p_plan[2]
    if abs(d0 - v3[0]) <= b3[0] and abs(d1 - v3[1]) <= b3[1] and abs(d2 - v3[2]) <= b3[2]:
        sup[S_REJ_RUN] = 0.0
        sup[S_CONS] = 0.0
        return F_USED
    # rejected: a run of rejected frames that agree with each other is a real step
    agree = (sup[S_REJ_RUN] > 0.0 and abs(d0 - sup[S_REJD]) <= b3[0] and abs(d1 - sup[S_REJD + 1]) <= b3[1]
             and abs(d2 - sup[S_REJD + 2]) <= b3[2])
    sup[S_CONS] = sup[S_CONS] + 1.0 if agree else 1.0
    sup[S_REJ_RUN] += 1.0
    sup[S_REJD], sup[S_REJD + 1], sup[S_REJD + 2] = d0, d1, d2
    if sup[S_CONS] >= cfg[C_REACQ]:
        sup[S_REJ_RUN] = 0.0
        sup[S_CONS] = 0.0
        est[HAS_FILT] = 0.0  # the estimator restarts from this frame (no rate from before the step) ...
        if est[kb.KB] != 0.0:
            est[kb.KB + kb.K_HAS] = 0.0  # ... the bank too (its models restart there, equally weighted)
        return F_REACQUIRED
    return F_GATED


@njit(cache=True, nogil=True)
def supervise(sup, cfg, est):  # pragma: no cover - compiled
    """After the estimator's step: the state machine; returns the transition's reason (R_NONE if none)."""
    age = est[AGE]
    state = sup[S_STATE]
    fresh = age <= cfg[C_STALE]
    if fresh:
        sup[S_GOOD] += 1.0
    else:
        sup[S_GOOD] = 0.0
    reason = R_NONE
    if sup[S_PENDING] != 0.0:  # a stop entered by the actuation (the IK)
        reason = int(sup[S_PENDING])
        sup[S_PENDING] = 0.0
    elif state != PROTECTIVE_STOP and age > cfg[C_MAX_AGE]:
        sup[S_STATE] = PROTECTIVE_STOP
        sup[S_DECEL_SET] = 0.0
        reason = R_DATA_AGE
    elif state == TRACKING and not fresh:
        sup[S_STATE] = HOLD
        reason = R_STALE
    elif state == HOLD and sup[S_GOOD] >= cfg[C_RESUME]:
        sup[S_STATE] = TRACKING
        reason = R_RESUMED
    elif (state == PROTECTIVE_STOP and sup[S_GOOD] >= cfg[C_RESUME] and cfg[C_RESUME_ON] != 0.0
          and sup[S_AT_REST] != 0.0 and sup[S_FINAL] == 0.0):
        sup[S_STATE] = TRACKING
        reason = R_RESUMED
    if sup[S_STATE] == TRACKING and est[UPDATES] > 0.0:
        a = cfg[C_T] / MEAN_TIME_CONSTANT_S
        for c in range(3):
            sup[S_MEAN + c] += a * (est[DEV + c] - sup[S_MEAN + c])
    return reason


@njit(cache=True, nogil=True)
def hold_forecast_into(sup, cfg, est, h, out):  # pragma: no cover - compiled
    """out[0:3] = the deviation (m) h seconds ahead in hold: the estimator's forecast, decaying toward the slow mean with the data's age."""
    deviation_at_into(est, h, out, 0)
    over = est[AGE] - cfg[C_STALE]
    if over > 0.0:
        w = math.exp(-over * cfg[C_T] / cfg[C_DECAY])
        for c in range(3):
            out[c] = sup[S_MEAN + c] + (out[c] - sup[S_MEAN + c]) * w


@njit(cache=True, nogil=True)
def enter_stop(sup, reason, joint=-1, value=0.0):  # pragma: no cover - compiled
    """A protective stop from the actuation, final (the command could not be sent: R_IK, R_SINGULAR, R_JOINT_LIMIT, R_SPEED); reported at the next sample.

    ``joint`` and ``value``: what failed the command check (kept for the first such stop).
    """
    if sup[S_STATE] != PROTECTIVE_STOP:
        sup[S_PENDING] = reason
    if sup[S_FINAL] == 0.0:
        sup[S_WHY_J] = joint
        sup[S_WHY_V] = value
    sup[S_STATE] = PROTECTIVE_STOP
    sup[S_DECEL_SET] = 0.0
    sup[S_FINAL] = 1.0


@njit(cache=True, nogil=True)
def brake_step(sup, q, qd, amax, qlim, T):  # pragma: no cover - compiled
    """One sample of the protective stop's deceleration: every joint to rest together, the slowest at its limit ``amax`` (rad/s^2).

    On entry the time to rest t = max_i |qd_i| / amax_i fixes each joint's
    constant deceleration |qd_i| / t; positions integrate exactly
    (trapezoid of the speed) and never leave ``qlim`` (2, n).  Sets S_AT_REST.
    """
    n = q.shape[0]
    if sup[S_DECEL_SET] == 0.0:
        t = 0.0
        for i in range(n):
            t = max(t, abs(qd[i]) / amax[i])
        for i in range(n):
            sup[S_DECEL + i] = abs(qd[i]) / t if t > 0.0 else 0.0
        sup[S_DECEL_SET] = 1.0
    rest = True
    for i in range(n):
        v = qd[i]
        dv = sup[S_DECEL + i] * T
        nv = 0.0 if abs(v) <= dv else v - math.copysign(dv, v)
        x = q[i] + 0.5 * (v + nv) * T
        if x < qlim[0, i]:
            x, nv = qlim[0, i], 0.0
        elif x > qlim[1, i]:
            x, nv = qlim[1, i], 0.0
        q[i] = x
        qd[i] = nv
        rest = rest and nv == 0.0
    sup[S_AT_REST] = 1.0 if rest else 0.0


__all__ = [
    "F_FROZEN", "F_GATED", "F_NONE", "F_REACQUIRED", "F_USED", "HOLD", "PROTECTIVE_STOP", "REASONS", "STATE_NAMES", "TRACKING",
    "brake_step", "deliver_newest", "enter_stop", "hold_forecast_into", "screen_frame", "supervise", "supervisor_settings",
    "supervisor_state",
]

# the kernels above call the estimator's kernels: a change there must recompile them
drop_stale(screen_frame, __file__, ["coordination/estimator.py", "coordination/frames.py", "coordination/kalman.py", "coordination/kalman_model.py",
                                     "coordination/kalman_orientation.py", "coordination/sensor.py"])
