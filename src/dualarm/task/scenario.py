"""Scenario schema, presets and TOML loading.

A scenario is a TOML file (or a preset shipped in ``dualarm/task/presets``)
validated into a frozen :class:`Scenario`.  Unknown keys, non-finite numbers
and out-of-range values are errors (:class:`~dualarm.errors.ConfigError`)
naming the offending key; nothing is ever silently ignored.

Units at this edge are those in the key names (``_mm``, ``_deg``, ``_ms``,
``_hz``); the ``si`` helpers convert to metres, radians and seconds.

The schema's parts live in ``schema_base`` (the base model, :class:`Pose`),
``schema_arms``, ``schema_paths``, ``schema_sensing`` (disturbance, sensor,
faults, supervisor) and ``schema_control`` (DMC, PID, limits, run, outputs);
this module holds :class:`Scenario` and the loading, and re-exports them all.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated

from pydantic import Field, ValidationError, model_validator

from dualarm.errors import ConfigError
from dualarm.task.schema_arms import ArmSpec, DHRow, FramesSpec, ServoSpec  # noqa: F401
from dualarm.task.schema_base import Pose, PositiveFloat, Vec3, _Model  # noqa: F401
from dualarm.task.schema_control import (  # noqa: F401
    CONTROLLER_KINDS,
    DMCSpec,
    LimitsSpec,
    OutputsSpec,
    PIDSpec,
    RunSpec,
    parse_controller,
)
from dualarm.task.schema_paths import PaperPath, SeamPath, TimingSpec  # noqa: F401
from dualarm.task.schema_plant import DynamicsSpec, PlantSpec  # noqa: F401
from dualarm.task.schema_sensing import (  # noqa: F401
    _FAULT_REQUIRED,
    FAULT_KEYS,
    LASER_FAULTS,
    MASTER_FAULTS,
    AngularVibrationSpec,
    DisturbanceSpec,
    FaultSpec,
    SensorSpec,
    SupervisorSpec,
    VibrationSpec,
)

#: the most plant periods per control period (``timing.period_s / plant.period_s``)
MAX_PLANT_PERIODS = 100


def _err(message: str, field: str | None = None) -> ConfigError:
    return ConfigError(message, field, prefix=False)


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
    plant: PlantSpec = PlantSpec()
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
        T, Tp = self.timing.period_s, self.plant.period_s
        if Tp is not None:
            n = T / Tp
            if n < 1 - 1e-9:
                raise ValueError(f"plant.period_s={Tp:g} is longer than the control period timing.period_s={T:g}: the plant runs at the control rate or faster")
            if abs(n - round(n)) > 1e-6 * n:
                raise ValueError(f"plant.period_s={Tp:g} must divide timing.period_s={T:g} (a whole number of plant periods per control period)")
            if round(n) > MAX_PLANT_PERIODS:
                raise ValueError(f"plant.period_s={Tp:g} gives {round(n)} plant periods per control period; at most {MAX_PLANT_PERIODS}")
        if self.sensor.rate_hz > 1.0 / self.timing.period_s * (1 + 1e-9):
            raise ValueError(
                f"sensor.rate_hz={self.sensor.rate_hz} exceeds the control rate {1.0 / self.timing.period_s:g} Hz"
            )
        if self.path.kind == "paper" and self.run.transient_s is not None:
            if self.run.transient_s >= self.samples * self.timing.period_s:
                raise ValueError("run.transient_s must be shorter than the run")
        return self

    @property
    def plant_periods(self) -> int:
        """Plant periods per control period (``timing.period_s / plant.period_s``; 1 without ``plant.period_s``)."""
        Tp = self.plant.period_s
        return 1 if Tp is None else max(1, round(self.timing.period_s / Tp))

    @property
    def plant_period_s(self) -> float:
        """The plant's period (s): ``timing.period_s / plant_periods``."""
        n = self.plant_periods
        return self.timing.period_s if n == 1 else self.timing.period_s / n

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
    a ``master_base_to_slave_base`` of its own drops an inherited ``placement``;
    a ``sensor.deviation_filter_hz`` of its own without ``sensor.estimator``
    drops an inherited ``estimator`` (the file asks for the polynomial tracker).
    """
    so, sb = over.get("sensor"), base.get("sensor")
    if isinstance(so, dict) and isinstance(sb, dict) and "deviation_filter_hz" in so and "estimator" not in so:
        base = dict(base, sensor={k: v for k, v in sb.items() if k != "estimator"})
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
