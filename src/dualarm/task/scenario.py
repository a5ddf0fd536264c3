"""Scenario schema, presets and TOML loading.

A scenario is a TOML file (or a preset shipped in ``dualarm/task/presets``)
validated into a frozen :class:`Scenario`.  Unknown keys, non-finite numbers
and out-of-range values are errors (:class:`~dualarm.errors.ConfigError`)
naming the offending key; nothing is ever silently ignored.

Units at this edge are those in the key names (``_mm``, ``_deg``, ``_ms``,
``_hz``); the ``si`` helpers convert to metres, radians and seconds.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from dualarm.errors import ConfigError
from dualarm.robot.models import MODEL_NAMES

PositiveFloat = Annotated[float, Field(gt=0)]
# lists (TOML arrays) of fixed length; strict mode accepts a list, not a tuple
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


def _err(message: str, field: str | None = None) -> ConfigError:
    return ConfigError(message, field, prefix=False)


class _Model(BaseModel):
    # strict: a string or a boolean is never taken for a number (nor the reverse)
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


class Pose(_Model):
    """A rigid transform: translation (m) then roll-pitch-yaw (deg, Rz(yaw) Ry(pitch) Rx(roll))."""

    xyz_m: Vec3 = [0.0, 0.0, 0.0]
    rpy_deg: Vec3 = [0.0, 0.0, 0.0]

    def matrix(self):
        from dualarm.coordination.frames import transform

        return transform(self.xyz_m, [math.radians(a) for a in self.rpy_deg])


class DHRow(_Model):
    """One revolute joint of a standard DH table."""

    d_m: float
    a_m: float
    alpha_deg: float
    offset_deg: float = 0.0
    qlim_deg: Annotated[list[float], Field(min_length=2, max_length=2)] = [-180.0, 180.0]

    @model_validator(mode="after")
    def _limits(self):
        if self.qlim_deg[0] >= self.qlim_deg[1]:
            raise ValueError("qlim_deg must be [min, max] with min < max")
        return self


class ArmSpec(_Model):
    """One arm: a toolbox DH model by name or a custom DH table, its tool and home posture."""

    model: str = "Puma560"
    dh: list[DHRow] | None = None
    tool: Pose = Pose()
    #: home posture (deg; a prismatic joint's value in mm); default: the
    #: model's documented posture (:data:`dualarm.robot.models.HOME_POSTURES_DEG`),
    #: for a custom table the best-conditioned posture in its joint ranges
    home_q_deg: Annotated[list[float], Field(min_length=6, max_length=6)] | None = None

    @field_validator("model")
    @classmethod
    def _known_model(cls, v: str) -> str:
        if v not in MODEL_NAMES and v != "custom":
            raise ValueError(f"unknown robot model {v!r}; choose one of {', '.join(MODEL_NAMES)} (or 'custom' with dh)")
        return v

    @model_validator(mode="after")
    def _dh(self):
        if self.model == "custom" and self.dh is None:
            raise ValueError("model 'custom' needs a dh table")
        if self.dh is not None and len(self.dh) != 6:
            raise ValueError(f"dh must have 6 rows (a 6-DOF arm), got {len(self.dh)}")
        return self


class ServoSpec(_Model):
    """Joint position servos (both arms): a second-order loop per joint with limits."""

    natural_frequency_hz: PositiveFloat = 8.0
    damping: PositiveFloat = 0.7
    max_velocity_rad_s: PositiveFloat = 3.0
    max_acceleration_rad_s2: PositiveFloat = 50.0


class FramesSpec(_Model):
    """The transform chain of eq. (1)-(2) and the held relative pose.

    ``placement``: ``"manual"`` takes ``master_base_to_slave_base`` as given
    (the default when it is given); ``"auto"`` (the default without it)
    places the slave's base upright, facing the master, where both tools
    meet at the path's start with the best manipulability along the whole
    path (see :func:`dualarm.sim.placement.place_slave`).  The default
    ``master_end_to_slave_tool`` holds the torch 50 mm in front of the
    master's end, pointing back at it.
    """

    placement: Literal["auto", "manual"] | None = None
    world_to_master_base: Pose = Pose()
    master_base_to_slave_base: Pose | None = None
    master_end_to_slave_tool: Pose = Pose(xyz_m=[0.0, 0.0, 0.05], rpy_deg=[180.0, 0.0, 0.0])

    @model_validator(mode="after")
    def _placement(self):
        if self.placement == "auto" and self.master_base_to_slave_base is not None:
            raise ValueError('placement = "auto" places the slave base itself; drop master_base_to_slave_base or use "manual"')
        if self.placement == "manual" and self.master_base_to_slave_base is None:
            raise ValueError('placement = "manual" needs master_base_to_slave_base')
        return self

    @property
    def mode(self) -> str:
        """``"auto"`` or ``"manual"``: the placement in force."""
        if self.placement is not None:
            return self.placement
        return "manual" if self.master_base_to_slave_base is not None else "auto"


class TimingSpec(_Model):
    """Sampling.  ``samples``: the paper path's length (default 2000); for a
    seam the run lasts the seam's motion plus ``dwell_s`` at rest, and
    ``samples``, if given, must not be shorter than that."""

    period_s: PositiveFloat = 0.001
    samples: Annotated[int, Field(ge=10)] | None = None
    dwell_s: Annotated[float, Field(ge=0)] = 0.2


class PaperPath(_Model):
    """The paper's reference in the task frame (paper units, one unit = ``unit_m``).

    x(k) = x_amplitude * sin(2 pi k / x_period_samples), y(k) = y, z(k) = z,
    for k = 1..samples; the slave starts at ``start``.  The task frame has the
    world's axes and its origin at the slave tool's home position.
    """

    kind: Literal["paper"] = "paper"
    unit_m: PositiveFloat = 0.1
    x_amplitude: float = 1.0
    x_period_samples: PositiveFloat = 2000.0
    y: float = -0.8
    z: float = 0.8
    start: Vec3 = [0.0, 0.0, 0.0]
    #: torch orientation change along the path: roll, pitch, yaw amplitudes
    #: (deg, in the torch frame) of a sine of period ``torch_period_samples``
    torch_rpy_amplitude_deg: Vec3 = [0.0, 0.0, 0.0]
    torch_period_samples: PositiveFloat = 2000.0


class SeamPath(_Model):
    """A weld seam for the master's end, in the workpiece frame (mm).

    The workpiece frame is the master end's frame at its home posture: origin
    at the master's end (the workpiece point), z the surface normal towards
    the torch.  Kinds and their keys:

    line: ``start_mm``, ``end_mm``; arc: ``center_mm``, ``radius_mm``,
    ``start_angle_deg``, ``sweep_deg``; circle: ``center_mm``, ``radius_mm``,
    ``start_angle_deg``; spline: ``points_mm`` (a smooth curve through them);
    csv: ``file`` (columns x, y, z in metres, optional roll, pitch, yaw in
    degrees; relative to the scenario file), ``frame`` (pose of the file's
    frame in the workpiece frame), ``smooth``.

    Motion: ``speed_mm_s`` with smooth acceleration ramps of ``accel_mm_s2``
    at start and end.  Torch: ``stand_off_mm`` from the seam point along the
    normal, tilted by ``work_angle_deg`` (about the seam tangent) and
    ``travel_angle_deg`` (along the seam; positive = drag), turned into the
    seam-varying relative transform master end <- torch.
    """

    kind: Literal["line", "arc", "circle", "spline", "csv"]
    start_mm: Vec3 | None = None
    end_mm: Vec3 | None = None
    center_mm: Vec3 | None = None
    radius_mm: float | None = None
    start_angle_deg: float = 0.0
    sweep_deg: float | None = None
    points_mm: list[Vec3] | None = None
    file: str | None = None
    frame: Pose = Pose()
    smooth: bool = False
    normal: Vec3 = [0.0, 0.0, 1.0]
    speed_mm_s: PositiveFloat = 20.0
    accel_mm_s2: PositiveFloat = 200.0
    stand_off_mm: Annotated[float, Field(ge=0)] = 15.0
    work_angle_deg: Annotated[float, Field(gt=-90, lt=90)] = 0.0
    travel_angle_deg: Annotated[float, Field(gt=-90, lt=90)] = 0.0

    @model_validator(mode="after")
    def _needs(self):
        need = {
            "line": ("start_mm", "end_mm"),
            "arc": ("center_mm", "radius_mm", "sweep_deg"),
            "circle": ("center_mm", "radius_mm"),
            "spline": ("points_mm",),
            "csv": ("file",),
        }[self.kind]
        for key in need:
            if getattr(self, key) is None:
                raise ValueError(f"a {self.kind} seam needs {key}")
        return self


class VibrationSpec(_Model):
    """One vibration component of the master's end: ``amplitude_mm * sin(2 pi frequency_hz t + phase_deg)`` along ``direction``."""

    frequency_hz: PositiveFloat
    amplitude_mm: Annotated[float, Field(ge=0)]
    direction: Vec3 = [0.0, 0.0, 1.0]
    phase_deg: float = 0.0

    @field_validator("direction")
    @classmethod
    def _nonzero(cls, v):
        if math.sqrt(sum(x * x for x in v)) < 1e-12:
            raise ValueError("must not be the zero vector")
        return v


class DisturbanceSpec(_Model):
    """What moves the master's end that its plan does not know (workpiece frame).

    A vibration ``vibration_amplitude_mm * sin(2 pi f t)`` along
    ``vibration_direction``; any number of further components in
    ``[[disturbance.vibrations]]`` (``frequency_hz``, ``amplitude_mm``,
    ``direction``, ``phase_deg``), added to it; and a slow random drift: on
    every axis a first-order (Ornstein-Uhlenbeck) process of stationary
    standard deviation ``drift_std_mm`` and time constant
    ``drift_time_constant_s``, seeded.
    """

    vibration_amplitude_mm: Annotated[float, Field(ge=0)] = 0.0
    vibration_frequency_hz: PositiveFloat = 2.0
    vibration_direction: Vec3 = [0.0, 0.0, 1.0]
    vibrations: list[VibrationSpec] = []
    drift_std_mm: Annotated[float, Field(ge=0)] = 0.0
    drift_time_constant_s: PositiveFloat = 2.0

    @field_validator("vibration_direction")
    @classmethod
    def _nonzero(cls, v):
        if math.sqrt(sum(x * x for x in v)) < 1e-12:
            raise ValueError("must not be the zero vector")
        return v


class SensorSpec(_Model):
    """The laser distance sensor on the slave's end, and the estimator of the master's deviation it feeds.

    ``estimator``: "kalman" (opt-in; a bank of Kalman filters, drift plus a
    vibration whose frequency the bank finds in ``kalman_band_hz``, predicted
    over latency and horizon with its uncertainty and shrunk toward the plan
    where too uncertain: :mod:`dualarm.coordination.kalman`); "polynomial"
    (the fading-memory tracker of ``deviation_filter_hz`` and
    ``deviation_filter_order``); "hold" (the last deviation).  The bank's
    measurement model is ``noise_std_mm``, ``rate_hz`` and ``latency_ms``;
    its process noise ``kalman_drift_psd_mm2_s3`` (the drift's acceleration,
    white, mm^2/s^3) and ``kalman_vibration_psd_mm2_s`` (the vibration's
    amplitude random walk, mm^2/s).  Without ``estimator``, a file that sets
    ``deviation_filter_hz`` > 0 keeps its polynomial tracker; with
    ``estimator = "kalman"`` or ``"hold"``, ``deviation_filter_hz`` > 0 is
    refused, and so is a ``kalman_*`` key away from its default with another
    estimator.
    """

    rate_hz: PositiveFloat = 1000.0
    latency_ms: Annotated[float, Field(ge=0)] = 0.0
    noise_std_mm: Annotated[float, Field(ge=0)] = 0.0
    dropout_probability: Annotated[float, Field(ge=0, lt=1)] = 0.0
    max_range_mm: PositiveFloat = 300.0
    #: sensor frame in the torch frame: 30 mm beside the torch (as in the paper preset)
    mount: Pose = Pose(xyz_m=[0.0, 0.03, 0.0])
    orientation_noise_std_deg: Annotated[float, Field(ge=0)] = 0.0
    compensate_latency: bool = True
    #: how the master's deviation is carried over latency and horizon (see the class)
    estimator: Literal["kalman", "polynomial", "hold"] = "hold"
    #: estimator = "polynomial": the tracker's bandwidth (Hz), > 0
    deviation_filter_hz: Annotated[float, Field(ge=0, validate_default=True)] = 0.0
    #: estimator = "polynomial": 1: deviation and rate; 2: deviation, rate and acceleration
    deviation_filter_order: Annotated[int, Field(ge=1, le=2)] = 1
    #: estimator = "kalman": PSD of the drift's acceleration (mm^2/s^3)
    kalman_drift_psd_mm2_s3: PositiveFloat = 0.01
    #: estimator = "kalman": PSD of the vibration's amplitude random walk (mm^2/s)
    kalman_vibration_psd_mm2_s: PositiveFloat = 0.01
    #: estimator = "kalman": the band (Hz) the bank's model frequencies span, log-spaced
    kalman_band_hz: Annotated[list[PositiveFloat], Field(min_length=2, max_length=2, validate_default=True)] = [0.5, 12.0]
    #: estimator = "kalman": number of models (frequencies) in the bank
    kalman_models: Annotated[int, Field(ge=1, le=64)] = 16
    #: estimator = "kalman": shrink the prediction toward the plan where it is uncertain
    kalman_shrink: bool = True

    @model_validator(mode="before")
    @classmethod
    def _default_estimator(cls, data):
        if isinstance(data, dict) and "estimator" not in data:
            fh = data.get("deviation_filter_hz", 0.0)
            if isinstance(fh, (int, float)) and not isinstance(fh, bool) and fh > 0:
                data = {**data, "estimator": "polynomial"}  # a file from before the Kalman bank keeps its tracker
        return data

    @field_validator("deviation_filter_hz")
    @classmethod
    def _filter_for_polynomial(cls, v, info):
        est = info.data.get("estimator")
        if est == "polynomial" and v <= 0:
            raise ValueError("must be > 0 with estimator = 'polynomial'")
        if est in ("kalman", "hold") and v > 0:
            raise ValueError(f"is for estimator = 'polynomial' only, not estimator = {est!r} (remove one of them)")
        return v

    @field_validator("kalman_drift_psd_mm2_s3", "kalman_vibration_psd_mm2_s", "kalman_models", "kalman_shrink")
    @classmethod
    def _kalman_only(cls, v, info):
        est = info.data.get("estimator")
        if est is not None and est != "kalman" and v != cls.model_fields[info.field_name].default:
            raise ValueError(f"is for estimator = 'kalman' only, not estimator = {est!r}")
        return v

    @field_validator("kalman_band_hz")
    @classmethod
    def _band(cls, v, info):
        if info.data.get("estimator") != "kalman":
            if v != [0.5, 12.0]:
                raise ValueError(f"is for estimator = 'kalman' only, not estimator = {info.data.get('estimator')!r}")
            return v
        if not v[0] < v[1]:
            raise ValueError(f"must be [low, high] with low < high, got {v}")
        rate = info.data.get("rate_hz")
        if rate is not None and v[1] >= 0.5 * rate:
            raise ValueError(f"{v[1]:g} Hz must be below half the laser's rate_hz ({0.5 * rate:g} Hz)")
        return v


class DMCSpec(_Model):
    """DMC tuning: horizons (samples), weights, correction, reference softening and the step test.

    ``alpha`` (0 = off) closes a large error along a first-order path of time
    constant ``-period_s / ln(alpha)`` (see :class:`dualarm.control.DMC`).
    The defaults are the paper preset's tuning (R = 3 keeps the commands
    within what the joints can do; alpha = 0.985 softens the initial steps,
    time constant 67 ms at 1 kHz).
    """

    P: Annotated[int, Field(ge=1)] = 50
    M: Annotated[int, Field(ge=1)] = 50
    Q: float | list[float] = 1.0
    R: float | list[float] = 3.0
    h: Annotated[float, Field(ge=0)] = 1.0
    alpha: Annotated[float, Field(ge=0, lt=1)] = 0.985
    model_length: Annotated[int, Field(ge=1)] = 300
    identification_step_mm: PositiveFloat = 1.0
    identification_step_deg: PositiveFloat = 0.1
    #: controlled output: the torch position (3) or position and orientation (6)
    outputs: Literal["position", "pose"] = "position"

    @field_validator("Q", "R", mode="before")
    @classmethod
    def _weight(cls, v, info):
        def ok(x):
            return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0

        if ok(v) or (isinstance(v, list) and len(v) in (3, 6) and all(ok(x) for x in v)):
            return float(v) if not isinstance(v, list) else [float(x) for x in v]
        vals = v if isinstance(v, list) else [v]
        nums = [x for x in vals if isinstance(x, (int, float)) and not isinstance(x, bool)]
        if len(nums) == len(vals) and any(not math.isfinite(x) for x in nums):
            raise ValueError("must be finite")
        if len(nums) == len(vals) and any(x <= 0 for x in nums):
            raise ValueError("must be greater than 0")
        raise ValueError("must be a positive number, 3 (x, y, z) or 6 (x, y, z, rx, ry, rz) positive numbers")

    @model_validator(mode="after")
    def _horizons(self):
        if self.P < self.M:
            raise ValueError(f"P={self.P} must be >= M={self.M}")
        if self.model_length < self.P:
            raise ValueError(f"model_length={self.model_length} must be >= P={self.P}")
        ny = 6 if self.outputs == "pose" else 3
        for name in ("Q", "R"):
            v = getattr(self, name)
            if isinstance(v, list) and len(v) != ny:
                raise ValueError(f"{name} has {len(v)} values; outputs = {self.outputs!r} needs 1 or {ny}")
        return self


class PIDSpec(_Model):
    """PID baseline: ``tune = true`` runs the documented tuning; otherwise the given gains.

    ``max_speed_m_s`` limits the command's rate of change (a move limit of
    ``max_speed_m_s * period_s`` per sample), with back-calculation anti-windup.
    """

    tune: bool = True
    max_speed_m_s: PositiveFloat = 1.0
    kp: Annotated[float, Field(ge=0)] = 0.0
    ki: Annotated[float, Field(ge=0)] = 0.0
    kd: Annotated[float, Field(ge=0)] = 0.0


class LimitsSpec(_Model):
    """What the slave may do; enforced by QDMC (and reported for every controller).

    slave_speed_m_s: Cartesian speed limit of the torch (move limit
        ``slave_speed_m_s * period_s`` per sample and axis).
    slave_angular_speed_deg_s: the same for orientation (pose outputs).
    workspace_min_mm, workspace_max_mm: command box in the task frame (mm).
    output_min_mm, output_max_mm: soft limits on the torch position (mm),
        violated only at the cost ``slack_weight``.
    joint_velocity: enforce the joint speed limit (servo.max_velocity_rad_s x
        joint_velocity_margin) through the slave's Jacobian, linearised each sample.
    """

    slave_speed_m_s: PositiveFloat | None = None
    slave_angular_speed_deg_s: PositiveFloat | None = None
    workspace_min_mm: Vec3 | None = None
    workspace_max_mm: Vec3 | None = None
    output_min_mm: Vec3 | None = None
    output_max_mm: Vec3 | None = None
    slack_weight: PositiveFloat = 1.0e4
    joint_velocity: bool = False
    joint_velocity_margin: Annotated[float, Field(gt=0, le=1)] = 0.9

    @model_validator(mode="after")
    def _ordered(self):
        for lo, hi in (("workspace_min_mm", "workspace_max_mm"), ("output_min_mm", "output_max_mm")):
            a, b = getattr(self, lo), getattr(self, hi)
            if a is not None and b is not None and any(x > y for x, y in zip(a, b)):
                raise ValueError(f"{lo} {a} exceeds {hi} {b}")
        return self


#: fault kinds: the laser's (blackout ... freeze) and the master's (master_jump, master_stop)
LASER_FAULTS = ("blackout", "latency_spike", "nan", "outliers", "freeze")
MASTER_FAULTS = ("master_jump", "master_stop")
#: the keys each kind takes besides kind and start_s (required ones first)
FAULT_KEYS = {
    "blackout": ("duration_s",),
    "latency_spike": ("duration_s", "latency_ms"),
    "nan": ("duration_s",),
    "outliers": ("duration_s", "probability", "magnitude_mm"),
    "freeze": ("duration_s",),
    "master_jump": ("offset_mm",),
    "master_stop": ("decel_s",),
}
_FAULT_REQUIRED = {**FAULT_KEYS, "master_stop": ()}


class FaultSpec(_Model):
    """One injected fault (a ``[[faults]]`` table); times in seconds from the run's start.

    Laser faults act on the frames acquired in ``[start_s, start_s + duration_s)``:
    ``blackout`` delivers nothing, ``latency_spike`` delivers them
    ``latency_ms`` late, ``nan`` makes them non-finite, ``outliers`` moves
    each one with chance ``probability`` by ``magnitude_mm`` in a random
    direction (seeded by the scenario's seed), ``freeze`` repeats the last
    frame with fresh timestamps.  Master faults: ``master_jump`` displaces
    the workpiece by ``offset_mm`` (workpiece frame) from ``start_s`` on (a
    slip in the gripper); ``master_stop`` decelerates the master along its
    path to rest over ``decel_s`` (default: the seam's ramp, 0.1 s on the
    paper path) and keeps it there.
    """

    kind: Literal["blackout", "latency_spike", "nan", "outliers", "freeze", "master_jump", "master_stop"]
    start_s: Annotated[float, Field(ge=0)]
    duration_s: PositiveFloat | None = None
    latency_ms: PositiveFloat | None = None
    probability: Annotated[float, Field(ge=0, le=1)] | None = None
    magnitude_mm: PositiveFloat | None = None
    offset_mm: Vec3 | None = None
    decel_s: PositiveFloat | None = None

    @model_validator(mode="after")
    def _keys_of_kind(self):
        allowed = FAULT_KEYS[self.kind]
        for key in ("duration_s", "latency_ms", "probability", "magnitude_mm", "offset_mm", "decel_s"):
            if getattr(self, key) is not None and key not in allowed:
                raise ValueError(f"{key} does not apply to kind {self.kind!r} (it takes {', '.join(allowed)})")
        for key in _FAULT_REQUIRED[self.kind]:
            if getattr(self, key) is None:
                raise ValueError(f"kind {self.kind!r} needs {key}")
        return self

    @property
    def end_s(self) -> float:
        """End of the fault's window (s): start + duration, or start_s for a jump, the run's end (inf) for a stop."""
        if self.kind == "master_stop":
            return math.inf
        return self.start_s + (self.duration_s or 0.0)


class SupervisorSpec(_Model):
    """The safety supervisor between the estimator and the slave's reference (see README "Faults and the safety supervisor").

    States: tracking; hold (data older than the laser's latency + period +
    ``stale_after_ms`` but younger than ``max_data_age_ms``: the forecast
    decays toward the plan plus the deviation's slow mean with
    ``hold_decay_ms``); protective_stop (data older than ``max_data_age_ms``
    or the slave's IK failed: the slave's drives decelerate to rest within
    their acceleration limits); back to tracking after ``resume_after_ms``
    of good data (``resume = false``: stay stopped).  A frame whose
    innovation exceeds ``gate_sigma`` standard deviations is rejected; the
    standard deviation is sqrt(noise^2 + gate_floor_mm^2 + (gate_growth_mm_s x
    data age)^2).  ``reacquire_frames`` consecutive rejected frames that
    agree with each other are taken as a real step (a workpiece slip).
    ``freeze_frames`` bit-identical frames in a row mean a frozen laser.
    ``enabled``: default on when the scenario has faults.
    """

    enabled: bool | None = None
    max_data_age_ms: PositiveFloat = 100.0
    stale_after_ms: Annotated[float, Field(ge=0)] = 10.0
    resume_after_ms: Annotated[float, Field(ge=0)] = 50.0
    resume: bool = True
    hold_decay_ms: PositiveFloat = 50.0
    gate_sigma: PositiveFloat = 6.0
    gate_floor_mm: PositiveFloat = 0.05
    gate_growth_mm_s: Annotated[float, Field(ge=0)] = 5.0
    reacquire_frames: Annotated[int, Field(ge=1)] = 3
    freeze_frames: Annotated[int, Field(ge=2)] = 3


CONTROLLER_KINDS = ("dmc", "qdmc", "pid")


def parse_controller(name: str) -> tuple[str, str | None]:
    """``"qdmc:pose"`` -> ("qdmc", "pose"); the suffix overrides ``dmc.outputs``."""
    kind, _, outputs = name.partition(":")
    if kind not in CONTROLLER_KINDS or outputs not in ("", "position", "pose"):
        raise ValueError(
            f"unknown controller {name!r}; use dmc, qdmc or pid, optionally with :position or :pose"
        )
    return kind, outputs or None


class RunSpec(_Model):
    """``transient_s``: metrics "after the transient" start here (s); default
    0.3 s on the paper path and the end of the start ramp on a seam."""

    #: controllers to run: dmc, qdmc, pid, each optionally ``:position`` / ``:pose``
    controllers: list[str] = ["dmc", "pid"]
    transient_s: Annotated[float, Field(ge=0)] | None = None

    @field_validator("controllers")
    @classmethod
    def _non_empty(cls, v):
        if not v:
            raise ValueError("at least one controller is needed")
        if len(set(v)) != len(v):
            raise ValueError("controllers must not repeat")
        for name in v:
            parse_controller(name)
        return v


class OutputsSpec(_Model):
    """What ``dualarm run`` writes besides metrics.json and scenario.json."""

    figures: bool = True
    timeseries: bool = True


class Scenario(_Model):
    """A whole experiment, validated and frozen."""

    name: str = "scenario"
    description: str = ""
    seed: int = 0
    timing: TimingSpec = TimingSpec()
    path: Annotated[PaperPath | SeamPath, Field(discriminator="kind")] = PaperPath()
    master: ArmSpec = ArmSpec()
    slave: ArmSpec = ArmSpec()
    servo: ServoSpec = ServoSpec()
    frames: FramesSpec = FramesSpec()
    sensor: SensorSpec = SensorSpec()
    dmc: DMCSpec = DMCSpec()
    pid: PIDSpec = PIDSpec()
    limits: LimitsSpec = LimitsSpec()
    disturbance: DisturbanceSpec = DisturbanceSpec()
    run: RunSpec = RunSpec()
    outputs: OutputsSpec = OutputsSpec()
    faults: list[FaultSpec] = []
    supervisor: SupervisorSpec = SupervisorSpec()

    @property
    def supervised(self) -> bool:
        """True when the safety supervisor runs: ``supervisor.enabled``, by default when there are faults."""
        on = self.supervisor.enabled
        return bool(self.faults) if on is None else on

    @model_validator(mode="after")
    def _sensor_rate(self):
        if self.sensor.rate_hz > 1.0 / self.timing.period_s * (1 + 1e-9):
            raise ValueError(
                f"sensor.rate_hz={self.sensor.rate_hz} exceeds the control rate {1.0 / self.timing.period_s:g} Hz"
            )
        if self.path.kind == "paper" and self.run.transient_s is not None:
            if self.run.transient_s >= self.samples * self.timing.period_s:
                raise ValueError("run.transient_s must be shorter than the run")
        return self

    @property
    def samples(self) -> int:
        """Samples of the paper path (``timing.samples`` or 2000); seams: see :class:`TimingSpec`."""
        return self.timing.samples if self.timing.samples is not None else 2000

    def with_overrides(self, overrides: dict, source: str = "overrides") -> "Scenario":
        """A copy with dotted keys set (``{"sensor.latency_ms": 20}``), validated like a file.

        Unlike ``model_copy(update=...)`` nothing escapes validation: an
        unknown key or a refused value raises :class:`ConfigError` naming the
        dotted key (see :mod:`dualarm.task.overrides`).
        """
        from dualarm.task.overrides import apply_overrides

        return apply_overrides(self, overrides, source)


# --------------------------------------------------------------------- loading
def preset_names() -> list[str]:
    """Names of the presets shipped with the package."""
    d = resources.files("dualarm.task") / "presets"
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


_PATH_KINDS = ("paper", "line", "arc", "circle", "spline", "csv")


def _loc(err) -> str:
    """Dotted key of an error, without pydantic's union tags (``path.line.end_mm`` -> ``path.end_mm``)."""
    loc = list(err["loc"])
    if len(loc) > 1 and loc[0] == "path" and loc[1] in _PATH_KINDS:
        del loc[1]
    return ".".join(str(p) for p in loc)


def _format_validation_error(exc: ValidationError, source: str) -> str:
    err = exc.errors()[0]
    loc = _loc(err) or "(top level)"
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif err["type"] == "finite_number":
        msg = "must be a finite number"
    msg = msg.removeprefix("Value error, ")
    more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
    return f"{source}: {loc}: {msg}{more}"


def scenario_from_dict(data: dict, source: str = "scenario") -> Scenario:
    """Validate a plain dict (as read from TOML) into a :class:`Scenario`."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        field = _loc(exc.errors()[0]) or None
        raise _err(_format_validation_error(exc, source), field) from None


def _merge(base: dict, over: dict) -> dict:
    """Recursive merge: tables merge key by key, every other value replaces.

    A table whose ``kind`` differs from the base's (a seam replacing the
    paper path, say) replaces it whole.
    """
    out = dict(base)
    for k, v in over.items():
        b = out.get(k)
        if isinstance(v, dict) and isinstance(b, dict) and not ("kind" in v and v.get("kind") != b.get("kind")):
            out[k] = _merge(b, v)
        else:
            out[k] = v
    return out


def _merge_scenario(base: dict, over: dict) -> dict:
    """:func:`_merge`, where the overriding file's choice of placement wins.

    ``frames.placement = "auto"`` drops an inherited
    ``master_base_to_slave_base`` (a preset's hand placement for other arms);
    a ``master_base_to_slave_base`` of its own drops an inherited ``placement``.
    """
    fo, fb = over.get("frames"), base.get("frames")
    if isinstance(fo, dict) and isinstance(fb, dict):
        if fo.get("placement") == "auto" and "master_base_to_slave_base" not in fo:
            base = dict(base, frames={k: v for k, v in fb.items() if k != "master_base_to_slave_base"})
        elif "master_base_to_slave_base" in fo and "placement" not in fo:
            base = dict(base, frames={k: v for k, v in fb.items() if k != "placement"})
    return _merge(base, over)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a preset by name (see :func:`preset_names`) or a scenario TOML file by path.

    A file may start from another scenario with ``extends = "NAME"`` (a
    preset name, or a path relative to the file); its own keys override.
    ``include = ["cal.toml", ...]`` merges TOML fragments (such as the one
    ``dualarm calibrate --out`` writes) over that base, under the file's own keys.
    """
    data, source = _load_dict(name_or_path, chain=())
    return scenario_from_dict(data, source)


def _load_dict(name_or_path, chain: tuple, relative_to: Path | None = None) -> tuple[dict, str]:
    s = str(name_or_path)
    looks_like_path = isinstance(name_or_path, Path) or s.endswith(".toml") or "/" in s or "\\" in s
    if not looks_like_path:
        if s not in preset_names():
            raise _err(f"unknown preset {s!r}; presets: {', '.join(preset_names())}", "scenario")
        text = (resources.files("dualarm.task") / "presets" / f"{s}.toml").read_text(encoding="utf-8")
        source = f"preset {s}"
    else:
        p = Path(s)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise _err(f"{p}: no such file", "scenario") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise _err(f"{p}: cannot read ({exc.__class__.__name__}: {exc})", "scenario") from None
        source = str(p)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _err(f"{source}: not valid TOML: {exc}", "scenario") from None
    if looks_like_path and not chain and "name" not in data:
        data["name"] = Path(s).stem  # a file is called by its own name, not by the preset it extends
    pth = data.get("path")
    if looks_like_path and isinstance(pth, dict) and isinstance(pth.get("file"), str):
        f = Path(pth["file"])
        if not f.is_absolute():
            pth["file"] = str((Path(s).parent / f).resolve())
    includes = data.pop("include", [])
    if isinstance(includes, str):
        includes = [includes]
    if not isinstance(includes, list) or not all(isinstance(i, str) for i in includes):
        raise _err(f"{source}: include: must be a file path or a list of them", "include")
    if includes and not looks_like_path:
        raise _err(f"{source}: include: only scenario files may include fragments", "include")
    for inc in reversed(includes):
        # fragments (e.g. the TOML `dualarm calibrate --out` writes) sit between the base and the file's own keys
        f = Path(inc) if Path(inc).is_absolute() else Path(s).parent / inc
        try:
            frag = tomllib.loads(f.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise _err(f"{source}: include: {f}: no such file", "include") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise _err(f"{source}: include: {f}: cannot read ({exc.__class__.__name__})", "include") from None
        except tomllib.TOMLDecodeError as exc:
            raise _err(f"{source}: include: {f}: not valid TOML: {exc}", "include") from None
        if "extends" in frag or "include" in frag:
            raise _err(f"{source}: include: {f}: a fragment may not extend or include", "include")
        data = _merge_scenario(frag, data)
    parent = data.pop("extends", None)
    if parent is not None:
        if not isinstance(parent, str):
            raise _err(f"{source}: extends: must be a preset name or a file path", "extends")
        if parent in chain or s in chain:
            raise _err(f"{source}: extends: circular chain {' -> '.join(chain + (s, parent))}", "extends")
        base_dir = Path(s).parent if looks_like_path else None
        target = parent
        if base_dir is not None and (parent.endswith(".toml") or "/" in parent):
            target = str(base_dir / parent)
        base, _ = _load_dict(target, chain + (s,))
        data = _merge_scenario(base, data)
    return data, source


__all__ = ["CONTROLLER_KINDS", "Scenario", "load_scenario", "parse_controller", "preset_names", "scenario_from_dict"]
