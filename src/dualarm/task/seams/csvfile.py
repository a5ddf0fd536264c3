"""A seam from a CSV file of points (m), optionally with a roll-pitch-yaw orientation per point (deg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dualarm.csvtable import read_table
from dualarm.errors import ConfigError
from dualarm.task.seams._common import _EPS_M, _MIN_NORMAL_SIN, _frozen, _unit3
from dualarm.task.seams.geometry import (
    PolylineSeam,
    Seam,
    _ConstNormal,
    _slerp_normals,
    _SlerpNormal,
    _spline,
)

_XYZ = ("x", "y", "z")
_RPY = ("roll", "pitch", "yaw")


def polyline_seam_from_csv(path, frame=None, *, normal=(0.0, 0.0, 1.0), smooth: bool = False) -> Seam:
    """Seam through the points of a CSV file (m), piecewise linear, or a spline when ``smooth``.

    The file has a header row naming the columns ``x,y,z`` (metres) and
    optionally all three of ``roll,pitch,yaw`` (degrees, the convention of
    :func:`dualarm.coordination.frames.transform`: R = Rz(yaw) Ry(pitch)
    Rx(roll)); column order is free, names are case-insensitive, other
    columns are errors (nothing is silently ignored); blank lines and ``#``
    rows are skipped (:func:`dualarm.csvtable.read_table`).
    Without rpy the surface normal is ``normal``; with rpy the orientation of
    each row is interpolated over arc length with :class:`~scipy.spatial.
    transform.Slerp` and its z axis, made orthogonal to the tangent, is the
    surface normal (the seam x axis always follows the path tangent, so the
    orientation contributes the roll about the tangent).

    ``frame`` (optional 4x4 rigid transform, task <- CSV) maps points,
    orientations and ``normal`` (which is given in the CSV frame) to task
    coordinates.  ``smooth=False`` gives a :class:`PolylineSeam`,
    ``smooth=True`` a :class:`SplineSeam` through the same points.

    Errors are :class:`~dualarm.errors.ConfigError` with a one-line message
    naming the file and, for a bad value, the 1-based data row (the first row
    after the header is data row 1; the file line is given too) and column:
    unreadable or empty file, missing/unknown/duplicate column, a row with the
    wrong number of fields, a non-number, NaN or inf, fewer than 2 data rows,
    a row repeating the previous point, zero total length, a normal parallel
    to a segment.
    """
    where = str(Path(path))
    try:
        t = read_table(path, required=_XYZ, optional=_RPY, together=(_RPY,), field=where)
    except ConfigError as exc:  # the seam's errors name the file as their field
        raise ConfigError(str(exc), where, prefix=False) from None
    has_rpy = t.has("roll")
    values = t.stack(_XYZ + (_RPY if has_rpy else ()))
    rows = [(t.header_line, None)] + [(line, None) for line in t.lines]  # rows[i][0]: file line of data row i
    if values.shape[0] < 2:
        raise ConfigError(f"needs at least 2 data rows (points), found {values.shape[0]}", where)

    P = values[:, :3]
    if float(np.max(np.linalg.norm(P - P[0], axis=1))) < _EPS_M:
        raise ConfigError("all points are equal: zero total length", where)
    chord = np.linalg.norm(np.diff(P, axis=0), axis=1)
    rep = np.flatnonzero(chord < _EPS_M)
    if rep.size:
        k = int(rep[0]) + 1  # 0-based index of the repeating data row
        raise ConfigError(f"data row {k + 1} (line {rows[k + 1][0]}): repeats the previous point", where)

    R = Rotation.from_euler("ZYX", values[:, [5, 4, 3]], degrees=True) if has_rpy else None
    nz = _unit3(normal, "normal")
    if frame is not None:
        F = np.asarray(frame, dtype=float)
        if F.shape != (4, 4) or not np.all(np.isfinite(F)):
            raise ConfigError(f"must be a finite 4x4 transform, got shape {F.shape}", "frame")
        Rf = F[:3, :3]
        if not (np.allclose(Rf.T @ Rf, np.eye(3), atol=1e-9) and abs(np.linalg.det(Rf) - 1.0) < 1e-9
                and np.allclose(F[3], [0, 0, 0, 1], atol=1e-9)):
            raise ConfigError("must be a rigid transform (orthonormal rotation, last row 0 0 0 1)", "frame")
        P = P @ Rf.T + F[:3, 3]
        nz = Rf @ nz
        if R is not None:
            R = Rotation.from_matrix(Rf) * R

    if smooth:
        return _spline(P, where, nz, R, where)

    knot_s = np.concatenate([[0.0], np.cumsum(chord)])
    if R is None:
        seg_t = np.diff(P, axis=0) / chord[:, None]
        sin = np.linalg.norm(np.cross(seg_t, nz), axis=1)
        bad = np.flatnonzero(sin < _MIN_NORMAL_SIN)
        if bad.size:
            raise ConfigError(
                f"normal {nz.tolist()} is parallel to the segment ending at data row {int(bad[0]) + 2}", where
            )
        normals: _ConstNormal | _SlerpNormal = _ConstNormal(_frozen(nz))
    else:
        normals = _slerp_normals(knot_s, R)
        _check_slerp_normals(normals, knot_s, P, chord, rows, where)
    return PolylineSeam(length_m=float(knot_s[-1]), points_m=_frozen(P), knot_s_m=_frozen(knot_s), normals=normals)


def _check_slerp_normals(normals: _SlerpNormal, knot_s, P, chord, rows, where: str) -> None:
    """ConfigError if an orientation's z axis is (nearly) along a segment anywhere on it (checked at 17 points each)."""
    frac = np.linspace(0.0, 1.0, 17)
    for i in range(len(chord)):
        s = knot_s[i] + frac * chord[i]
        z = normals.z_axes(s)
        t = (P[i + 1] - P[i]) / chord[i]
        if float(np.min(np.linalg.norm(np.cross(z, t), axis=1))) < _MIN_NORMAL_SIN:
            raise ConfigError(
                f"data rows {i + 1}-{i + 2} (lines {rows[i + 1][0]}-{rows[i + 2][0]}): the orientation's z axis "
                "(surface normal) is parallel to the segment",
                where,
            )
