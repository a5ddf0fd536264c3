"""Weld-seam geometry, its time law, and the torch's pose relative to the seam.

The master arm holds the workpiece and its end follows a seam; the slave arm
holds the torch, which must keep a fixed pose relative to the current seam
point.  Everything here is a pure function of arrays in SI units (m, rad, s);
only the CSV reader takes degrees, as its column names say.

Seam frame
    At arc length ``s`` (m, ``0 <= s <= length_m``) a seam has a point
    ``p(s)`` (m), a unit tangent ``t(s)`` (direction of travel) and a unit
    surface normal ``n(s)`` orthogonal to ``t(s)``.  The seam frame is the
    right-handed frame ``x = t``, ``y = n x t``, ``z = n`` at ``p(s)``
    (:meth:`Seam.frame`, :func:`seam_poses`).  Where a seam is given a fixed
    ``normal`` vector, ``n(s)`` is that vector with its component along
    ``t(s)`` removed, renormalised (a normal parallel to the tangent is a
    :class:`~dualarm.errors.ConfigError`).

Geometries
    :func:`line_seam`, :func:`arc_seam`, :func:`circle_seam`,
    :func:`spline_seam` (arc-length parameterised cubic spline) and
    :func:`polyline_seam_from_csv` (piecewise linear, or spline-smoothed on
    request; optional per-point roll-pitch-yaw orientation).

Time law
    :func:`time_law` / :func:`time_law_profile`: arc length at each sample
    ``k * period_s`` for a rest-to-rest move with cosine-blended ramps
    (continuous acceleration, bounded jerk).

Torch
    :func:`torch_offset` gives the torch pose in the seam frame from stand-off,
    work angle and travel angle; :func:`torch_poses` applies it to sampled
    seam frames.
"""

from dualarm.task.seams.csvfile import polyline_seam_from_csv
from dualarm.task.seams.geometry import (
    ArcSeam,
    LineSeam,
    PolylineSeam,
    Seam,
    SplineSeam,
    arc_seam,
    circle_seam,
    line_seam,
    spline_seam,
)
from dualarm.task.seams.timing import SeamTiming, time_law, time_law_profile
from dualarm.task.seams.torch import seam_poses, torch_offset, torch_poses

__all__ = [
    "ArcSeam",
    "LineSeam",
    "PolylineSeam",
    "Seam",
    "SeamTiming",
    "SplineSeam",
    "arc_seam",
    "circle_seam",
    "line_seam",
    "polyline_seam_from_csv",
    "seam_poses",
    "spline_seam",
    "time_law",
    "time_law_profile",
    "torch_offset",
    "torch_poses",
]
