"""Scenario schema: the controllers' settings (DMC, PID, the slave's limits), the run and its outputs.

Part of the scenario schema (:mod:`dualarm.task.scenario` re-exports every name).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from dualarm.task.schema_base import PositiveFloat, Vec3, _Model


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
    #: DMC's command speed limit (m/s): each move clipped to max_speed_m_s * period_s per axis, the clipped move
    #: applied and predicted (the PID's pid.max_speed_m_s for the DMC); None: unlimited
    max_speed_m_s: PositiveFloat | None = None
    #: QDMC's move blocking: the M moves in blocks of equal moves (lengths, sum M); None: every move free
    qdmc_move_blocks: list[Annotated[int, Field(ge=1)]] | None = None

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
        if self.qdmc_move_blocks is not None and sum(self.qdmc_move_blocks) != self.M:
            raise ValueError(f"qdmc_move_blocks sum to {sum(self.qdmc_move_blocks)}; they must sum to M={self.M}")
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
