"""Every controller run's per-sample arrays as one CSV file (and back).

One row per sample k = 0..K, one header row.  Columns: ``t_s``; on a seam
``arc_length_mm`` (the distance along the seam of the point being welded at
sample k, from the seam's time law; absent on the paper path, which has no
seam); then, for each controller ``c`` in ``result.runs`` (in order; ``c`` is
the run's name with every character other than a letter, digit or ``_``
replaced by ``_``, e.g. ``qdmc:pose`` -> ``qdmc_pose``)::

    {c}_ref_{x,y,z}_m            reference (desired slave-tool position), task frame
    {c}_actual_{x,y,z}_m         slave-tool position
    {c}_predicted_{x,y,z}_m      one-step prediction y(k|k-1) (empty cell where none)
    {c}_command_{x,y,z}_m        Cartesian command u(k)
    {c}_master_{x,y,z}_m         master end position
    {c}_q_slave_{1..6}_rad       slave joint angles
    {c}_q_master_{1..6}_rad      master joint angles
    {c}_seam_error_mm            seams only: torch-to-seam error |ref - actual|, the distance (mm)
                                 of the torch from where the seam wants it (stand-off and
                                 angles included, on the master's actual workpiece)
    {c}_orientation_error_deg    angle (deg) between the torch and its desired orientation
    {c}_rot_desired_{x,y,z}_deg  desired torch orientation, as a rotation vector (deg)
    {c}_rot_actual_{x,y,z}_deg   torch orientation, as a rotation vector (deg)
    {c}_tau_slave_{1..6}_N_m     physics plant only: the slave's joint torques (N m; N for a
                                 prismatic joint) at the end of each period, drive + gravity
                                 compensation, clamped to the limits
    {c}_tau_master_{1..6}_N_m    physics plant only: the master's joint torques

The rotation vectors are those the pose controllers track: the rotation
(axis times angle, in degrees, axes of the task frame) that takes the torch
from its home orientation (the slave's start, sample 0) to the orientation
of sample k, ``R_task^T log(R R_home^T)``.  The orientation columns are
written for every run that recorded the torch's orientation (all runs of
:func:`dualarm.simulate`, position-only controllers too: they command the
desired orientation open loop).

A run that stopped early (see ``ControllerRun.failure``) has empty cells
after its last sample.  Lengths in metres (task frame) unless the name ends
in ``_mm``, angles in radians unless it ends in ``_deg``; numbers as
``%.9g`` (relative round-trip error below 1e-8).  NaN is written as an empty
cell and read back as NaN.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from dualarm.coordination.frames import log_so3

FLOAT_FORMAT = "%.9g"

_VECTORS = (
    ("ref", "reference"),
    ("actual", "actual"),
    ("predicted", "predicted"),
    ("command", "command"),
    ("master", "master_actual"),
)
_JOINTS = (("q_slave", "q_slave"), ("q_master", "q_master"))
_UNSAFE = re.compile(r"[^0-9A-Za-z_]")


def column_prefix(name: str) -> str:
    """The CSV column prefix of a run named ``name``: ``qdmc:pose`` -> ``qdmc_pose``."""
    return _UNSAFE.sub("_", str(name))


def _pad(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` (rows first) padded with NaN rows to ``n`` rows."""
    a = np.asarray(a, dtype=float)
    if len(a) >= n:
        return a[:n]
    out = np.full((n,) + a.shape[1:], np.nan)
    out[: len(a)] = a
    return out


def rotation_vectors_deg(R_world: np.ndarray, R_home: np.ndarray, R_task: np.ndarray) -> np.ndarray:
    """Rotation vectors (deg, task-frame axes) of orientations ``R_world`` (n, 3, 3) from ``R_home``."""
    R = np.asarray(R_world, dtype=float) @ np.asarray(R_home, dtype=float).T
    return np.degrees(log_so3(R) @ np.asarray(R_task, dtype=float))


def _columns(result) -> tuple[list[str], list[np.ndarray]]:
    runs = list(result.runs.items())
    if not runs:
        raise ValueError("the result holds no controller run")
    prefixes = [column_prefix(c) for c, _ in runs]
    if len(set(prefixes)) != len(prefixes):
        raise ValueError(f"controller names {[c for c, _ in runs]} give clashing CSV columns {prefixes}")
    longest = max((r for _, r in runs), key=lambda r: len(r.t_s))
    t = np.asarray(longest.t_s, dtype=float)
    n = len(t)
    names, cols = ["t_s"], [t]
    cell = getattr(result, "cell", None)
    s_m = getattr(cell, "seam_s_m", None)
    seam = s_m is not None
    if seam:
        names.append("arc_length_mm")
        cols.append(_pad(np.asarray(s_m, dtype=float) * 1e3, n))
    R_home = getattr(cell, "R_home", None)
    T_w_task = getattr(cell, "T_w_task", None)
    for (c, run), pre in zip(runs, prefixes):
        m = len(run.t_s)
        for short, attr in _VECTORS:
            a = _pad(np.asarray(getattr(run, attr), dtype=float).reshape(m, 3), n)
            for i, ax in enumerate("xyz"):
                names.append(f"{pre}_{short}_{ax}_m")
                cols.append(a[:, i])
        for short, attr in _JOINTS:
            q = _pad(np.asarray(getattr(run, attr), dtype=float).reshape(m, -1), n)
            for j in range(q.shape[1]):
                names.append(f"{pre}_{short}_{j + 1}_rad")
                cols.append(q[:, j])
        if seam:
            e = np.linalg.norm(np.asarray(run.reference, dtype=float) - np.asarray(run.actual, dtype=float), axis=1)
            names.append(f"{pre}_seam_error_mm")
            cols.append(_pad(e * 1e3, n))
        oe = getattr(run, "orientation_error_rad", None)
        if oe is not None:
            names.append(f"{pre}_orientation_error_deg")
            cols.append(_pad(np.degrees(np.asarray(oe, dtype=float)), n))
        Ra, Rd = getattr(run, "R_actual", None), getattr(run, "R_desired", None)
        if Ra is not None and Rd is not None and R_home is not None and T_w_task is not None:
            R_task = np.asarray(T_w_task, dtype=float)[:3, :3]
            for what, Rs in (("desired", Rd), ("actual", Ra)):
                rv = _pad(rotation_vectors_deg(Rs, R_home, R_task), n)
                for i, ax in enumerate("xyz"):
                    names.append(f"{pre}_rot_{what}_{ax}_deg")
                    cols.append(rv[:, i])
        for short, attr in (("tau_slave", "torque_slave"), ("tau_master", "torque_master")):
            tau = getattr(run, attr, None)
            if tau is not None:
                tau = _pad(np.asarray(tau, dtype=float).reshape(m, -1), n)
                for j in range(tau.shape[1]):
                    names.append(f"{pre}_{short}_{j + 1}_N_m")
                    cols.append(tau[:, j])
    return names, cols


def timeseries_columns(result) -> list[str]:
    """The header of the CSV :func:`write_timeseries` writes for ``result``."""
    return _columns(result)[0]


def write_timeseries(result, path) -> Path:
    """Write all runs of ``result`` to one CSV at ``path``; returns the path."""
    names, cols = _columns(result)
    data = np.column_stack(cols)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = FLOAT_FORMAT
    lines = [",".join(names)]
    for row in data.tolist():
        lines.append(",".join("" if v != v else fmt % v for v in row))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def read_timeseries(path) -> dict[str, np.ndarray]:
    """Read a CSV written by :func:`write_timeseries`: column name -> (K+1,) float array.

    Empty cells come back as NaN.  Columns keep the file's order.
    """
    text = Path(path).read_text(encoding="utf-8").splitlines()
    if not text:
        raise ValueError(f"{path}: empty file")
    names = [h.strip() for h in text[0].split(",")]
    rows = [ln for ln in text[1:] if ln.strip()]
    data = np.full((len(rows), len(names)), np.nan)
    for r, ln in enumerate(rows):
        cells = ln.split(",")
        if len(cells) != len(names):
            raise ValueError(f"{path}: row {r + 2} has {len(cells)} cells, the header {len(names)}")
        data[r] = [float(x) if x.strip() else np.nan for x in cells]
    return {nm: data[:, i].copy() for i, nm in enumerate(names)}


__all__ = ["column_prefix", "read_timeseries", "rotation_vectors_deg", "timeseries_columns", "write_timeseries"]
