"""The physics plant: both arms as rigid-body dynamics in MuJoCo, built from their DH tables.

:mod:`dualarm.plant.mjcf` writes an arm's MJCF (and compiles it);
:mod:`dualarm.plant.physics` runs one arm under its joint drives
(:class:`PhysicsArm`, the joint servo's interface); the closed loop's
physics stage, both arms of a cell, is :class:`dualarm.sim.physics_stage.CellPhysics`.
:mod:`dualarm.plant._mj_kernel` is the one compiled period of an arm (MuJoCo's
C library called from numba) that both use.  The kinematic plant (ideal
joint servos) is :mod:`dualarm.sim.plant` with :mod:`dualarm.robot.servo`.
"""

__all__ = ["PhysicsArm"]


def __getattr__(name: str):
    if name == "PhysicsArm":
        from dualarm.plant.physics import PhysicsArm

        return PhysicsArm
    raise AttributeError(f"module 'dualarm.plant' has no attribute {name!r}")
