"""``dualarm emulate-robot``: an emulated Universal Robots controller on this machine (RTDE, dashboard, script sink)."""

from __future__ import annotations

import math
import signal
import threading

from dualarm.errors import ConfigError

PLANTS = ("kinematic", "mujoco")


def add_parser(sub) -> None:
    e = sub.add_parser(
        "emulate-robot",
        help="an emulated UR controller (RTDE on 30004, dashboard on 29999, script sink on 30003) whose joints are our plant",
        description=(
            "Serve an emulated Universal Robots e-Series controller at --host: RTDE on port 30004 (protocol 2: version, "
            "controller version, recipes, start/pause, data at 500 Hz), the dashboard commands ur_rtde uses on 29999, "
            "and a sink for the uploaded control script on 30003, whose register protocol (servoJ, stop, stop script) "
            "the emulator plays. The joints are the simulation's joint servos (--plant kinematic) or the physics plant (--plant mujoco), stepping in real time at 500 Hz "
            "(with --scenario at its [plant] period_s, a whole fraction of 2 ms, the target held over each 2 ms period, as `dualarm run` holds it). "
            "It has no authentication, like the real controller: it binds only --host, and refuses an address that is "
            "not loopback unless --allow-remote. ur_rtde has no port argument: run a second emulator on another "
            "loopback address (127.0.0.2). Stops on Ctrl-C or SIGTERM. Exit codes: 0 stopped; 2 bad input (nothing served)."
        ),
    )
    e.add_argument("--model", default=None, help="the arm's model (default UR5; any model name of the scenario schema; not with --scenario)")
    e.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    e.add_argument("--plant", choices=PLANTS, default=None,
                   help="the joints: kinematic servos (default; with --scenario its [plant] kind), or the physics plant (MuJoCo rigid-body dynamics under PD drives with gravity "
                   "compensation, [plant] of --scenario)")
    e.add_argument("--allow-remote", action="store_true", help="allow an address that is not loopback (no authentication!)")
    e.add_argument("--scenario", help="start where this scenario's arm starts, with its servo settings and model")
    e.add_argument("--arm", choices=("master", "slave"), default="slave", help="which arm of --scenario (default slave)")
    e.add_argument("--home-deg", help="start posture, six comma-separated angles (deg); default the model's home posture; not with --scenario")
    e.add_argument("--rt-priority", type=int, default=30, help="SCHED_FIFO priority of the stepping thread (0: none; default 30)")
    e.add_argument("--quiet", action="store_true", help="print nothing but errors")


def _start_posture(args):
    from dualarm.robot.models import HOME_POSTURES_DEG, MODEL_NAMES

    if args.model not in MODEL_NAMES:
        raise ConfigError(f"unknown model {args.model!r}; one of {', '.join(MODEL_NAMES)}", "--model")
    if args.home_deg is not None:
        try:
            q = [math.radians(float(v)) for v in args.home_deg.split(",")]
        except ValueError:
            raise ConfigError(f"must be six comma-separated numbers (deg), got {args.home_deg!r}", "--home-deg") from None
        if len(q) != 6 or not all(math.isfinite(v) for v in q):
            raise ConfigError(f"must be six finite comma-separated numbers (deg), got {args.home_deg!r}", "--home-deg")
        return q
    return [math.radians(v) for v in HOME_POSTURES_DEG[args.model]]


def build(args):
    """The emulator of the arguments (not started)."""
    from dualarm.realtime.emulator import (
        PERIOD_S,
        Emulator,
        check_host,
        tcp_pose_function,
    )

    host = check_host(args.host, args.allow_remote)  # before the heavy imports: a refusal is at once
    from dualarm.realtime.interface import KinematicJoints
    from dualarm.robot.arm import Arm
    from dualarm.robot.servo import JointServo

    if args.scenario is not None:
        for given, option in ((args.model, "--model"), (args.home_deg, "--home-deg")):
            if given is not None:
                raise ConfigError("the arm's model and start come from --scenario: give one or the other", option)
    else:
        args.model = args.model or "UR5"
        args.plant = args.plant or "kinematic"
    if args.scenario is not None:
        from dualarm import load_scenario
        from dualarm.sim.cell import build_cell

        sc = load_scenario(args.scenario)
        overrides = {"timing.period_s": PERIOD_S}
        if sc.sensor.rate_hz > 1.0 / PERIOD_S:  # the emulated arm has no laser: only the control rate matters
            overrides["sensor.rate_hz"] = 1.0 / PERIOD_S
        cell = build_cell(sc.with_overrides(overrides))
        arm = cell.master if args.arm == "master" else cell.slave
        q0 = cell.q_master_plan[0] if args.arm == "master" else cell.q_slave_home
        servo = cell.servo()  # at the scenario's [plant] period_s, the target held over each 2 ms period, as `run` holds it
        model = getattr(sc, args.arm).model
        args.plant = args.plant or sc.plant.kind
        if args.plant == "mujoco":
            from dualarm.sim.physics_stage import physics_arm

            joints = physics_arm(cell, args.arm, q0)
    else:
        q0 = _start_posture(args)
        from dualarm.task.schema_arms import ServoSpec

        s = ServoSpec()
        servo = JointServo(6, s.natural_frequency_hz, s.damping, PERIOD_S, s.max_velocity_rad_s, s.max_acceleration_rad_s2)
        arm = Arm(args.model)
        model = args.model
        if args.plant == "mujoco":
            from dualarm.plant.physics import PhysicsArm
            from dualarm.robot.dynamics import arm_dynamics

            joints = PhysicsArm(arm_dynamics(arm), PERIOD_S, q0, bandwidth_hz=s.natural_frequency_hz, damping=s.damping)
    if args.plant == "kinematic":
        joints = KinematicJoints(servo, q0)
    return Emulator(host, joints, model=str(model), tcp=tcp_pose_function(arm), rt_priority=args.rt_priority)


def run(args) -> int:
    emu = build(args)
    done = threading.Event()

    def _stop(signum, frame):
        done.set()

    old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        emu.start()
        if not args.quiet:
            print(f"emulated {emu.model} at {emu.host} (RTDE 30004, dashboard 29999, script 30003), 500 Hz; Ctrl-C stops", flush=True)
        while not done.wait(0.2):
            pass
    finally:
        emu.stop()
        for s, h in old.items():
            signal.signal(s, h)
    if emu.rt_note:
        print(f"dualarm: warning: {emu.rt_note}; the emulator runs under the normal scheduler", flush=True)
    if not args.quiet:
        print(f"stopped after {emu.ticks} periods ({emu.late_ticks} late), {emu.servo_commands} servoJ commands", flush=True)
    return 0
