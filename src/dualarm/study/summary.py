"""summary.json: per grid cell and controller, count, mean, std, p5/p50/p95 and failures of the main metrics."""

from __future__ import annotations

import math

import numpy as np

#: the metrics summarised (those present in the table)
MAIN_METRICS = (
    "relative_position_error_mm.rms",
    "relative_position_error_mm.max",
    "orientation_error_deg.max",
    "no_tracking.rms_mm",
    "no_tracking.max_mm",
    "tracked_over_no_tracking.rms",
    "axes.x.max_abs_error_after_transient_mm",
    "step_time_us.p99",
    "limits.qp_fallbacks",
)


def stats(values) -> dict:
    """count, mean, std (sample, n-1), p5, p50, p95 of the finite values (None where there are none)."""
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"count": 0, "mean": None, "std": None, "p5": None, "p50": None, "p95": None}
    p5, p50, p95 = (float(x) for x in np.percentile(a, [5, 50, 95]))
    return {
        "count": int(a.size),
        "mean": float(a.mean()),
        "std": float(a.std(ddof=1)) if a.size > 1 else 0.0,
        "p5": p5,
        "p50": p50,
        "p95": p95,
    }


def summarise(table, spec, total_runs: int) -> dict:
    """The summary dict of a result table (pyarrow) for the sweep ``spec``."""
    cols = table.column_names
    d = table.to_pydict() if table.num_rows else {c: [] for c in cols}
    metrics = [m for m in dict.fromkeys((spec.metric,) + MAIN_METRICS) if m in cols]
    cells = spec.cells
    groups: dict[tuple[int, str], list[int]] = {}
    for i in range(table.num_rows):
        groups.setdefault((spec.cell_of(d["run"][i]), d["controller"][i]), []).append(i)
    out_cells = []
    for ci, cell in enumerate(cells):
        for c in spec.controllers:
            idx = groups.get((ci, c), [])
            ok = [i for i in idx if d["status"][i] == "ok"]
            entry = {
                "cell": ci,
                "values": cell,
                "controller": c,
                "runs": len(idx),
                "failures": len(idx) - len(ok),
                "metrics": {m: stats([d[m][i] for i in ok]) for m in metrics},
            }
            out_cells.append(entry)
    finished = len(set(d["run"])) if table.num_rows else 0
    return {
        "sweep": spec.source,
        "scenario": spec.scenario_ref,
        "description": getattr(spec, "description", ""),
        "controllers": spec.controllers,
        "grid": spec.grid,
        "random": {k: v.as_json() for k, v in spec.random.items()},
        "runs_per_cell": spec.runs,
        "total_runs": total_runs,
        "finished_runs": finished,
        "failed_rows": int(sum(1 for s in d["status"] if s != "ok")),
        "metric": spec.metric,
        "units": "columns say their unit (_mm: millimetres, _deg: degrees, _us: microseconds)",
        "cells": out_cells,
    }


__all__ = ["MAIN_METRICS", "stats", "summarise"]
