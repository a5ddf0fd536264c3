"""Scenario schema: the plant (kinematic servos or rigid-body dynamics) and each arm's dynamics data.

Part of the scenario schema (:mod:`dualarm.task.scenario` re-exports every name).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from dualarm.task.schema_base import PositiveFloat, _Model

Six = Annotated[list[float], Field(min_length=6, max_length=6)]
SixVec3 = Annotated[list[Annotated[list[float], Field(min_length=3, max_length=3)]], Field(min_length=6, max_length=6)]


class DynamicsSpec(_Model):
    """One arm's rigid-body data, replacing the model's (README "The physics plant" says which are estimates).

    Per link (6 values, or 6 rows of 3), SI, joint side; a key left out keeps
    the model's values.
    """

    mass_kg: Six | None = None
    com_m: SixVec3 | None = None
    inertia_kg_m2: SixVec3 | None = None
    armature_kg_m2: Six | None = None
    damping_N_m_s_rad: Six | None = None
    coulomb_N_m: Six | None = None
    torque_limit_N_m: Six | None = None

    @field_validator("mass_kg", "armature_kg_m2", "damping_N_m_s_rad", "coulomb_N_m")
    @classmethod
    def _non_negative(cls, v):
        if v is not None and any(x < 0 for x in v):
            raise ValueError("every value must be >= 0")
        return v

    @field_validator("torque_limit_N_m")
    @classmethod
    def _positive(cls, v):
        if v is not None and any(x <= 0 for x in v):
            raise ValueError("every value must be > 0")
        return v

    @field_validator("inertia_kg_m2")
    @classmethod
    def _moments(cls, v):
        if v is not None and any(x < 0 for row in v for x in row):
            raise ValueError("principal moments must be >= 0")
        return v


class PlantSpec(_Model):
    """What the arms are: ``kinematic`` (the ideal joint servos of ``[servo]``) or ``mujoco`` (rigid-body dynamics under their drives).

    ``period_s`` (default: the control period) makes the simulation
    multi-rate: the controller runs every ``timing.period_s``, both arms'
    plants every ``period_s`` (a whole fraction of it) with the command held
    in between; for ``mujoco`` each plant period is ``substeps`` physics steps.
    """

    kind: Literal["kinematic", "mujoco"] = "kinematic"
    #: the plant's period (s): both arms advance at it, the controller's command held between its samples
    #: (a robot's servo interface); None = timing.period_s; it must divide timing.period_s (see Scenario)
    period_s: PositiveFloat | None = None
    substeps: Annotated[int, Field(ge=1, le=50)] = 2
    integrator: Literal["implicitfast", "Euler", "implicit", "RK4"] = "implicitfast"
    drive: Literal["pd", "computed_torque"] = "pd"
    bandwidth_hz: PositiveFloat | None = None
    damping: PositiveFloat | None = None
    friction: bool = True

    @model_validator(mode="after")
    def _drive(self):
        if self.drive == "computed_torque" and self.integrator == "RK4":
            raise ValueError('drive = "computed_torque" sets the torque every physics step: use integrator "implicitfast", "Euler" or "implicit"')
        return self
