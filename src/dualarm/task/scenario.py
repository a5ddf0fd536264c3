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


class SensorSpec(_Model):
    """The laser distance sensor on the slave's end."""

    rate_hz: PositiveFloat = 1000.0
    latency_ms: Annotated[float, Field(ge=0)] = 0.0
    noise_std_mm: Annotated[float, Field(ge=0)] = 0.0
    dropout_probability: Annotated[float, Field(ge=0, lt=1)] = 0.0
    max_range_mm: PositiveFloat = 300.0
    mount: Pose = Pose()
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

    @field_validator("Q", "R", mode="before")
    @classmethod
    def _weight(cls, v, info):
        def ok(x):
            return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0

        if ok(v) or (isinstance(v, list) and len(v) == 3 and all(ok(x) for x in v)):
            return float(v) if not isinstance(v, list) else [float(x) for x in v]
        vals = v if isinstance(v, list) else [v]
        nums = [x for x in vals if isinstance(x, (int, float)) and not isinstance(x, bool)]
        if len(nums) == len(vals) and any(not math.isfinite(x) for x in nums):
            raise ValueError("must be finite")
        if len(nums) == len(vals) and any(x <= 0 for x in nums):
            raise ValueError("must be greater than 0")
        raise ValueError("must be a positive number or 3 positive numbers (x, y, z)")

    @model_validator(mode="after")
    def _horizons(self):
        if self.P < self.M:
            raise ValueError(f"P={self.P} must be >= M={self.M}")
        if self.model_length < self.P:
            raise ValueError(f"model_length={self.model_length} must be >= P={self.P}")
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


class RunSpec(_Model):
    controllers: list[Literal["dmc", "pid"]] = ["dmc", "pid"]
    transient_s: Annotated[float, Field(ge=0)] = 0.3

    @field_validator("controllers")
    @classmethod
    def _non_empty(cls, v):
        if not v:
            raise ValueError("at least one controller is needed")
        if len(set(v)) != len(v):
            raise ValueError("controllers must not repeat")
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


__all__ = ["Scenario", "load_scenario", "preset_names", "scenario_from_dict"]
