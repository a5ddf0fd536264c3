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
    """A ConfigError whose message already names what it needs to (no field prefix added)."""
    e = ConfigError(message)
    e.field = field
    return e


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
    """The transform chain of eq. (1)-(2) and the held relative pose."""

    world_to_master_base: Pose = Pose()
    master_base_to_slave_base: Pose = Pose()
    master_end_to_slave_tool: Pose = Pose()


class TimingSpec(_Model):
    period_s: PositiveFloat = 0.001
    samples: Annotated[int, Field(ge=10)] = 2000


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


class SensorSpec(_Model):
    """The laser distance sensor on the slave's end."""

    rate_hz: PositiveFloat = 1000.0
    latency_ms: Annotated[float, Field(ge=0)] = 0.0
    noise_std_mm: Annotated[float, Field(ge=0)] = 0.0
    dropout_probability: Annotated[float, Field(ge=0, lt=1)] = 0.0
    max_range_mm: PositiveFloat = 300.0
    mount: Pose = Pose()
    orientation_noise_std_deg: Annotated[float, Field(ge=0)] = 0.0
    compensate_latency: bool = True


class DMCSpec(_Model):
    """DMC tuning: horizons (samples), weights, correction, reference softening and the step test.

    ``alpha`` (0 = off) closes a large error along a first-order path of time
    constant ``-period_s / ln(alpha)`` (see :class:`dualarm.control.DMC`).
    """

    P: Annotated[int, Field(ge=1)] = 50
    M: Annotated[int, Field(ge=1)] = 50
    Q: float | list[float] = 1.0
    R: float | list[float] = 1.0
    h: Annotated[float, Field(ge=0)] = 1.0
    alpha: Annotated[float, Field(ge=0, lt=1)] = 0.0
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
    #: controllers to run: dmc, qdmc, pid, each optionally ``:position`` / ``:pose``
    controllers: list[str] = ["dmc", "pid"]
    transient_s: Annotated[float, Field(ge=0)] = 0.3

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


class Scenario(_Model):
    """A whole experiment, validated and frozen."""

    name: str = "scenario"
    description: str = ""
    seed: int = 0
    timing: TimingSpec = TimingSpec()
    path: PaperPath = PaperPath()
    master: ArmSpec = ArmSpec()
    slave: ArmSpec = ArmSpec()
    servo: ServoSpec = ServoSpec()
    frames: FramesSpec = FramesSpec()
    sensor: SensorSpec = SensorSpec()
    dmc: DMCSpec = DMCSpec()
    pid: PIDSpec = PIDSpec()
    limits: LimitsSpec = LimitsSpec()
    run: RunSpec = RunSpec()

    @model_validator(mode="after")
    def _sensor_rate(self):
        if self.sensor.rate_hz > 1.0 / self.timing.period_s * (1 + 1e-9):
            raise ValueError(
                f"sensor.rate_hz={self.sensor.rate_hz} exceeds the control rate {1.0 / self.timing.period_s:g} Hz"
            )
        if self.run.transient_s >= self.timing.samples * self.timing.period_s:
            raise ValueError("run.transient_s must be shorter than the run")
        return self


# --------------------------------------------------------------------- loading
def preset_names() -> list[str]:
    """Names of the presets shipped with the package."""
    d = resources.files("dualarm.task") / "presets"
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def _format_validation_error(exc: ValidationError, source: str) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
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
        err = exc.errors()[0]
        field = ".".join(str(p) for p in err["loc"]) or None
        raise _err(_format_validation_error(exc, source), field) from None


def _merge(base: dict, over: dict) -> dict:
    """Recursive merge: tables merge key by key, every other value replaces."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a preset by name (see :func:`preset_names`) or a scenario TOML file by path.

    A file may start from another scenario with ``extends = "NAME"`` (a
    preset name, or a path relative to the file); its own keys override.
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
        data = _merge(base, data)
    return data, source


__all__ = ["CONTROLLER_KINDS", "Scenario", "load_scenario", "parse_controller", "preset_names", "scenario_from_dict"]
