"""Fault injection: the scenario's ``[[faults]]`` as the loop's arrays, the master's faults on the cell, and what happened.

* laser faults become per-sample arrays the laser kernel and the delivery
  read (:func:`laser_fault_arrays`): a mode (blackout, freeze), a position
  offset (NaN for ``nan``, seeded random offsets for ``outliers``) and a
  latency per acquisition (``latency_spike``);
* master faults change the cell (:func:`faulted_cell`): ``master_jump``
  adds a step to the master end's unplanned displacement (the workpiece
  slips in the gripper), ``master_stop`` retimes the whole plan (the
  master's joints, its end, the relative pose, the seam's arc length) so
  that it decelerates to rest at a constant rate and stays: the slave's
  reference follows the master's real motion, not the plan it had;
* :func:`plan_transient_rate` is the gate's plan transient: how fast the
  master's own lag behind its plan changes (its servos on their
  feedforward, without disturbance, as the loop drives them);
* :func:`supervisor_events` and :func:`fault_metrics` turn the recorded
  arrays into events.json's list and metrics.json's ``supervisor`` block.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from dualarm._jitcache import drop_stale
from dualarm.coordination.sensor import MODE_BLACKOUT, MODE_FREEZE
from dualarm.coordination.supervisor import (
    F_FROZEN,
    F_GATED,
    R_IK,
    R_JOINT_LIMIT,
    R_SINGULAR,
    R_SPEED,
    REASONS,
    STATE_NAMES,
    TRANSIENT_WINDOW_S,
)
from dualarm.errors import ConfigError
from dualarm.robot._kin_fk import fk_into
from dualarm.robot.servo import servo_period

#: the seed stream of the outliers' draws (added to the scenario's seed)
OUTLIER_SEED = 4099
#: recovery: the error is back within this of its pre-fault level (m) ...
RECOVERY_BAND_M = 0.05e-3
#: ... and stays there this long (s); the pre-fault level is the error's maximum over PRE_FAULT_S before the fault
RECOVERY_HOLD_S = 0.1
PRE_FAULT_S = 0.1


def check_faults(sc, samples: int, period_s: float) -> None:
    """Every fault inside the run (start and, for a window, its end): a ConfigError naming the fault otherwise."""
    run_s = samples * period_s
    for i, f in enumerate(sc.faults):
        if f.start_s >= run_s:
            raise ConfigError(f"{f.kind} starts at {f.start_s:g} s, after the run's end ({run_s:g} s)", f"faults[{i}].start_s")
        if f.duration_s is not None and f.start_s + f.duration_s > run_s + 1e-9:
            raise ConfigError(
                f"{f.kind} ends at {f.start_s + f.duration_s:g} s, after the run's end ({run_s:g} s)", f"faults[{i}].duration_s"
            )


def _window(f, period_s: float, n: int) -> tuple[int, int]:
    """Samples [k0, k1) of a fault's window."""
    k0 = int(math.ceil(f.start_s / period_s - 1e-9))
    k1 = n if f.duration_s is None else int(math.ceil((f.start_s + f.duration_s) / period_s - 1e-9))
    return min(k0, n), min(max(k1, k0 + 1), n)


def laser_fault_arrays(sc, n: int, period_s: float, latency_samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mode (n,) int64, offset (n, 3) m, latency by acquisition (n,) int64 samples) of the scenario's laser faults."""
    mode = np.zeros(n, dtype=np.int64)
    off = np.zeros((n, 3))
    lat = np.full(n, latency_samples, dtype=np.int64)
    for i, f in enumerate(sc.faults):
        k0, k1 = _window(f, period_s, n)
        if f.kind == "blackout":
            mode[k0:k1] = MODE_BLACKOUT
        elif f.kind == "freeze":
            mode[k0:k1] = MODE_FREEZE
        elif f.kind == "nan":
            off[k0:k1] = np.nan
        elif f.kind == "latency_spike":
            lat[k0:k1] = int(round(f.latency_ms * 1e-3 / period_s))
        elif f.kind == "outliers":
            rng = np.random.default_rng([sc.seed, OUTLIER_SEED, i])
            m = k1 - k0
            hit = rng.random(m) < f.probability
            d = rng.normal(size=(m, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            off[k0:k1] += np.where(hit[:, None], d * f.magnitude_mm * 1e-3, 0.0)
    return mode, off, lat


def _retime(a: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Rows of ``a`` at fractional indices ``tau`` (linear between rows)."""
    i = np.clip(np.floor(tau).astype(int), 0, len(a) - 1)
    i1 = np.minimum(i + 1, len(a) - 1)
    w = (tau - i).reshape((-1,) + (1,) * (a.ndim - 1))
    return a[i] * (1.0 - w) + a[i1] * w


def _orthonormal(R: np.ndarray) -> np.ndarray:
    """The nearest rotations (polar decomposition) of (n, 3, 3) near-rotations."""
    u, _, vt = np.linalg.svd(R)
    return u @ vt


def stop_time_law(n: int, k0: int, decel_samples: float) -> np.ndarray:
    """Plan index tau(k): k up to k0, then a speed falling linearly from 1 to 0 over ``decel_samples``, then constant."""
    tau = np.arange(n, dtype=float)
    if k0 >= n:
        return tau
    dk = np.arange(n - k0, dtype=float)
    D = max(float(decel_samples), 1.0)
    moved = np.where(dk < D, dk - dk * dk / (2.0 * D), D / 2.0)
    tau[k0:] = k0 + moved
    return tau


def faulted_cell(cell):
    """The cell with the scenario's master faults applied (the cell itself when it has none)."""
    sc = cell.scenario
    T = cell.period_s
    master = [f for f in sc.faults if f.kind in ("master_jump", "master_stop")]
    if not master:
        return cell
    changes = {}
    dist = cell.disturbance_w.copy()
    n = len(dist)
    R_w_wp = cell.master_plan[0, :3, :3] if sc.path.kind != "paper" else np.eye(3)
    for f in master:
        if f.kind == "master_jump":
            k0, _ = _window(f, T, n)
            dist[k0:] += R_w_wp @ (np.asarray(f.offset_mm) * 1e-3)
    changes["disturbance_w"] = dist
    stops = [f for f in master if f.kind == "master_stop"]
    if stops:
        f = min(stops, key=lambda s: s.start_s)
        k0 = int(math.ceil(f.start_s / T - 1e-9))
        if f.decel_s is not None:
            decel = f.decel_s
        elif sc.path.kind != "paper":
            decel = sc.path.speed_mm_s / sc.path.accel_mm_s2
        else:
            decel = 0.1
        N = len(cell.master_plan)
        tau = stop_time_law(N, k0, decel / T)
        mp = _retime(cell.master_plan, tau)
        mp[:, :3, :3] = _orthonormal(mp[:, :3, :3])
        Tp = _retime(cell.T_me_st_path, tau)
        Tp[:, :3, :3] = _orthonormal(Tp[:, :3, :3])
        changes.update(
            master_plan=mp,
            T_me_st_path=Tp,
            q_master_plan=_retime(cell.q_master_plan, tau),
            ref_task=_retime(cell.ref_task, tau),
            R_slave_tool=_orthonormal(_retime(cell.R_slave_tool, tau)),
            offset_plan=np.einsum("kij,kj->ki", mp[:, :3, :3], Tp[:, :3, 3]),
        )
        if cell.seam_s_m is not None:
            changes["seam_s_m"] = _retime(cell.seam_s_m, tau[: len(cell.seam_s_m)])
    return dataclasses.replace(cell, **changes)


@njit(cache=True, nogil=True)
def _lag_rate_kernel(consts, jtype, q0, q_ff, phi, gam, vmax, amax, T, T_p, n_p, p_plan, window, rate, out):  # pragma: no cover - compiled
    """out (n, 3) <- the trailing ``window``-sample maximum of |d/dt (p_nominal - p_plan)| per axis (m/s); ``rate`` (n, 3) scratch.

    The servos run ``n_p`` plant periods ``T_p`` (s) per sample ``T`` (s), as the loop runs them.
    """
    n = out.shape[0]
    q = q0.copy()
    qd = np.zeros(q.shape[0])
    lim = np.zeros(q.shape[0], dtype=np.bool_)
    T4 = np.zeros((4, 4))
    prev = np.zeros(3)
    for k in range(n):
        fk_into(consts, jtype, q, T4)
        for c in range(3):
            e = T4[c, 3] - p_plan[k, c]
            rate[k, c] = abs(e - prev[c]) / T if k > 0 else 0.0
            prev[c] = e
        servo_period(q, qd, q_ff[k], phi, gam, vmax, amax, T_p, n_p, lim)
    for k in range(n):
        for c in range(3):
            m = 0.0
            for i in range(max(0, k - window + 1), k + 1):
                m = max(m, rate[i, c])
            out[k, c] = m


def plan_transient_rate(cell) -> np.ndarray:
    """(n, 3) m/s, world axes: per sample, the fastest change over the last TRANSIENT_WINDOW_S of the master's lag behind its plan.

    The lag is that of the master's servos driven by their feedforward
    (:meth:`~dualarm.sim.cell.Cell.master_feedforward`) from the plan's first
    posture at rest, as the loop drives them, without the disturbance: what
    the plan itself makes the master do (the paper's path starts at speed
    from rest; a stop decelerates) and no estimator here models.  The gate's
    standard deviation adds it times the data's age
    (:func:`dualarm.coordination.supervisor.screen_frame`).
    """
    from dualarm.robot._kin_kernels import kin_table

    T = cell.period_s
    n = cell.samples + 1
    consts, jtype, _ = kin_table(cell.master, exact=True)
    servo = cell.servo()
    c = np.ascontiguousarray
    out = np.zeros((n, 3))
    _lag_rate_kernel(consts, jtype, c(cell.q_master_plan[0], dtype=float), c(cell.master_feedforward(), dtype=float), servo.phi,
                     servo.gamma, c(servo.max_velocity, dtype=float), c(servo.max_acceleration, dtype=float), T,
                     servo.plant_period_s, servo.substeps, c(cell.master_plan[:, :3, 3]), max(1, round(TRANSIENT_WINDOW_S / T)), np.zeros((n, 3)), out)
    return out


# ------------------------------------------------------------------ what happened
def _fault_detail(i: int, f) -> str:
    extra = {
        "latency_spike": lambda: f", {f.latency_ms:g} ms late",
        "outliers": lambda: f", {f.probability:.0%} of frames off by {f.magnitude_mm:g} mm",
        "master_jump": lambda: f", offset {list(f.offset_mm)} mm",
    }.get(f.kind, lambda: "")()
    return f"faults[{i}] {f.kind}{extra}"


def reason_text(r: int, why: tuple | None = None) -> str:
    """A transition's reason (supervisor.REASONS), and for a stop because of the command what failed its check (``why`` = (joint, value))."""
    text = REASONS[r]
    if why is None or r not in (R_IK, R_SINGULAR, R_JOINT_LIMIT, R_SPEED):
        return text
    j, v = why
    detail = {
        R_IK: lambda: f"residual {v:.1e}",
        R_SINGULAR: lambda: f"manipulability {v:.4g}",
        R_JOINT_LIMIT: lambda: f"joint {j + 1} at {math.degrees(v):.2f} deg",
        R_SPEED: lambda: f"joint {j + 1} {v * 1e3:.0f} ms away at its speed limit",
    }[r]()
    return f"{text}: {detail}"


def supervisor_events(sc, t_s: np.ndarray, state: np.ndarray, reason: np.ndarray, frame_flag: np.ndarray, why: tuple | None = None) -> list[dict]:
    """events.json's list, in time order: {"t_s", "kind", "detail"} for every fault start and end, every supervisor transition
    (with its reason, see :func:`reason_text`) and, per second with any, the frames the supervisor rejected."""
    ev: list[tuple[float, int, dict]] = []
    n = len(t_s)
    end_t = float(t_s[-1]) if n else 0.0
    for i, f in enumerate(sc.faults):
        ev.append((f.start_s, 0, {"t_s": float(f.start_s), "kind": "fault_start", "detail": _fault_detail(i, f)}))
        if f.kind == "master_stop":
            continue
        te = f.start_s if f.kind == "master_jump" else f.end_s
        if te <= end_t + 1e-9:
            ev.append((te, 1, {"t_s": float(te), "kind": "fault_end", "detail": _fault_detail(i, f)}))
    if n:
        for k in np.flatnonzero(np.diff(state.astype(np.int64))) + 1:
            r = int(reason[k])
            detail = f"{STATE_NAMES[int(state[k - 1])]} -> {STATE_NAMES[int(state[k])]}" + (f": {reason_text(r, why)}" if r else "")
            ev.append((float(t_s[k]), 2, {"t_s": float(t_s[k]), "kind": "supervisor", "detail": detail}))
        sec = np.floor(t_s + 1e-9).astype(np.int64)
        for s in np.unique(sec):
            sel = sec == s
            g, z = int(np.sum(frame_flag[sel] == F_GATED)), int(np.sum(frame_flag[sel] == F_FROZEN))
            if g or z:
                ev.append((float(s), 3, {"t_s": float(s), "kind": "rejected_frames",
                                         "detail": f"{g} rejected by the gate, {z} frozen, in [{s}, {s + 1}) s"}))
    ev.sort(key=lambda e: (e[0], e[1]))
    return [e[2] for e in ev]


def fault_metrics(sc, run, period_s: float) -> dict:
    """metrics.json's ``supervisor`` block of one :class:`~dualarm.sim.result.ControllerRun`.

    The error is the torch-to-seam error |reference - actual| (m).  Time in each state (s),
    protective stops and the first one's time, and per fault: the worst
    error during its window (to the run's end for a stop), and the
    recovery: the time from the window's end until the error is back
    within RECOVERY_BAND_M of its maximum over PRE_FAULT_S before the fault
    and stays there for RECOVERY_HOLD_S (None if never).
    """
    t_s = run.t_s
    err3 = run.error
    error_m = np.linalg.norm(err3, axis=1)
    n = len(t_s)
    T = period_s
    st = run.supervisor_state.astype(np.int64)
    entries = np.flatnonzero((st[1:] == 2) & (st[:-1] != 2)) + 1 if n > 1 else np.array([], dtype=int)
    if n and st[0] == 2:
        entries = np.concatenate([[0], entries])
    ks = np.flatnonzero(np.diff(st)) + 1 if n > 1 else np.array([], dtype=int)
    reason = run.supervisor_reason
    out = {
        "transitions": [
            {"t_s": float(t_s[k]), "from": STATE_NAMES[int(st[k - 1])], "to": STATE_NAMES[int(st[k])],
             "reason": reason_text(int(reason[k]), run.supervisor_why)}
            for k in ks
        ],
        "time_in_state_s": {name: float(np.sum(st == c) * T) for c, name in enumerate(STATE_NAMES)},
        "protective_stops": int(len(entries)),
        "first_protective_stop_s": float(t_s[entries[0]]) if len(entries) else None,
        "final_state": STATE_NAMES[int(st[-1])] if n else None,
        "faults": [],
    }
    hold = int(round(RECOVERY_HOLD_S / T))
    for i, f in enumerate(sc.faults):
        k0 = min(int(math.ceil(f.start_s / T - 1e-9)), n - 1)
        k1 = n if f.kind == "master_stop" else min(max(int(math.ceil(f.end_s / T - 1e-9)), k0 + 1), n)
        if f.kind == "master_jump":
            k1 = n  # a slip lasts: its "window" is until the error is back
        pre = error_m[max(0, k0 - int(round(PRE_FAULT_S / T))):k0]
        level = float(np.max(pre)) if pre.size else 0.0
        rec = None
        kr = k0 if f.kind == "master_jump" else k1
        ok = error_m <= level + RECOVERY_BAND_M
        if kr < n:
            # first sample from which ok holds for `hold` samples (or to the run's end)
            bad = np.flatnonzero(~ok[kr:])
            j = 0
            while j <= n - kr - 1:
                nxt = bad[bad >= j]
                if nxt.size == 0 or nxt[0] >= j + hold:
                    rec = j * T
                    break
                j = int(nxt[0]) + 1
        worst_to = n if f.kind in ("master_jump", "master_stop") else k1
        if f.kind == "master_jump" and rec is not None:
            worst_to = min(n, k0 + int(round(rec / T)) + 1)
        w = error_m[k0:worst_to]
        extra = {}
        if f.kind == "master_jump" and 0 < k0 < n - 1:
            # overshoot: how far the torch went past the step, along it, as a fraction of the step
            jump = err3[k0] - err3[k0 - 1]
            size = float(np.linalg.norm(jump))
            if size > 0:
                along = (err3[k0:worst_to] - err3[k0 - 1]) @ (jump / size)
                extra["overshoot_fraction"] = float(max(0.0, -along.min()) / (np.linalg.norm(f.offset_mm) * 1e-3))
        out["faults"].append({
            "index": i,
            "kind": f.kind,
            "start_s": float(f.start_s),
            "end_s": None if f.kind == "master_stop" else float(f.end_s),
            "worst_error_mm": float(np.max(w)) * 1e3 if w.size else None,
            "pre_fault_error_mm": level * 1e3,
            "recovery_s": rec,
            **extra,
        })
    return out


def stop_warnings(controllers: dict) -> list[str]:
    """The loud line of a run that ended in a protective stop (a warning: ``--strict`` exits 4)."""
    out = []
    for name, m in controllers.items():
        s = m.get("supervisor")
        if s and s.get("final_state") == "protective_stop":
            out.append(f"{name}: the run ended in a PROTECTIVE STOP (the first at t = {s['first_protective_stop_s']:.3f} s): "
                       "the slave is at rest, the weld is not finished")
    return out


__all__ = [
    "check_faults", "fault_metrics", "faulted_cell", "laser_fault_arrays", "plan_transient_rate", "reason_text", "stop_time_law", "stop_warnings",
    "supervisor_events",
]

# the kernel above calls the servo's and the kinematics' kernels: a change there must recompile it
drop_stale(
    _lag_rate_kernel,
    __file__,
    ["robot/servo.py", "robot/_kin_fk.py", "robot/_kin_ik.py", "robot/_kin_kernels.py", "coordination/estimator.py",
     "coordination/frames.py", "coordination/kalman_orientation.py", "coordination/sensor.py", "coordination/supervisor.py"],
)
