"""Arms (the one door to the Robotics Toolbox) and their joint servo dynamics.

``Arm`` and ``DHJoint`` are loaded lazily: importing this package for model
names or servos does not load the toolbox.
"""

from dualarm.robot.models import MODEL_NAMES
from dualarm.robot.servo import JointServo, servo_discretisation

__all__ = ["Arm", "DHJoint", "JointServo", "MODEL_NAMES", "servo_discretisation"]


def __getattr__(name: str):
    if name in ("Arm", "DHJoint"):
        from dualarm.robot import arm

        return getattr(arm, name)
    raise AttributeError(f"module 'dualarm.robot' has no attribute {name!r}")
