"""The coordinated loop in real time, on two robots behind :class:`~dualarm.realtime.interface.RobotInterface`.

:class:`RealTimeRunner` is a runner for :func:`dualarm.sim.closed_loop.run_loop`
(the arguments and statuses of :func:`dualarm.sim.loop.run_stepwise`): the same
body, with the robots in it.  Each period T:

1. both arms' joints are read (``read_state``) into the loop's state;
2. :func:`~dualarm.sim.loop.observe`: the slave's output, the laser
   simulated from the two arms' joints at its own rate and latency, the
   estimator, the supervisor, the reference over the horizon;
3. the controller's step;
4. :func:`~dualarm.sim.loop.actuate`: the commanded pose, the slave's IK;
   then the joint targets go out: the slave's IK solution, the master's
   planned joints (``command``);
5. the loop sleeps to the start of the next period (``paced``), and, with
   ``sync`` and a slave that can say so (``wait_new_state``), on until its next state has
   arrived: the loop is clocked by the slave's own 500 Hz, reading each
   state as it comes and commanding before the robot's next period; periods
   are counted from the first, and after a stall longer than a period the
   count starts again at the next cycle (late cycles are not caught up in
   a burst of commands).

The loop's kernels are called once on copies before the first cycle (so
that no compiled code is loaded inside it), and Python's garbage collector
is paused while it runs.

A cycle that ends after its period's deadline is a *deadline miss*: counted,
survived.  A robot that is lost (:class:`~dualarm.realtime.interface.RobotLost`)
is a protective stop: the other robot is stopped (``close``), the run ends
with the rows recorded so far and a ``failure`` of kind ``robot_lost``.

The in-process robots (:class:`~dualarm.realtime.interface.InProcessRobot`),
unpaced, reproduce the stepwise run bit for bit.
"""

from __future__ import annotations

import copy
import gc
import time

import numpy as np

from dualarm.realtime.interface import RobotLost
from dualarm.sim import loop


class RealTimeRunner:
    """Drive ``master`` and ``slave`` at period ``period_s`` (s) for at most ``duration_s`` (s; None: the whole scenario).

    ``approach_speed_rad_s``: first move both arms to where the run starts
    (:func:`approach`, at most this joint speed), right before the first
    cycle; None: they are there.  After the run: :attr:`start_s`, :attr:`end_s` (each cycle's start and
    end, s from the first cycle's start), :attr:`failure` (None, or why
    the robots were stopped), :attr:`lost_at`, :attr:`stopped_at`
    (``time.monotonic()`` when a robot was found lost and when the stop was
    done) and :meth:`timing`.
    """

    def __init__(self, master, slave, period_s: float, duration_s: float | None = None, paced: bool = True, clock=time.monotonic,
                 approach_speed_rad_s: float | None = None, sync: bool = False, on_start=None):
        self.sync = sync
        self.on_start = on_start  # called once, right before the first cycle
        self.master, self.slave = master, slave
        self.approach_speed_rad_s = approach_speed_rad_s
        self.approach_s = 0.0
        self.period_s = float(period_s)
        self.duration_s = duration_s
        self.paced = paced
        self.clock = clock
        self.start_s = np.zeros(0)
        self.end_s = np.zeros(0)
        self.ideal_s = np.zeros(0)
        self.failure: dict | None = None
        self.lost_at: float | None = None
        self.stopped_at: float | None = None
        self.cycles = 0
        self.steal_fraction: float | None = None  # of the machine's CPU time taken by its host while the loop ran (a VM)

    def _read(self, st) -> None:
        q, qd, _ = self.master.read_state()
        st.q_m[:] = q
        st.qd_m[:] = qd
        q, qd, _ = self.slave.read_state()
        st.q_s[:] = q
        st.qd_s[:] = qd

    def __call__(self, pl, st, rc, controller, before_step=None, dmc_ws=None, snapshots=None, snap_every: int = 100, name: str = "controller",
                 plant=None) -> int:
        if plant is not None:  # the robots are the plant
            raise ValueError("the real-time runner drives robots: it takes no simulated plant")
        K = rc.reference.shape[0] - 1
        T = self.period_s
        K_run = K if self.duration_s is None else max(1, min(K, round(self.duration_s / T)))
        ny = st.u.shape[0]
        has_pred = dmc_ws is None and hasattr(controller, "prediction")
        start, end = np.full(K_run + 1, np.nan), np.full(K_run + 1, np.nan)
        ideal = np.full(K_run + 1, np.nan)
        self.start_s, self.end_s, self.ideal_s = start, end, ideal
        clock = self.clock
        _warm_up(pl, st, rc, dmc_ws, snap_every)
        if self.approach_speed_rad_s is not None:
            try:
                self.approach_s = approach((self.master, self.slave), (st.q_m.copy(), st.q_s.copy()), T, self.approach_speed_rad_s, clock=clock)
            except RobotLost as exc:
                return self._lost(exc, 0, st, name, approaching=True)
        if self.on_start is not None:
            self.on_start()
        gc_was = gc.isenabled()
        gc.disable()
        cpu0 = cpu_times()
        try:
            return self._cycles(pl, st, rc, controller, before_step, dmc_ws, snapshots, snap_every, name, K, K_run, has_pred, ny)
        finally:
            cpu1 = cpu_times()
            if cpu0 is not None and cpu1 is not None and cpu1[0] > cpu0[0]:
                self.steal_fraction = (cpu1[1] - cpu0[1]) / (cpu1[0] - cpu0[0])
            if gc_was:
                gc.enable()

    def _cycles(self, pl, st, rc, controller, before_step, dmc_ws, snapshots, snap_every, name, K, K_run, has_pred, ny) -> int:
        T, clock = self.period_s, self.clock
        start, end, ideal = self.start_s, self.end_s, self.ideal_s
        t0 = clock()
        slot = 0.0  # the ideal start of this cycle (s from t0)
        sync = getattr(self.slave, "wait_new_state", None) if self.paced and self.sync else None
        lead = 0.25 * T  # synchronised: wake this early and wait for the slave's next state
        for k in range(K_run + 1):
            if self.paced:
                now = clock() - t0
                if now > slot + T:  # a stall: the periods count again from here
                    slot = now
                elif now < slot - (lead if sync else 0.0):
                    time.sleep(slot - (lead if sync else 0.0) - now)
                if sync is not None and k > 0 and sync(2.0 * lead):
                    slot = min(max(clock() - t0, slot - lead), slot + lead)  # follow the robot's clock, by at most lead a period
            ideal[k] = slot
            slot += T
            start[k] = clock() - t0
            try:
                self._read(st)
            except RobotLost as exc:
                return self._lost(exc, k, st, name)
            if k == K_run:  # the last row: recorded, the last command repeated
                status = loop.observe(k, pl, st, rc)
                if k < K:
                    rc.command[k] = rc.command[k - 1]
                    rc.q_s_cmd[k] = rc.q_s_cmd[k - 1]
                    st.fail[0] = k + 1
                    status = loop.STOPPED if status == loop.OK else status
                end[k] = clock() - t0
                self.cycles = k + 1
                return status
            status = loop.observe(k, pl, st, rc)
            if status != loop.OK:
                return status
            if before_step is not None:
                before_step(st.q_s.copy())
            y, ref = st.y.copy(), st.ref.copy()
            c0 = time.perf_counter_ns()
            u = controller.step(y, ref)
            rc.step_time[k] = (time.perf_counter_ns() - c0) * 1e-9
            st.steps[0] += 1
            st.u[:] = loop.checked_command(u, ny, name)
            if dmc_ws is not None:
                loop.dmc_record(k, dmc_ws[0], dmc_ws[1], rc.predicted, dmc_ws[2], dmc_ws[3], snap_every)
            elif has_pred:
                rc.predicted[k + 1] = controller.next_prediction
                if k % snap_every == 0 and snapshots is not None:
                    snapshots[k] = np.array(controller.prediction, dtype=float)[:, :3].copy()
            status = loop.actuate(k, pl, st, rc)
            if status != loop.OK:
                return status
            try:
                self.slave.command(rc.q_s_cmd[k])
                self.master.command(pl.q_ff[k])
            except RobotLost as exc:
                return self._lost(exc, k + 1, st, name)
            end[k] = clock() - t0
            self.cycles = k + 1
        return loop.OK  # pragma: no cover - the loop returns at k == K_run

    def _lost(self, exc: RobotLost, rows: int, st, name: str, approaching: bool = False) -> int:
        """The protective stop: every robot still there is stopped (``stop``, else ``close``), the rows so far kept (none on the approach).

        :attr:`stopped_at` is when the stop commands are done; letting go of
        the robots (``close``, the lost one's connection) comes after it.
        """
        self.lost_at = time.monotonic()
        for robot in (self.slave, self.master):
            try:
                (getattr(robot, "stop", None) or robot.close)()
            except (RobotLost, RuntimeError, OSError):
                pass
        self.stopped_at = time.monotonic()
        self.cycles = rows
        T = self.period_s
        where = "during the approach to the start, before the first sample" if approaching else f"at sample {rows} (t={rows * T:.3f} s)"
        msg = f"{name}: protective stop {where}: {exc}"
        self.failure = {"controller": name, "error": msg, "sample": rows, "time_s": rows * T, "kind": "robot_lost",
                        "cause": str(exc), "stop_s": float(self.stopped_at - self.lost_at)}
        st.fail[0] = rows
        return loop.STOPPED

    def timing(self) -> dict:
        """Cycle times, start jitter and deadline misses of the cycles run (s; see the module docstring)."""
        n = self.cycles
        T = self.period_s
        start, end = self.start_s[:n], self.end_s[:n]
        ok = np.isfinite(end)
        ideal = self.ideal_s[:n] if self.paced else np.arange(n) * T
        jitter = start - ideal
        cycle = (end - start)[ok]
        misses = int(np.sum(end[ok] > ideal[ok] + T))
        pct = lambda a, p: float(np.percentile(a, p)) if a.size else None
        return {
            "period_s": T, "cycles": int(n), "paced": self.paced,
            "deadline_misses": misses, "deadline_miss_fraction": misses / max(int(ok.sum()), 1),
            "cycle_time_s": {"p50": pct(cycle, 50), "p99": pct(cycle, 99), "max": float(cycle.max()) if cycle.size else None},
            "start_jitter_s": {"p50": pct(jitter, 50), "p99": pct(jitter, 99), "max": float(jitter.max()) if jitter.size else None},
            "protective_stop_s": None if self.lost_at is None else float(self.stopped_at - self.lost_at),
            "approach_s": float(self.approach_s),
            "cpu_steal_fraction": self.steal_fraction,
        }


def cpu_times() -> tuple[int, int] | None:
    """(all, steal) CPU time of this machine so far (clock ticks, /proc/stat), or None where there is none.

    Steal is the time a virtual machine's host ran something else on its
    CPUs: nothing inside runs then, whatever its priority.
    """
    try:
        with open("/proc/stat", encoding="ascii") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return sum(v[:8]), (v[7] if len(v) > 7 else 0)


def _warm_up(pl, st, rc, dmc_ws, snap_every: int) -> None:
    """observe, actuate (and dmc_record) once on copies: their compiled code is loaded before the first cycle."""
    p, s, r = copy.deepcopy((pl, st, rc))
    if loop.observe(0, p, s, r) == loop.OK:
        loop.actuate(0, p, s, r)
    if dmc_ws is not None:
        loop.dmc_record(0, dmc_ws[0].copy(), dmc_ws[1], r.predicted, dmc_ws[2].copy(), dmc_ws[3].copy(), snap_every)
    loop.checked_command(s.u, s.u.shape[0], "warm-up")


def approach(robots, targets, period_s: float, speed_rad_s: float = 0.5, settle_s: float = 0.1, clock=time.monotonic) -> float:
    """Move each robot from where it is to its target joints (rad) together, a cosine profile at most ``speed_rad_s``; returns the time taken (s).

    Streams joint targets at ``period_s`` like the loop; ``settle_s`` holds
    the targets at the end.  Raises RobotLost like the robots.
    """
    starts = [robot.read_state()[0] for robot in robots]
    targets = [np.asarray(t, dtype=float) for t in targets]
    dist = max(float(np.max(np.abs(t - q))) for q, t in zip(starts, targets))
    move_s = 0.5 * np.pi * dist / speed_rad_s  # the cosine profile's peak speed is pi/2 of its mean
    n = int(np.ceil((move_s + settle_s) / period_s))
    t0 = clock()
    for k in range(n):
        s = min(1.0, k * period_s / move_s) if move_s > 0 else 1.0
        w = 0.5 - 0.5 * np.cos(np.pi * s)
        for robot, q, t in zip(robots, starts, targets):
            robot.command(q + w * (t - q))
        wait = t0 + (k + 1) * period_s - clock()
        if wait > 0:
            time.sleep(wait)
    return clock() - t0
