"""The schema's building blocks: the strict frozen base model, its number types and :class:`Pose`.

Part of the scenario schema (:mod:`dualarm.task.scenario` re-exports every name).
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

PositiveFloat = Annotated[float, Field(gt=0)]
# lists (TOML arrays) of fixed length; strict mode accepts a list, not a tuple
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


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
