"""What a sweep's figures show, computed once for the PNG figures and the HTML report alike.

From the result table (a dict of columns) and the sweep's shape (a
:class:`~dualarm.study.spec.SweepSpec`, or :func:`view_of_summary` of a
``summary.json`` read back): per grid axis and controller the median and the
p5-p95 band of the metric (:func:`curves`), the medians over two grid axes
(:func:`heatmap`), the values of a pure Monte-Carlo (:func:`histogram`), each
with the "no tracking" series where the table has it: the error a slave
following the master's plan only would have (the master's unplanned motion
and any calibration error, which only the laser sees).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

NO_TRACKING = "no tracking (plan only)"
DEFAULT_METRIC = "relative_position_error_mm.rms"
LABELS = {
    "relative_position_error_mm.rms": "torch position error RMS (mm)",
    "relative_position_error_mm.max": "torch position error max (mm)",
    "orientation_error_deg.max": "torch orientation error max (deg)",
    "no_tracking.rms_mm": "no-tracking error RMS (mm)",
    "no_tracking.max_mm": "no-tracking error max (mm)",
    "step_time_us.p99": "step time p99 (us)",
}


@dataclass
class SweepView:
    """The shape of a sweep that its figures need (the attributes of a SweepSpec of the same names)."""

    source: str
    scenario_ref: str
    controllers: list[str]
    runs: int = 1
    grid: dict = field(default_factory=dict)
    random: dict = field(default_factory=dict)
    metric: str = DEFAULT_METRIC
    description: str = ""


def view_of_summary(summary: dict) -> SweepView:
    """The :class:`SweepView` of a ``summary.json`` (as written by :func:`dualarm.study.summary.summarise`)."""
    return SweepView(
        source=str(summary.get("sweep", "sweep")), scenario_ref=str(summary.get("scenario", "")),
        controllers=[str(c) for c in summary.get("controllers", [])], runs=int(summary.get("runs_per_cell", 1)),
        grid=dict(summary.get("grid") or {}), random=dict(summary.get("random") or {}),
        metric=str(summary.get("metric") or DEFAULT_METRIC), description=str(summary.get("description", "")),
    )


def label(metric: str) -> str:
    return LABELS.get(metric, metric)


def twin(metric: str) -> str | None:
    """The no-tracking column that compares with ``metric`` (None if none does)."""
    if metric.startswith("relative_position_error_mm."):
        return "no_tracking.max_mm" if metric.endswith(".max") else "no_tracking.rms_mm"
    return None


def _scalar(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _floats(col) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in col], dtype=float)


@dataclass
class Columns:
    """The table's columns the figures use: the metric, its no-tracking twin, status and controller per row."""

    metric: str
    twin: str | None
    ok: np.ndarray
    ctrl: np.ndarray
    val: np.ndarray
    nt: np.ndarray | None
    first: np.ndarray  # rows of the first controller: the no-tracking error does not depend on the controller


def columns(d: dict, view) -> Columns | None:
    """The :class:`Columns` of the table ``d`` (column name -> list); None when it lacks the metric."""
    metric = view.metric if view.metric in d else DEFAULT_METRIC
    if metric not in d or not d.get("status"):
        return None
    tw = twin(metric)
    tw = tw if tw in d else None
    ctrl = np.array(d["controller"])
    return Columns(
        metric=metric, twin=tw, ok=np.array([s == "ok" for s in d["status"]]), ctrl=ctrl, val=_floats(d[metric]),
        nt=_floats(d[tw]) if tw else None, first=ctrl == view.controllers[0],
    )


def banded(view) -> bool:
    """Whether a grid point holds several runs (else a band would be a line)."""
    return view.runs > 1 or bool(view.random) or len(view.grid) > 1


def curve_axes(view, d: dict) -> list[str]:
    """The grid axes with numeric values (those drawn as curves)."""
    return [k for k in view.grid if all(_scalar(v) for v in view.grid[k]) and k in d]


def _series(view, cols: Columns):
    """(name, row mask, values, is-no-tracking) per controller, and the no-tracking series where there is one."""
    out = [(c, (cols.ctrl == c) & cols.ok, cols.val, False) for c in view.controllers]
    if cols.nt is not None:
        out.append((NO_TRACKING, cols.first & cols.ok, cols.nt, True))
    return out


def _finite(v: np.ndarray) -> np.ndarray:
    return v[np.isfinite(v)]


def curves(view, d: dict, cols: Columns) -> list[dict]:
    """Per numeric grid axis: ``{axis, x, series: [{name, no_tracking, p5, p50, p95}], failed: {controller: n}}``.

    Percentiles of the finite values of the successful runs at each grid
    value (NaN where none); ``failed`` counts the failed rows per controller.
    """
    out = []
    for k in curve_axes(view, d):
        xs = sorted(set(view.grid[k]))
        col = _floats(d[k])
        series = []
        for name, mask, y, is_nt in _series(view, cols):
            p = np.full((3, len(xs)), np.nan)
            for j, x in enumerate(xs):
                v = _finite(y[mask & (col == x)])
                if v.size:
                    p[:, j] = np.percentile(v, [5, 50, 95])
            series.append({"name": name, "no_tracking": is_nt, "p5": p[0], "p50": p[1], "p95": p[2]})
        failed = {c: int(np.sum((cols.ctrl == c) & ~cols.ok)) for c in view.controllers}
        out.append({"axis": k, "x": xs, "series": series, "failed": failed})
    return out


def heatmap(view, d: dict, cols: Columns) -> dict | None:
    """Medians over the two numeric grid axes (None unless there are exactly two).

    ``{x_axis, y_axis, x, y, panels: [{name, z}], vmax}``: ``z[i][j]`` is the
    median at ``y[i]``, ``x[j]`` (NaN where every run failed); ``vmax`` the
    largest median of all panels (one colour scale for all).
    """
    axes = curve_axes(view, d)
    if len(axes) != 2:
        return None
    ka, kb = axes
    xa, xb = sorted(set(view.grid[ka])), sorted(set(view.grid[kb]))
    ca, cb = _floats(d[ka]), _floats(d[kb])
    panels = []
    for name, mask, y, _ in _series(view, cols):
        g = np.full((len(xb), len(xa)), np.nan)
        for i, b in enumerate(xb):
            for j, a in enumerate(xa):
                v = _finite(y[mask & (ca == a) & (cb == b)])
                if v.size:
                    g[i, j] = np.median(v)
        panels.append({"name": name, "z": g})
    finite = [p["z"][np.isfinite(p["z"])] for p in panels]
    vmax = max((float(f.max()) for f in finite if f.size), default=1.0)
    return {"x_axis": ka, "y_axis": kb, "x": xa, "y": xb, "panels": panels, "vmax": vmax}


def histogram(view, d: dict, cols: Columns) -> dict | None:
    """The values of a pure Monte-Carlo (None when the sweep has a grid).

    ``{series: [{name, no_tracking, values, p50, p95}], edges, log, n_ok}``:
    shared bin edges, geometric (``log``) when the distributions are more than
    20x apart (a log axis shows both), else 49 bins from 0.
    """
    if view.grid:
        return None
    series = []
    for name, mask, y, is_nt in _series(view, cols):
        v = _finite(y[mask])
        if v.size:
            p50, p95 = (float(x) for x in np.percentile(v, [50, 95]))
            series.append({"name": name, "no_tracking": is_nt, "values": v, "p50": p50, "p95": p95})
    edges, log = np.linspace(0.0, 1.0, 50), False
    if series:
        allv = np.concatenate([s["values"] for s in series])
        hi = float(allv.max()) * 1.05 or 1.0
        lo = float(allv.min())
        log = lo > 0 and hi / lo > 20
        edges = np.geomspace(lo * 0.9, hi, 60) if log else np.linspace(0.0, hi, 50)
    return {"series": series, "edges": edges, "log": bool(log), "n_ok": int(np.sum(cols.first & cols.ok))}


def clean(x):
    """``x`` with NumPy arrays as lists and every non-finite float as None (for JSON)."""
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if isinstance(x, dict):
        return {k: clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


__all__ = ["NO_TRACKING", "Columns", "SweepView", "banded", "clean", "columns", "curve_axes", "curves", "heatmap",
           "histogram", "label", "twin", "view_of_summary"]
