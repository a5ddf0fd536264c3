"""The scenario schema as Markdown (docs/scenario.md), generated from the pydantic models.

Regenerate with ``python -m dualarm.task.schema_doc > docs/scenario.md``; a
test fails when the file and the schema disagree, or when a key has no
description here.
"""

from __future__ import annotations

import json
import re
import sys

from pydantic import BaseModel

from dualarm.task import scenario as S

#: what every key means, with its unit
DESCRIPTIONS: dict[str, str] = {
    "name": "scenario name, used in reports (a file without one is called by its file name, not by the preset it extends)",
    "description": "one line shown by `dualarm presets`",
    "seed": "seed of every random generator (sensor noise and dropouts, drift)",
    "extends": "start from this preset (or file, relative to this one); own keys override",
    "include": "TOML fragments merged over the base, under this file's keys (e.g. `dualarm calibrate --out cal.toml`)",
    "timing.period_s": "control period (s)",
    "timing.samples": "paper path: number of samples (default 2000); seam: total samples, at least the seam's motion",
    "timing.dwell_s": "seam: time at rest after the motion (s)",
    # paper path
    "path(paper).kind": '`"paper"`: the paper\'s reference X = A sin(2 pi k / period), Y, Z constant',
    "path(paper).unit_m": "one paper unit (m); the paper gives none",
    "path(paper).x_amplitude": "amplitude of X (paper units)",
    "path(paper).x_period_samples": "period of X (samples)",
    "path(paper).y": "Y (paper units)",
    "path(paper).z": "Z (paper units)",
    "path(paper).start": "slave start in the task frame (paper units)",
    "path(paper).torch_rpy_amplitude_deg": "torch roll, pitch, yaw swing along the path (deg, torch frame)",
    "path(paper).torch_period_samples": "period of that swing (samples)",
    # seams
    "path(seam).kind": '`"line"`, `"arc"`, `"circle"`, `"spline"` or `"csv"`; geometry in the workpiece frame (master end at home, z = surface normal)',
    "path(seam).start_mm": "line: start point (mm)",
    "path(seam).end_mm": "line: end point (mm)",
    "path(seam).center_mm": "arc, circle: centre (mm)",
    "path(seam).radius_mm": "arc, circle: radius (mm)",
    "path(seam).start_angle_deg": "arc, circle: start angle about the normal (deg)",
    "path(seam).sweep_deg": "arc: swept angle (deg; negative = clockwise)",
    "path(seam).points_mm": "spline: points the smooth seam passes through (mm)",
    "path(seam).file": "csv: file with columns x, y, z (m) and optional roll, pitch, yaw (deg); relative to the scenario file",
    "path(seam).frame": "csv: pose of the file's frame in the workpiece frame",
    "path(seam).smooth": "csv: a spline through the points instead of straight segments",
    "path(seam).normal": "surface normal (unit vector, workpiece frame)",
    "path(seam).speed_mm_s": "weld travel speed (mm/s)",
    "path(seam).accel_mm_s2": "acceleration of the smooth start and stop ramps (mm/s^2)",
    "path(seam).stand_off_mm": "torch distance from the seam point (mm)",
    "path(seam).work_angle_deg": "torch tilt about the seam tangent (deg)",
    "path(seam).travel_angle_deg": "torch tilt along the seam (deg; positive = drag)",
    # arms
    "ARM.model": "toolbox DH model: Puma560, UR3, UR5, UR10, IRB140, KR5, Stanford; or `custom` with `dh`",
    "ARM.dh": "custom DH table: 6 rows of `{d_m, a_m, alpha_deg, offset_deg, qlim_deg}`",
    "ARM.tool": "tool frame in the flange frame `{xyz_m, rpy_deg}`",
    "ARM.home_q_deg": "home posture (deg; a prismatic joint in mm); IK seed and start; default the model's documented welding posture (README, \"Arms and frames\"), for `custom` the best-conditioned posture in the middle of its joint ranges",
    "servo.natural_frequency_hz": "joint position loops: natural frequency (Hz)",
    "servo.damping": "joint position loops: damping ratio",
    "servo.max_velocity_rad_s": "joint speed limit (rad/s)",
    "servo.max_acceleration_rad_s2": "joint acceleration limit (rad/s^2)",
    "frames.placement": '`"auto"` (the default without `master_base_to_slave_base`): the slave base is placed facing the master, both tools at the path\'s start, best manipulability along the path; `"manual"` (the default with it): as given. In a file, `"auto"` drops an inherited transform',
    "frames.world_to_master_base": "world <- master base (eq. 1) `{xyz_m, rpy_deg}`",
    "frames.master_base_to_slave_base": "master base <- slave base (eq. 2; `dualarm calibrate` writes it); giving it means `placement = \"manual\"`",
    "frames.master_end_to_slave_tool": "paper path: the held relative pose master end <- torch (default: 50 mm in front of the master's end, pointing back at it)",
    "sensor.rate_hz": "laser update rate (Hz), at most the control rate; with `plant.period_s` its instants are on the plant's grid (a frame between two samples is the next sample's)",
    "sensor.latency_ms": "laser latency (ms)",
    "sensor.noise_std_mm": "position noise, standard deviation per axis (mm)",
    "sensor.dropout_probability": "chance that a measurement is lost",
    "sensor.max_range_mm": "targets farther away are not seen (mm)",
    "sensor.mount": "sensor frame in the torch frame `{xyz_m, rpy_deg}`",
    "sensor.orientation_noise_std_deg": "relative orientation noise per axis (deg)",
    "sensor.compensate_latency": "combine a late measurement with the slave's joints of its instant (else: of now)",
    "sensor.deviation_filter_hz": "track the master's deviation with a polynomial filter of this bandwidth (Hz); 0 = hold it",
    "sensor.deviation_filter_order": "1: deviation and rate; 2: and acceleration",
    "sensor.estimator": "the master-deviation estimator: hold (the last measurement), polynomial (deviation_filter_hz), kalman (the default: a bank of Kalman filters, drift plus a vibration of unknown frequency)",
    "sensor.kalman_drift_psd_mm2_s3": "kalman: power spectral density of the drift's acceleration (mm^2/s^3)",
    "sensor.kalman_vibration_psd_mm2_s": "kalman: power spectral density of the vibration amplitude's random walk (mm^2/s)",
    "sensor.kalman_band_hz": "kalman: [lowest, highest] model frequency of the bank (Hz), log-spaced, below half the laser rate",
    "sensor.kalman_models": "kalman: number of model frequencies in the bank",
    "sensor.kalman_shrink": "kalman: shrink the forecast toward the plan where it is too uncertain to help",
    "sensor.kalman_orientation": "kalman: the same bank on the orientation deviation (rotation vector; noise orientation_noise_std_deg, process noise the PSDs in deg^2 for mm^2); false: it is held",
    "dmc.P": "prediction horizon (samples)",
    "dmc.M": "control horizon (samples), <= P",
    "dmc.Q": "error weight: one number, 3 (x, y, z) or 6 (with rx, ry, rz) values",
    "dmc.R": "move weight: the same forms as Q, > 0",
    "dmc.h": "feedback correction h (eq. 10), h_1 = 1",
    "dmc.alpha": "reference softening in [0, 1): a large error closes with time constant -period / ln(alpha)",
    "dmc.model_length": "step-response length N (samples), >= P",
    "dmc.identification_step_mm": "step size of the identification (mm)",
    "dmc.identification_step_deg": "rotation step of the identification, pose outputs (deg)",
    "dmc.outputs": '`"position"` (3) or `"pose"` (6: with orientation)',
    "dmc.max_speed_m_s": "DMC only: command speed limit (m/s per position axis): each move clipped to it times the period, the clipped move applied and predicted; unset: none",
    "dmc.qdmc_move_blocks": "QDMC only: the control horizon's M moves in blocks of equal moves (lengths that sum to M); every limit still holds on every move",
    "pid.tune": "tune the gains (IAE on a step-plus-ramp against the identified model) or use kp, ki, kd",
    "pid.max_speed_m_s": "command rate limit (m/s per axis), with anti-windup",
    "pid.kp": "proportional gain (with tune = false)",
    "pid.ki": "integral gain (1/s)",
    "pid.kd": "derivative gain (s)",
    "limits.slave_speed_m_s": "torch speed limit per axis (m/s); QDMC enforces it",
    "limits.slave_angular_speed_deg_s": "torch angular speed limit per axis (deg/s), pose outputs",
    "limits.workspace_min_mm": "command box, lower corner in the task frame (mm)",
    "limits.workspace_max_mm": "command box, upper corner (mm)",
    "limits.output_min_mm": "soft lower limit on the torch position (mm)",
    "limits.output_max_mm": "soft upper limit (mm)",
    "limits.slack_weight": "cost of violating the soft limits (per m^2)",
    "limits.joint_velocity": "enforce the joint speed limit through the Jacobian (QDMC)",
    "limits.joint_velocity_margin": "fraction of the joint speed limit to allow",
    "disturbance.vibration_amplitude_mm": "master-end vibration amplitude (mm)",
    "disturbance.vibration_frequency_hz": "its frequency (Hz)",
    "disturbance.vibration_direction": "its direction (workpiece frame)",
    "disturbance.vibrations": "more vibration components, a list of tables (added to the one above)",
    "disturbance.vibrations.frequency_hz": "the component's frequency (Hz)",
    "disturbance.vibrations.amplitude_mm": "its amplitude (mm)",
    "disturbance.vibrations.direction": "its direction (workpiece frame)",
    "disturbance.vibrations.phase_deg": "its phase at t = 0 (deg)",
    "disturbance.angular_vibrations": "angular vibrations of the master end's orientation, a list of tables (their rotation vectors add up)",
    "disturbance.angular_vibrations.frequency_hz": "the component's frequency (Hz)",
    "disturbance.angular_vibrations.amplitude_deg": "its amplitude, the angle of rotation (deg)",
    "disturbance.angular_vibrations.axis": "its axis of rotation, through the master's end",
    "disturbance.angular_vibrations.frame": "the axis' frame: world or task",
    "disturbance.angular_vibrations.phase_deg": "its phase at t = 0 (deg)",
    "disturbance.drift_std_mm": "slow random drift of the master end: standard deviation (mm)",
    "disturbance.drift_time_constant_s": "its time constant (s)",
    "run.controllers": "controllers to run: dmc, qdmc, pid, each optionally `:position` or `:pose`",
    "outputs.figures": "write the PNG figures (`--no-figures` turns them off too)",
    "outputs.timeseries": "write timeseries.csv",
    "run.transient_s": "metrics after the transient start here (s); default 0.3 s (paper), the start ramp (seam)",
    # faults and the safety supervisor (README "Faults and the safety supervisor")
    "faults.kind": '`"blackout"`, `"latency_spike"`, `"nan"`, `"outliers"`, `"freeze"` (laser), `"master_jump"`, `"master_stop"` (master)',
    "faults.start_s": "when the fault starts (s from the run's start; inside the run)",
    "faults.duration_s": "laser faults: how long (s, > 0; the window must end inside the run)",
    "faults.latency_ms": "latency_spike: the frames acquired in the window arrive this late (ms)",
    "faults.probability": "outliers: chance that a frame in the window is off (0..1), seeded",
    "faults.magnitude_mm": "outliers: how far off, in a random direction (mm)",
    "ARM.dynamics": "the arm's rigid-body data for the physics plant (the table below)",
    "ARM.dynamics.mass_kg": "link masses (kg), 6 values",
    "ARM.dynamics.com_m": "centres of mass (m), 6 rows [x, y, z] in each link's DH frame",
    "ARM.dynamics.inertia_kg_m2": "principal moments of inertia about each centre of mass (kg m^2), 6 rows [Ixx, Iyy, Izz] along the link frame's axes",
    "ARM.dynamics.armature_kg_m2": "motor inertia reflected through the gear, Jm G^2 (kg m^2; kg for a prismatic joint)",
    "ARM.dynamics.damping_N_m_s_rad": "viscous friction at the joint, B G^2 (N m s/rad)",
    "ARM.dynamics.coulomb_N_m": "Coulomb friction at the joint (N m; N for a prismatic joint)",
    "ARM.dynamics.torque_limit_N_m": "joint torque limits, symmetric (N m; N for a prismatic joint)",
    "plant.kind": '`"kinematic"`: ideal joint servos (`[servo]`); `"mujoco"`: both arms as rigid-body dynamics (MuJoCo) under torque-limited PD drives with gravity compensation (the master with inverse-dynamics feedforward of its plan); both loop engines',
    "plant.period_s": "the plant's period (s): both arms' servos (or physics) advance at it, the controller's command held between its samples (zero-order hold); must divide `timing.period_s`; default `timing.period_s`",
    "plant.substeps": "mujoco: physics steps per plant period (`plant.period_s`, by default the control period)",
    "plant.integrator": '`"implicitfast"`, `"Euler"`, `"implicit"` or `"RK4"` (MuJoCo\'s)',
    "plant.drive": '`"pd"`: PD + gravity compensation; `"computed_torque"`: M(q) times the servo law plus c + g, every physics step (each joint exactly the kinematic servo: a check)',
    "plant.bandwidth_hz": "drive bandwidth (Hz): gains kp = J wn^2, kv = 2 zeta wn J from each joint's reflected inertia J at home; default `servo.natural_frequency_hz`",
    "plant.damping": "drive damping ratio zeta; default `servo.damping`",
    "plant.friction": "false: no viscous or Coulomb friction",
    "faults.offset_mm": "master_jump: the workpiece's slip in the gripper (mm, workpiece frame), from start_s on",
    "faults.decel_s": "master_stop: time to rest along the path (s); default the seam's ramp (speed / accel), 0.1 s on the paper path",
    "supervisor.enabled": "run the safety supervisor; default: when there are faults",
    "supervisor.max_data_age_ms": "data older than this: protective stop (ms)",
    "supervisor.stale_after_ms": "data older than the laser's latency and period plus this: hold (ms)",
    "supervisor.resume_after_ms": "good data this long: back to tracking (ms)",
    "supervisor.resume": "false: a protective stop is final",
    "supervisor.hold_decay_ms": "in hold the deviation's forecast decays toward the plan plus its slow mean with this time constant (ms)",
    "supervisor.gate_sigma": "reject a frame whose innovation exceeds this many standard deviations (of the Kalman bank's prediction with estimator = kalman, else of the fallback below; with the plan's transient added)",
    "supervisor.gate_floor_mm": "the gate's fallback standard deviation (estimator hold or polynomial): floor (mm), with the laser's noise",
    "supervisor.gate_growth_mm_s": "the gate's fallback standard deviation (estimator hold or polynomial): growth with the data's age (mm/s)",
    "supervisor.reacquire_frames": "this many rejected frames in a row that agree: a real step (a slip), taken",
    "supervisor.freeze_frames": "this many bit-identical frames in a row: a frozen laser (stale data)",
    "supervisor.min_manipulability": "protective stop when the slave's Yoshikawa manipulability at its next joint target, or that target carried singularity_lookahead_ms ahead at the joints' speed, is below this (a singularity ahead; 0: no check)",
    "supervisor.singularity_lookahead_ms": "how far ahead the singularity check looks, at the joints' present speed (ms)",
    "supervisor.joint_limit_margin_deg": "protective stop when the slave's next joint target, or where its joints would come to rest if braked now, is within this of a joint limit (deg)",
    "supervisor.max_command_lead_ms": "protective stop when the slave's next joint target is farther from a joint than it moves in this time at its speed limit (ms)",
}

_SECTIONS = [
    ("(top level)", None),
    ("timing", S.TimingSpec),
    ("path (paper)", S.PaperPath),
    ("path (seam)", S.SeamPath),
    ("master / slave", S.ArmSpec),
    ("master / slave dynamics", S.DynamicsSpec),
    ("servo", S.ServoSpec),
    ("plant", S.PlantSpec),
    ("frames", S.FramesSpec),
    ("sensor", S.SensorSpec),
    ("dmc", S.DMCSpec),
    ("pid", S.PIDSpec),
    ("limits", S.LimitsSpec),
    ("disturbance", S.DisturbanceSpec),
    ("run", S.RunSpec),
    ("outputs", S.OutputsSpec),
    ("supervisor", S.SupervisorSpec),
    ("faults", S.FaultSpec),
]


def _type(f) -> str:
    t = str(f.annotation).replace("typing.", "").replace("Annotated[", "").replace("NoneType", "None")
    for a, b in (("<class '", ""), ("'>", "")):
        t = t.replace(a, b)
    t = re.sub(r"dualarm\.task\.\w+\.", "", t)  # the schema's modules: scenario and schema_*
    if "list[str]" in t:
        return "list of strings"
    if "Literal" in t:
        return "string"
    if "DynamicsSpec" in t:
        return "table (below)"
    if "Pose" in t:
        return "{xyz_m, rpy_deg}"
    if "DHRow" in t:
        return "list of tables"
    if "list[list[float]" in t:
        return "list of [x, y, z]"
    if "list[float]" in t:
        return "list of numbers" if "float | list" not in t else "number or list"
    if "float | list" in t:
        return "number or list"
    for k, v in (("bool", "bool"), ("int", "integer"), ("float", "number"), ("str", "string")):
        if t.startswith(k) or f"[{k}" in t or t.startswith(f"{k} |"):
            return v
    return t


def _default(f) -> str:
    d = f.default
    if isinstance(d, BaseModel):
        d = {k: v for k, v in d.model_dump().items() if v is not None}
    if d is None:
        return "none"
    if f.is_required():
        return "required"
    return "`" + json.dumps(d).replace("|", "\\|") + "`"


def _key(section: str, name: str) -> str:
    if section == "(top level)":
        return name
    if section.startswith("path ("):
        return f"path({section[6:-1]}).{name}"
    if section == "master / slave":
        return f"ARM.{name}"
    if section == "master / slave dynamics":
        return f"ARM.dynamics.{name}"
    return f"{section}.{name}"


def rows() -> list[tuple[str, str, str, str, str]]:
    """(section, key, type, default, description) for every key of the schema."""
    out = []
    top = S.Scenario.model_fields
    for name in ("name", "description", "seed"):
        out.append(("(top level)", name, _type(top[name]), _default(top[name]), DESCRIPTIONS[name]))
    out.append(("(top level)", "extends", "string", "none", DESCRIPTIONS["extends"]))
    out.append(("(top level)", "include", "list of strings", "`[]`", DESCRIPTIONS["include"]))
    for section, model in _SECTIONS[1:]:
        for name, f in model.model_fields.items():
            key = _key(section, name)
            if key not in DESCRIPTIONS:
                raise KeyError(f"no description for scenario key {key}")
            out.append((section, name, _type(f), _default(f), DESCRIPTIONS[key]))
    return out


def markdown() -> str:
    lines = [
        "# Scenario files",
        "",
        "A scenario is a TOML file (or a preset: `dualarm presets`). Every key is optional and has",
        "the default below; an unknown key, a non-finite number or a value of the wrong type is an",
        "error that names the key. Units are in the key names (`_mm`, `_deg`, `_ms`, `_hz`, `_s`, `_m`).",
        "`dualarm validate FILE` checks a file, including that both arms can reach the whole path.",
        "",
        "This page is generated from the schema (`python -m dualarm.task.schema_doc > docs/scenario.md`).",
        "",
    ]
    current = None
    for section, name, typ, default, desc in rows():
        if section != current:
            current = section
            title = {
                "(top level)": "Top level",
                "path (paper)": "`[path]` on the paper path",
                "path (seam)": "`[path]` on a seam",
                "master / slave": "`[master]` and `[slave]`",
                "master / slave dynamics": "`[master.dynamics]` and `[slave.dynamics]`",
                "faults": "`[[faults]]` (a list of tables, one per fault)",
            }.get(section, f"`[{section}]`")
            lines += ["", f"## {title}", "", "| key | type | default | meaning |", "| --- | --- | --- | --- |"]
        lines.append(f"| `{name}` | {typ} | {default} | {desc} |")
    lines += [
        "",
        "## Example",
        "",
        "```toml",
        'extends = "seam-line"',
        'name = "my-seam"',
        "",
        "[path]",
        'kind = "arc"',
        "center_mm = [0.0, 0.0, 0.0]",
        "radius_mm = 40.0",
        "sweep_deg = 120.0",
        "speed_mm_s = 15.0",
        "",
        "[sensor]",
        "latency_ms = 8.0",
        "```",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    sys.stdout.write(markdown())
