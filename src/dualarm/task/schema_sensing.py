"""Scenario schema: the master's disturbance, the laser sensor and its estimator, injected faults and the safety supervisor.

Part of the scenario schema (:mod:`dualarm.task.scenario` re-exports every name).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import AfterValidator, Field, field_validator, model_validator

from dualarm.task.schema_base import Pose, PositiveFloat, Vec3, _Model


def _not_zero(v: list[float]) -> list[float]:
    if math.sqrt(sum(x * x for x in v)) < 1e-12:
        raise ValueError("must not be the zero vector")
    return v


#: a direction or axis: three numbers, not all zero (its length does not matter)
Direction3 = Annotated[Vec3, AfterValidator(_not_zero)]


class VibrationSpec(_Model):
    """One vibration component of the master's end: ``amplitude_mm * sin(2 pi frequency_hz t + phase_deg)`` along ``direction``."""

    frequency_hz: PositiveFloat
    amplitude_mm: Annotated[float, Field(ge=0)]
    direction: Direction3 = [0.0, 0.0, 1.0]
    phase_deg: float = 0.0


class AngularVibrationSpec(_Model):
    """One angular vibration of the master's end: a rotation of ``amplitude_deg * sin(2 pi frequency_hz t + phase_deg)``
    about ``axis`` (in the ``frame``, "world" or "task"), through the end's point, on the left of its orientation."""

    frequency_hz: PositiveFloat
    amplitude_deg: Annotated[float, Field(ge=0, lt=90)]
    axis: Direction3 = [0.0, 0.0, 1.0]
    frame: Literal["world", "task"] = "world"
    phase_deg: float = 0.0


class DisturbanceSpec(_Model):
    """What moves the master's end that its plan does not know (workpiece frame).

    A vibration ``vibration_amplitude_mm * sin(2 pi f t)`` along
    ``vibration_direction``; any number of further components in
    ``[[disturbance.vibrations]]`` (``frequency_hz``, ``amplitude_mm``,
    ``direction``, ``phase_deg``), added to it; and a slow random drift: on
    every axis a first-order (Ornstein-Uhlenbeck) process of stationary
    standard deviation ``drift_std_mm`` and time constant
    ``drift_time_constant_s``, seeded.  The end's orientation vibrates by
    ``[[disturbance.angular_vibrations]]`` (``frequency_hz``,
    ``amplitude_deg``, ``axis``, ``frame``, ``phase_deg``): their rotation
    vectors add up, and the sum turns the end about its own point.
    """

    vibration_amplitude_mm: Annotated[float, Field(ge=0)] = 0.0
    vibration_frequency_hz: PositiveFloat = 2.0
    vibration_direction: Direction3 = [0.0, 0.0, 1.0]
    vibrations: list[VibrationSpec] = []
    angular_vibrations: list[AngularVibrationSpec] = []
    drift_std_mm: Annotated[float, Field(ge=0)] = 0.0
    drift_time_constant_s: PositiveFloat = 2.0


class SensorSpec(_Model):
    """The laser distance sensor on the slave's end, and the estimator of the master's deviation it feeds.

    ``estimator``: "kalman" (the default; a bank of Kalman filters, drift plus a
    vibration whose frequency the bank finds in ``kalman_band_hz``, predicted
    over latency and horizon with its uncertainty and shrunk toward the plan
    where too uncertain: :mod:`dualarm.coordination.kalman`); "polynomial"
    (the fading-memory tracker of ``deviation_filter_hz`` and
    ``deviation_filter_order``); "hold" (the last deviation).  The bank's
    measurement model is ``noise_std_mm``, ``rate_hz`` and ``latency_ms``;
    its process noise ``kalman_drift_psd_mm2_s3`` (the drift's acceleration,
    white, mm^2/s^3) and ``kalman_vibration_psd_mm2_s`` (the vibration's
    amplitude random walk, mm^2/s).  Without ``estimator``, a file that sets
    ``deviation_filter_hz`` > 0 keeps its polynomial tracker.
    ``kalman_orientation`` runs the same bank on the orientation deviation
    (else it is held, as "polynomial" and "hold" do).  With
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
    estimator: Literal["kalman", "polynomial", "hold"] = "kalman"
    #: estimator = "polynomial": the tracker's bandwidth (Hz), > 0
    deviation_filter_hz: Annotated[float, Field(ge=0, validate_default=True)] = 0.0
    #: estimator = "polynomial": 1: deviation and rate; 2: deviation, rate and acceleration
    deviation_filter_order: Annotated[int, Field(ge=1, le=2)] = 1
    #: estimator = "kalman": PSD of the drift's acceleration (mm^2/s^3)
    kalman_drift_psd_mm2_s3: PositiveFloat = 0.001
    #: estimator = "kalman": PSD of the vibration's amplitude random walk (mm^2/s); the default lets an
    #: amplitude wander 0.045 mm in a second, slow enough that the bank's models tell frequencies apart
    #: (see coordination/kalman.py)
    kalman_vibration_psd_mm2_s: PositiveFloat = 0.002
    #: estimator = "kalman": the band (Hz) the bank's model frequencies span, log-spaced
    kalman_band_hz: Annotated[list[PositiveFloat], Field(min_length=2, max_length=2, validate_default=True)] = [0.5, 12.0]
    #: estimator = "kalman": number of models (frequencies) in the bank
    #: (32 log-spaced over 0.5-12 Hz: neighbours 10.8 % apart, a tone at most 5.4 % off a model; 16 models are
    #: 23.6 % apart, and measured on seam-line at 2-3 Hz and 20-50 ms latency they leave about 1.5 x the error)
    kalman_models: Annotated[int, Field(ge=1, le=64)] = 32
    #: estimator = "kalman": shrink the prediction toward the plan where it is uncertain
    kalman_shrink: bool = True
    #: estimator = "kalman": a second bank of the same models on the orientation deviation's rotation vector (its
    #: measurement noise orientation_noise_std_deg, its process noise the two PSDs above read in deg^2 for mm^2);
    #: off: the orientation deviation is held (the last measured). Off by default: it costs a second bank's time
    kalman_orientation: bool = False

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

    @field_validator("kalman_drift_psd_mm2_s3", "kalman_vibration_psd_mm2_s", "kalman_models", "kalman_shrink", "kalman_orientation")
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
    ``hold_decay_ms``); protective_stop (data older than ``max_data_age_ms``,
    or the slave's next joint command must not be sent: its IK failed, the
    manipulability at the target or ``singularity_lookahead_ms`` ahead is
    below ``min_manipulability`` (0: no check), the target or where the
    braked joints would rest is within ``joint_limit_margin_deg`` of a joint
    limit, or the target is farther than ``max_command_lead_ms`` at the
    joints' speed limit: the slave's drives decelerate to rest within their
    acceleration limits; a stop for the command is final); back to tracking
    after ``resume_after_ms`` of good data (``resume = false``: stay stopped).  A frame whose
    innovation exceeds ``gate_sigma`` standard deviations is rejected; the
    standard deviation is the Kalman bank's prediction std (``sensor.estimator
    = "kalman"``), else sqrt(noise^2 + gate_floor_mm^2 + (gate_growth_mm_s x
    data age)^2), in both with the plan's transient added (the master's own
    lag behind its plan, how fast it changes, times the data's age).  ``reacquire_frames`` consecutive rejected frames that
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
    #: the Yoshikawa manipulability the cell's path check also asks for (robot.postures.MIN_MANIPULABILITY)
    min_manipulability: Annotated[float, Field(ge=0)] = 1e-3
    singularity_lookahead_ms: Annotated[float, Field(ge=0)] = 100.0
    joint_limit_margin_deg: Annotated[float, Field(ge=0)] = 1.0
    max_command_lead_ms: PositiveFloat = 100.0
