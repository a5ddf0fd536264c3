"""Coordination: the transform chain, the laser sensor and the master-end estimate."""

from dualarm.coordination.estimator import MasterEndEstimator
from dualarm.coordination.frames import FrameChain, inv, is_rigid, rotation_error, rpy, transform
from dualarm.coordination.sensor import LaserSensor, Measurement, SensorConfig

__all__ = [
    "FrameChain",
    "LaserSensor",
    "MasterEndEstimator",
    "Measurement",
    "SensorConfig",
    "inv",
    "is_rigid",
    "rotation_error",
    "rpy",
    "transform",
]
