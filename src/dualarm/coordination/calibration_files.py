"""Point files and result formats of the coordination calibration.

Point file format (CSV, UTF-8, optional BOM): a header row that contains the
six columns ``x_mb,y_mb,z_mb,x_sb,y_sb,z_sb`` (metres) in any order, then one
touched point per row.  Other columns are refused, naming the column and the
file, except the annotation columns ``label`` and ``note`` (one behaviour for
every CSV file, :mod:`dualarm.csvtable`); blank lines
and lines whose first cell starts with ``#`` are skipped.
Rows are numbered from 1 for the first data row ("row 4" is the fourth point),
which is row index 3 in the arrays and in ``CalibrationResult.outliers``.

The result goes out as a TOML fragment for a scenario
(``[frames.master_base_to_slave_base]``, :func:`result_to_toml`) and as a
JSON-ready dict (:func:`result_to_json`).  Everything is re-exported by
:mod:`dualarm.coordination.calibration`.
"""

from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dualarm.csvtable import read_table
from dualarm.errors import ConfigError

if TYPE_CHECKING:
    from dualarm.coordination.calibration import CalibrationResult

#: the columns a point file must contain (metres)
COLUMNS = ("x_mb", "y_mb", "z_mb", "x_sb", "y_sb", "z_sb")


def _err(message: str, field: str | None = None) -> ConfigError:
    return ConfigError(message, field, prefix=False)


def _as_points(p, name: str) -> np.ndarray:
    try:
        a = np.asarray(p, dtype=float)
    except (TypeError, ValueError):
        raise _err(f"{name}: not an array of numbers", name) from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise _err(f"{name}: expected an (N, 3) array of points, got shape {a.shape}", name)
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        i, j = bad[0]
        raise _err(f"{name}: point {i} ({'xyz'[j]}) is not finite ({a[i, j]})", name)
    return a


# ------------------------------------------------------------------ files
def _atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same directory and os.replace."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise _err(f"{path}: cannot write ({exc.strerror or exc})", "out") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise _err(f"{path}: cannot write ({exc.strerror or exc})", "out") from None
        raise


def read_points_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a point file (see the module docstring) -> ``(p_mb, p_sb)``, each (N, 3) in metres.

    Read by :func:`dualarm.csvtable.read_table`: columns in any order, other
    columns are refused (naming the column and the file).  Raises ConfigError
    with a one-line message naming the file, the data row (1-based, with its
    line number) and the column for: a missing file, an empty file, a missing,
    unknown or repeated column, a missing or non-numeric value, NaN or
    infinity, a row with a different number of values than the header, and
    fewer than 3 points.
    """
    t = read_table(path, required=COLUMNS, field="points")
    p = t.path
    data = t.stack(COLUMNS)
    if data.shape[0] < 3:
        raise _err(f"{p}: {data.shape[0]} point(s), need at least 3 (not on one line)", "points")
    return data[:, :3].copy(), data[:, 3:].copy()


def points_csv_text(p_mb, p_sb) -> str:
    """The CSV text of a point file (full float precision, round-trips exactly)."""
    b = _as_points(p_mb, "p_mb")
    a = _as_points(p_sb, "p_sb")
    if a.shape != b.shape:
        raise _err(f"p_sb and p_mb must have the same shape, got {a.shape} and {b.shape}", "p_mb")
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(COLUMNS)
    for pm, ps in zip(b, a, strict=True):
        w.writerow([repr(float(v)) for v in (*pm, *ps)])
    return out.getvalue()


def write_points_csv(path, p_mb, p_sb) -> None:
    """Write a point file readable by :func:`read_points_csv` (atomically: temp file + os.replace)."""
    _atomic_write_text(path, points_csv_text(p_mb, p_sb))


# ------------------------------------------------------------------ output
def rpy_zyx(R) -> np.ndarray:
    """Roll, pitch, yaw (rad) with ``R = Rz(yaw) Ry(pitch) Rx(roll)``, the convention of
    :func:`dualarm.coordination.frames.transform`, accurate up to and at gimbal lock.

    Pitch comes from atan2 (not asin, which loses half the digits near +-90 deg),
    yaw from the first column, and roll from what is left, ``Ry(p)^T Rz(y)^T R``,
    so ``transform(0, rpy_zyx(R))`` reproduces R to rounding even where yaw and
    roll are not separately determined (there roll absorbs yaw's error).
    """
    R = np.asarray(R, dtype=float)[:3, :3]
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    yaw = math.atan2(R[1, 0], R[0, 0])
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    M = Ry.T @ Rz.T @ R  # ~ Rx(roll)
    roll = math.atan2(M[2, 1] - M[1, 2], M[1, 1] + M[2, 2])
    return np.array([roll, pitch, yaw])


def _rpy_deg(H) -> np.ndarray:
    return np.degrees(rpy_zyx(H))


def _fmt(v: float) -> str:
    """A float for TOML: shortest repr that round-trips, no '-0.0'."""
    v = float(v)
    return repr(0.0 if v == 0 else v)


def result_to_toml(result: CalibrationResult) -> str:
    """A TOML fragment for a scenario: the ``[frames.master_base_to_slave_base]`` table.

    ``xyz_m`` is the translation (m), ``rpy_deg`` roll, pitch, yaw (deg) in the
    convention of :func:`dualarm.coordination.frames.transform`
    (``Rz(yaw) Ry(pitch) Rx(roll)``), so
    ``transform(xyz_m, radians(rpy_deg)) == H_mb_sb``.  Paste it into a scenario
    in place of its ``master_base_to_slave_base`` (or start the fragment's file
    with ``extends = "paper"`` to use it as a scenario of its own).
    """
    xyz = result.translation_m
    ang = _rpy_deg(result.H_mb_sb)
    tu, ru = result.translation_uncertainty_mm, result.rotation_uncertainty_deg
    unc = (
        f"# 1-sigma from {result.n_distinct} distinct points: translation {tu:.3g} mm, rotation {ru:.3g} deg\n"
        if tu is not None and ru is not None
        else "# uncertainties not computed\n"
    )
    warn = "".join(f"# warning: {' '.join(w.splitlines())}\n" for w in result.warnings)
    out = "" if not result.outliers else (
        f"# outliers rejected (data rows, 1-based): {', '.join(str(i + 1) for i in result.outliers)}\n"
    )
    return (
        "# Coordination calibration (dualarm calibrate): master base <- slave base, eq. (2).\n"
        f"# {result.n_inliers} of {result.n_points} rows used ({result.n_distinct} distinct points), "
        f"RMS residual {result.rms_residual_m * 1e3:.3g} mm\n"
        + out
        + unc
        + warn
        + "[frames.master_base_to_slave_base]\n"
        + f"xyz_m = [{', '.join(_fmt(v) for v in xyz)}]\n"
        + f"rpy_deg = [{', '.join(_fmt(v) for v in ang)}]\n"
    )


def result_to_json(result: CalibrationResult) -> dict:
    """The result as a JSON-ready dict (lists and floats; SI units unless a key says otherwise).

    Keys: ``rotation`` (3x3), ``translation_m``, ``rpy_deg``, ``H_mb_sb`` (4x4),
    ``rms_residual_m``, ``residuals_m`` (every point, row order), ``outliers``
    (0-based row indices), ``inliers`` (count), ``points`` (count),
    ``threshold_m``, ``noise_std_m``, ``translation_uncertainty_mm``,
    ``rotation_uncertainty_deg`` (null when not computed), ``method``,
    ``n_bootstrap``, ``warnings``; and about repeats: ``rows`` (= ``points``,
    the row count), ``distinct_points`` (distinct points used),
    ``point_ids`` (every row's distinct point), ``repeat_radius_m``,
    ``point_noise_bound_m`` and ``covariance`` (6x6 of (rotation vector rad,
    translation m), null when not computed).
    """
    cov = result.covariance
    cov = None if cov is None or not np.all(np.isfinite(cov)) else [[float(v) for v in row] for row in cov]
    return {
        "rotation": [[float(v) for v in row] for row in result.rotation],
        "translation_m": [float(v) for v in result.translation_m],
        "rpy_deg": [float(v) for v in _rpy_deg(result.H_mb_sb)],
        "H_mb_sb": [[float(v) for v in row] for row in result.H_mb_sb],
        "rms_residual_m": float(result.rms_residual_m),
        "residuals_m": [float(v) for v in result.residuals_m],
        "outliers": [int(i) for i in result.outliers],
        "inliers": result.n_inliers,
        "points": result.n_points,
        "threshold_m": float(result.threshold_m) if math.isfinite(result.threshold_m) else None,
        "noise_std_m": float(result.noise_std_m),
        "translation_uncertainty_mm": result.translation_uncertainty_mm,
        "rotation_uncertainty_deg": result.rotation_uncertainty_deg,
        "method": result.method,
        "n_bootstrap": result.n_bootstrap,
        "warnings": list(result.warnings),
        "rows": result.n_points,
        "distinct_points": result.n_distinct,
        "point_ids": None if result.point_ids is None else [int(i) for i in result.point_ids],
        "repeat_radius_m": float(result.repeat_radius_m),
        "point_noise_bound_m": float(result.point_noise_bound_m),
        "covariance": cov,
    }


__all__ = [
    "COLUMNS",
    "points_csv_text",
    "read_points_csv",
    "result_to_json",
    "result_to_toml",
    "rpy_zyx",
    "write_points_csv",
]
