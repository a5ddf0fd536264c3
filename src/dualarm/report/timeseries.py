"""Every controller run's per-sample arrays as one CSV file (and back).

One row per sample k = 0..K, one header row.  Columns: ``t_s`` then, for each
controller ``c`` in ``result.runs`` (in order)::

    {c}_ref_{x,y,z}_m        reference (desired slave-tool position), task frame
    {c}_actual_{x,y,z}_m     slave-tool position
    {c}_predicted_{x,y,z}_m  one-step prediction y(k|k-1) (empty cell where none)
    {c}_command_{x,y,z}_m    Cartesian command u(k)
    {c}_master_{x,y,z}_m     master end position
    {c}_q_slave_{1..6}_rad   slave joint angles
    {c}_q_master_{1..6}_rad  master joint angles

Lengths in metres (task frame), angles in radians, numbers as ``%.9g``
(relative round-trip error below 1e-8).  NaN is written as an empty cell and
read back as NaN.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

FLOAT_FORMAT = "%.9g"

_VECTORS = (
    ("ref", "reference"),
    ("actual", "actual"),
    ("predicted", "predicted"),
    ("command", "command"),
    ("master", "master_actual"),
)
_JOINTS = (("q_slave", "q_slave"), ("q_master", "q_master"))


def _columns(result) -> tuple[list[str], list[np.ndarray]]:
    runs = list(result.runs.items())
    if not runs:
        raise ValueError("the result holds no controller run")
    t = np.asarray(runs[0][1].t_s, dtype=float)
    n = len(t)
    names, cols = ["t_s"], [t]
    for c, run in runs:
        if len(run.t_s) != n:
            raise ValueError(f"run {c!r} has {len(run.t_s)} samples, the first run {n}")
        for short, attr in _VECTORS:
            a = np.asarray(getattr(run, attr), dtype=float).reshape(n, 3)
            for i, ax in enumerate("xyz"):
                names.append(f"{c}_{short}_{ax}_m")
                cols.append(a[:, i])
        for short, attr in _JOINTS:
            q = np.asarray(getattr(run, attr), dtype=float)
            q = q.reshape(n, -1)
            for j in range(q.shape[1]):
                names.append(f"{c}_{short}_{j + 1}_rad")
                cols.append(q[:, j])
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


__all__ = ["read_timeseries", "timeseries_columns", "write_timeseries"]
