"""The torch pose relative to the seam frame: stand-off, work angle, travel angle."""

from __future__ import annotations

import math

import numpy as np

from dualarm.errors import ConfigError
from dualarm.task.seams._common import _finite_float
from dualarm.task.seams.geometry import Seam


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def torch_offset(stand_off_m: float, work_angle_rad: float = 0.0, travel_angle_rad: float = 0.0) -> np.ndarray:
    """Pose (4x4, m) of the torch (slave tool) in the seam frame (x = tangent, y = n x t, z = normal n).

    Convention: with both angles zero the torch sits at ``stand_off_m`` along
    +z of the seam frame, its z axis (approach direction) is -n, pointing at
    the seam point, and its x axis is the seam tangent.  The tilt is
    ``R_tilt = Rx(work_angle_rad) @ Ry(travel_angle_rad)`` (seam-frame axes)::

        a      = R_tilt @ [0, 0, 1]          # unit vector seam point -> torch
        origin = stand_off_m * a
        R      = R_tilt @ Rx(pi)             # torch z axis = -a

    so the seam point is on the torch's approach line at distance
    ``stand_off_m`` for any angles, and the angle between the torch axis and
    -n is ``acos(cos(work) cos(travel))``.  The angles are the welding ones:
    the travel angle is exactly the angle between the torch axis and the plane
    orthogonal to the seam (positive: the torch leans forward along +t and
    points back at the weld, i.e. drag / backhand; negative: push /
    forehand); the work angle is exactly the angle of the torch axis,
    projected onto that plane, from the normal (positive: right-hand rotation
    about +t, the torch leans towards -y).  ``stand_off_m`` must be >= 0
    (0: the tool frame is at the seam point), each angle within (-pi/2, pi/2).
    """
    d = _finite_float(stand_off_m, "stand_off_m")
    if d < 0.0:
        raise ConfigError(f"must be >= 0 m, got {d!r}", "stand_off_m")
    alpha = _finite_float(work_angle_rad, "work_angle_rad")
    beta = _finite_float(travel_angle_rad, "travel_angle_rad")
    for name, x in (("work_angle_rad", alpha), ("travel_angle_rad", beta)):
        if not abs(x) < math.pi / 2.0:
            raise ConfigError(f"must be within (-pi/2, pi/2) rad, got {x!r}", name)
    R_tilt = _rx(alpha) @ _ry(beta)
    T = np.eye(4)
    T[:3, :3] = R_tilt @ np.diag([1.0, -1.0, -1.0])  # Rx(pi), exactly
    T[:3, 3] = d * R_tilt[:, 2]
    return T


def seam_poses(seam: Seam, s_samples) -> np.ndarray:
    """Seam frames (K, 4, 4) in task coordinates (m) at arc lengths ``s_samples`` (m, shape (K,))."""
    return seam.frame(np.atleast_1d(np.asarray(s_samples, dtype=float)))


def torch_poses(seam_frames, offset) -> np.ndarray:
    """Torch poses (K, 4, 4) in task coordinates (m): each seam frame (K, 4, 4) composed with ``offset`` (4x4)."""
    F = np.asarray(seam_frames, dtype=float)
    O = np.asarray(offset, dtype=float)
    if O.shape != (4, 4):
        raise ConfigError(f"must be a 4x4 transform, got shape {O.shape}", "offset")
    if F.ndim == 2:
        F = F[None]
    if F.ndim != 3 or F.shape[1:] != (4, 4):
        raise ConfigError(f"must be (K, 4, 4) transforms, got shape {np.shape(seam_frames)}", "seam_frames")
    return F @ O
