"""``dualarm drive``: the coordinated loop in real time on two robots (UR over RTDE, or in-process)."""

from __future__ import annotations

import argparse
import ipaddress
import math
import os
from pathlib import Path

from dualarm.cli._common import EXIT_CODES, err, named, warn
from dualarm.errors import ConfigError, RobotConnectionLost

#: the control period of UR's RTDE (s): 500 Hz
RTDE_PERIOD_S = 0.002


def add_parser(sub) -> None:
    d = sub.add_parser(
        "drive",
        help="run a scenario's coordinated loop in real time on two robots (UR over RTDE, or in-process)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Drive the master along its plan and the slave under its controller, in real time at the interface's "
            "rate (RTDE: 500 Hz; the scenario's timing.period_s is set to 2 ms, so the DMC's model is identified at "
            "that rate). Each period: both arms' joints are read, the laser is simulated from them at its own rate "
            "and latency, then the estimator, the supervisor, the controller, the slave's IK, and servoJ joint "
            "targets to both arms. Both arms are first moved to where the scenario starts (--approach-speed).\n\n"
            "Robots: rtde://HOST (a UR controller, or `dualarm emulate-robot --host HOST`, through ur_rtde; ur_rtde "
            "takes no port, so two emulators on one machine use 127.0.0.1 and 127.0.0.2) or inprocess (the "
            "simulation's joint servos).\n\n"
            "Writes what `dualarm run` writes (metrics.json, scenario.json, timeseries.csv, figures, --report) and "
            "the timing: metrics.json \"realtime\" (cycle times, start jitter p50/p99/max, deadline misses), "
            "timing.csv (each cycle's start, end and ideal start, s) and fig12_timing.png. A missed deadline is counted and "
            "survived. A lost connection (closed, refused, or no new data for --stale-ms) is a protective stop: "
            "the other arm is stopped, the results up to then are written, exit 5.\n\n"
            "SAFETY on real robots: start with the speed slider reduced, keep the enabling device / emergency stop "
            "in hand, and clear the cell.\n\n" + EXIT_CODES
        ),
    )
    d.add_argument("scenario", help="preset name or path to a scenario .toml file")
    d.add_argument("--master", required=True, help="the master robot: rtde://HOST or inprocess")
    d.add_argument("--slave", required=True, help="the slave robot: rtde://HOST or inprocess")
    d.add_argument("--duration", type=float, default=None, metavar="S", help="run at most S seconds (default: the scenario's length)")
    d.add_argument("--out", required=True, type=Path, help="output directory (the rule of `dualarm run`)")
    d.add_argument("--controller", default=None, help="the controller (default: the scenario's first)")
    d.add_argument("--approach-speed", type=float, default=0.5, metavar="RAD_S",
                   help="largest joint speed of the move to the start (rad/s, default 0.5)")
    d.add_argument("--stale-ms", type=float, default=50.0, help="a robot whose data stops this long is lost (ms, default 50)")
    d.add_argument("--rt-priority", type=int, default=20,
                   help="SCHED_FIFO priority of the loop (1-99; 0: none); if it cannot be had, a warning and the normal scheduler")
    d.add_argument("--sync", action="store_true",
                   help="clock the loop by the slave's state stream (wait for each new state) instead of this machine's clock")
    d.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    d.add_argument("--report", action="store_true", help="also write report.html")
    d.add_argument("--quiet", action="store_true", help="print only the output directory (and warnings)")


def realtime_priority(priority: int) -> str | None:
    """Put the calling thread (and the threads it starts) under SCHED_FIFO at ``priority``; None, or why not."""
    if priority <= 0:
        return "not asked (--rt-priority 0)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(priority, 99)))
    except (OSError, AttributeError) as exc:
        return f"SCHED_FIFO not granted ({exc}); timing is the normal scheduler's"
    return None


def check_robot_address(url: str, which: str) -> str:
    """The host of a robot address (``inprocess`` as it is); one that cannot be one (``--master`` / ``--slave``) refused."""
    from dualarm.realtime.ur import parse_address

    if url == "inprocess":
        return url
    if not url.startswith("rtde://"):
        raise ConfigError(f"{url!r}: give rtde://HOST or inprocess", f"--{which}")
    host = parse_address(url, f"--{which}")
    if all(c.isdigit() or c == "." for c in host):
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise ConfigError(f"{url!r}: {host} is not an IPv4 address", f"--{which}") from None
    return host


def _laser_between_samples(sc) -> bool:
    """True when the scenario's laser acquires between two controller samples (on the plant's finer grid)."""
    from dualarm.coordination.sensor import frames_every
    from dualarm.sim._laser_between import laser_grid

    every = frames_every(sc.sensor.rate_hz, sc.timing.period_s)
    return laser_grid(sc.sensor.rate_hz, sc.timing.period_s, sc.plant_periods, every)[1]


def _robot(host: str, which: str, servo, q0, stale_s: float):
    """The robot at ``host`` (from :func:`check_robot_address`), or the in-process plant for ``inprocess``."""
    from dualarm.realtime.interface import InProcessRobot
    from dualarm.realtime.ur import URRobot

    if host == "inprocess":
        return InProcessRobot(servo, q0)
    return URRobot(host, RTDE_PERIOD_S, stale_s=stale_s, name=which)


def run(args) -> int:
    from dualarm import load_scenario, simulate
    from dualarm.cli.run import write_outputs
    from dualarm.outdir import ResultDir
    from dualarm.realtime.drive import RealTimeRunner
    from dualarm.realtime.interface import RobotLost
    from dualarm.sim.cell import build_cell

    out = ResultDir(args.out, command=args.command_line)
    out.check()
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"must be > 0 s, got {args.duration}", "--duration")
    if not args.approach_speed > 0:
        raise ConfigError(f"must be > 0 rad/s, got {args.approach_speed}", "--approach-speed")
    if not (math.isfinite(args.stale_ms) and args.stale_ms >= 2e3 * RTDE_PERIOD_S):
        raise ConfigError(f"must be a finite number >= {2e3 * RTDE_PERIOD_S:g} ms (two periods), got {args.stale_ms}", "--stale-ms")
    if not 0 <= args.rt_priority <= 99:
        raise ConfigError(f"must be 0 (none) to 99, got {args.rt_priority}", "--rt-priority")
    hosts = {which: check_robot_address(getattr(args, which), which) for which in ("master", "slave")}
    sc = load_scenario(args.scenario)
    try:
        if sc.sensor.rate_hz > 1.0 / RTDE_PERIOD_S:
            raise ConfigError(f"drive runs at {1.0 / RTDE_PERIOD_S:.0f} Hz: the laser's rate ({sc.sensor.rate_hz:g} Hz) must not exceed it; "
                              "set a lower sensor.rate_hz", "sensor.rate_hz")
        if sc.timing.period_s != RTDE_PERIOD_S:
            sc = sc.with_overrides({"timing.period_s": RTDE_PERIOD_S})
        if _laser_between_samples(sc):
            raise ConfigError(f"drive simulates the laser from the joints it reads every {RTDE_PERIOD_S * 1e3:g} ms: with plant.period_s "
                              f"{sc.plant_period_s * 1e3:g} ms the laser's {sc.sensor.rate_hz:g} Hz falls between them; give a rate whose "
                              f"period is a whole number of {RTDE_PERIOD_S * 1e3:g} ms (e.g. 50 or 100 Hz)", "sensor.rate_hz")
        controller = args.controller or sc.run.controllers[0]
        cell = build_cell(sc)
    except ConfigError as exc:
        raise named(exc, args.scenario) from None
    rt_note = realtime_priority(args.rt_priority)
    if rt_note and args.rt_priority > 0:
        warn(rt_note)
    robots = []
    try:
        for which, q0 in (("master", cell.q_master_plan[0]), ("slave", cell.q_slave_home)):
            robots.append(_robot(hosts[which], which, cell.servo(), q0, args.stale_ms * 1e-3))
    except BaseException as exc:  # let go of the robots already connected, whatever stopped the others
        for r in robots:
            r.close()
        if isinstance(exc, RobotLost):
            return err(str(exc), RobotConnectionLost.exit_code)
        raise
    master, slave = robots
    runner = RealTimeRunner(master, slave, RTDE_PERIOD_S, duration_s=args.duration, approach_speed_rad_s=args.approach_speed,
                            sync=args.sync, on_start=None if args.quiet else lambda: print(
                                f"driving {args.master} (master) and {args.slave} (slave) at 500 Hz", flush=True))
    failure = None
    try:
        result = simulate(sc, controllers=[controller], runner=runner)
    except ConfigError as exc:
        raise named(exc, args.scenario) from None
    except RobotConnectionLost as exc:  # the protective stop: the results up to it
        result = getattr(exc, "result", None)
        if result is None:
            raise
        failure = exc
    finally:
        for r in (slave, master):
            r.close()
    timing = runner.timing()
    timing["realtime_priority"] = None if rt_note else int(args.rt_priority)
    result.metrics["realtime"] = timing
    if runner.lost_at is not None:
        result.metrics["realtime"]["lost_at_monotonic_s"] = runner.lost_at
        result.metrics["realtime"]["stopped_at_monotonic_s"] = runner.stopped_at
    n = runner.cycles

    def extra(tmp, problems):
        lines = ["cycle,start_s,end_s,ideal_start_s"] + [f"{k},{runner.start_s[k]:.9f},{runner.end_s[k]:.9f},{runner.ideal_s[k]:.9f}"
                                                          for k in range(n)]
        (tmp / "timing.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
        if not args.no_figures and n > 0:
            from dualarm.report.figures_timing import write_timing

            try:
                write_timing(runner.start_s[:n], runner.end_s[:n], runner.ideal_s[:n], RTDE_PERIOD_S, timing, tmp)
            except Exception as exc:  # noqa: BLE001 - reported, the data files are written
                problems.append(f"fig12_timing.png not written ({type(exc).__name__}: {exc})")

    problems = write_outputs(result, out, figures=not args.no_figures, report=args.report, extra=extra)
    if not args.quiet:
        m = result.metrics["controllers"].get(controller, {})
        rel = m.get("relative_position_error_mm") or {}
        ct, jt = timing["cycle_time_s"], timing["start_jitter_s"]
        print(f"drove {n} cycles at {1 / RTDE_PERIOD_S:.0f} Hz ({args.master} master, {args.slave} slave; approach {timing['approach_s']:.2f} s)")
        if ct["p50"] is not None:
            print(f"cycle time p50 {ct['p50'] * 1e3:.3f} ms, p99 {ct['p99'] * 1e3:.3f} ms, max {ct['max'] * 1e3:.3f} ms; "
                  f"start jitter p99 {jt['p99'] * 1e3:.3f} ms, max {jt['max'] * 1e3:.3f} ms; "
                  f"{timing['deadline_misses']} deadline misses ({100 * timing['deadline_miss_fraction']:.2f} %)"
                  + ("" if timing["cpu_steal_fraction"] is None else f"; CPU steal {100 * timing['cpu_steal_fraction']:.0f} %"))
        if rel.get("rms") is not None:
            print(f"torch-to-seam error RMS {rel['rms']:.4f} mm, max {rel['max']:.4f} mm")
    for w in list(result.metrics.get("warnings", [])) + problems:
        warn(w)
    print(f"results written to {args.out}")
    if failure is not None:
        return err(f"{args.scenario}: {failure} (results up to the protective stop written to {args.out})", failure.exit_code)
    return 0

