"""Scenario schema: the arms (DH tables, tools, home postures), their servos and the frames between them.

Part of the scenario schema (:mod:`dualarm.task.scenario` re-exports every name).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from dualarm.robot.models import MODEL_NAMES
from dualarm.task.schema_base import Pose, PositiveFloat, _Model
from dualarm.task.schema_plant import DynamicsSpec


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
    #: rigid-body data for the physics plant (``[plant] kind = "mujoco"``)
    dynamics: DynamicsSpec = DynamicsSpec()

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
