"""What a worker runs: one run of a sweep (all its controllers), from plain data to plain metric rows.

Tasks travel as plain dicts (the base scenario as JSON, the run's overrides)
and come back as plain dicts: a :class:`~dualarm.sim.result.SimResult` holds
compiled objects and does not pickle, and nothing here depends on which
process runs it.

Each worker process keeps what does not change between runs
(:class:`~dualarm.sim.cell_cache.CellCache`, the process's cache that
:func:`dualarm.simulate` uses too): the built cell (arms, frames, plans,
reach check) and the identified step responses, keyed on the cell-defining
parameters (:func:`~dualarm.sim.cell_cache.cell_key`); the PID tuning is
remembered per identified model by the closed loop itself.  A run whose sensor, controller weights or seed differ
reuses the cell with its own sensor settings (:func:`cell_for`), which gives
the same numbers as :func:`dualarm.simulate` (tested bit for bit).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from dualarm.errors import DualArmError
from dualarm.sim.cell_cache import CACHE as _CACHE  # the cache's names, importable from here as before
from dualarm.sim.cell_cache import CellCache, cell_key, geometry_key
from dualarm.sim.cell_cache import cell_for as _cached_cell


def calibration_offset(cell, xyz_mm, rpy_deg) -> np.ndarray:
    """The master end's apparent displacement (world, m, (K + 1, 3)) when the slave's base is off by a calibration error.

    The slave's base really sits at ``T_w_sb @ D`` (D: ``xyz_mm`` then
    ``rpy_deg`` in the slave base's frame) while the cell believes
    ``T_w_sb``.  Everything the slave measures (its encoders, the laser) is
    relative to its real base, so in the believed world the master's end
    appears moved by ``E = T_w_sb D^-1 T_w_sb^-1``: a constant rigid motion,
    applied here to the master's planned end (the master's servo lag of at
    most a few mm, times E's rotation of about 1e-3 rad, is left out: about
    3 um).  The 0.05-deg-sized tilt E gives the seam frame itself is not
    modelled, only its lever arm on positions.
    """
    from dualarm.coordination.frames import inv, transform

    D = transform(np.asarray(xyz_mm, dtype=float) * 1e-3, np.radians(np.asarray(rpy_deg, dtype=float)))
    T_w_sb = cell.chain.T_w_sb
    E = T_w_sb @ inv(D) @ inv(T_w_sb)
    p = cell.master_plan[: cell.samples + 1, :3, 3] + cell.disturbance_w
    return p @ E[:3, :3].T + E[:3, 3] - p


def cell_for(sc, cache: CellCache | None = None, calibration_error: dict | None = None):
    """The cell of scenario ``sc`` from the cache, with ``sc``'s own sensor and scenario; and its models dict."""
    cell, models = _cached_cell(sc, cache)
    if calibration_error:
        xyz = calibration_error.get("calibration_error.xyz_mm", [0.0, 0.0, 0.0])
        rpy = calibration_error.get("calibration_error.rpy_deg", [0.0, 0.0, 0.0])
        cell = dataclasses.replace(cell, disturbance_w=cell.disturbance_w + calibration_offset(cell, xyz, rpy))
    return cell, models


def simulate_cached(sc, controllers, cache: CellCache | None = None, calibration_error: dict | None = None, engine: str = "auto"):
    """:func:`dualarm.simulate` with the cell and the models from the cache, its runs one after another (a sweep's
    processes are its parallelism); returns the SimResult (never raises on a failed run)."""
    from dualarm.sim.closed_loop import simulate_on, single_thread_blas

    with single_thread_blas():
        return simulate_on(sc, list(controllers), lambda: cell_for(sc, cache, calibration_error), cache or _CACHE, engine,
                           workers=1, raise_failure=False)


def flatten(d: dict, prefix: str = "") -> dict:
    """Nested metric dicts to dotted columns (numbers, strings, booleans; lists and None dropped)."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif isinstance(v, bool) or isinstance(v, str):
            out[key] = v
        elif isinstance(v, int) or (isinstance(v, float) and math.isfinite(v)):
            out[key] = v
    return out


#: per-controller metrics that are not columns (the failure's text is the row's error; no_tracking_mm is the
#: no_tracking.* columns)
_SKIP = ("failure", "outputs", "no_tracking_mm")


def result_rows(result, controllers) -> list[dict]:
    """One row per controller: status, error, warnings and the flattened metrics of a SimResult."""
    m = result.metrics
    rows = []
    for name in controllers:
        cm = {k: v for k, v in m["controllers"][name].items() if k not in _SKIP}
        run = result.runs[name]
        fail = run.failure
        warns = [w for w in m.get("warnings", []) if w.startswith(f"{name}:")]
        row = {
            "controller": name,
            "status": "failed" if fail else "ok",
            "error": fail["error"] if fail else None,
            "warnings": "; ".join(warns) if warns else None,
        }
        row.update(flatten(cm))
        nt = m["controllers"][name].get("no_tracking_mm", {})
        row.update(flatten({"no_tracking": {"rms_mm": nt.get("rms"), "max_mm": nt.get("max")}}))
        row["samples_run"] = int(len(run.t_s) - 1)
        rows.append(row)
    return rows


def _scenario_from(task: dict):
    """The run's scenario: the base (parsed once per worker and fingerprint) with the run's overrides."""
    from dualarm.task.scenario import scenario_from_dict

    fp = task["fingerprint"]
    base = _BASES.get(fp)
    if base is None:
        base = _BASES[fp] = scenario_from_dict(task["base"], "sweep")
    return base.with_overrides(task["overrides"], "sweep")


_BASES: dict = {}


def run_task(task: dict) -> dict:
    """One run: ``{"run", "fingerprint", "base", "overrides", "study", "controllers"}`` -> ``{"run", "rows"}``.

    A run that fails (out of reach, an unreachable command, any error) is
    rows with ``status = "failed"`` and the one-line error, never an
    exception: a failed run is data, not the end of the sweep.
    """
    controllers = task["controllers"]
    try:
        sc = _scenario_from(task)
        result = simulate_cached(sc, controllers, calibration_error=task.get("study") or None)
        rows = result_rows(result, controllers)
    except Exception as exc:  # noqa: BLE001 - recorded in the row (a DualArmError's message, else the type too)
        msg = str(exc) if isinstance(exc, DualArmError) else f"{type(exc).__name__}: {exc}"
        msg = " ".join(msg.splitlines())
        rows = [{"controller": c, "status": "failed", "error": msg, "warnings": None} for c in controllers]
    return {"run": task["run"], "rows": rows}


def warm() -> str:
    """Compile (or load from numba's cache) every kernel a run uses: a tiny paper run with DMC and PID."""
    from dualarm.task.scenario import load_scenario

    sc = load_scenario("paper").with_overrides(
        {"timing.samples": 60, "dmc.P": 10, "dmc.M": 5, "dmc.model_length": 40, "run.transient_s": 0.01}
    )
    simulate_cached(sc, ["dmc", "pid"], cache=CellCache(1))
    return "warm"


__all__ = ["CellCache", "calibration_offset", "cell_for", "cell_key", "geometry_key", "result_rows", "run_task",
           "simulate_cached", "warm"]
