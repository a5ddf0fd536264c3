"""Scenario schema: sampling and the master's path (the paper's reference or a weld seam).

Part of the scenario schema (:mod:`dualarm.task.scenario` re-exports every name).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from dualarm.task.schema_base import Pose, PositiveFloat, Vec3, _Model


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
