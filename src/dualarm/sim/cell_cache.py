"""Built cells and identified step responses, reused per set of cell-defining parameters.

Building a cell (arms, frames, the IK of the master's plan, the reach check)
and identifying the slave's step response are deterministic functions of a
part of the scenario (:func:`cell_key`): the sensor, the controllers'
weights, the PID and the seed (unless the drift uses it) do not enter.  A
:class:`CellCache` keeps the last few; :func:`cell_for` gives the cached cell
with the scenario's own sensor settings and scenario object, which is what
:func:`dualarm.simulate` would have built (the tests hold the two equal bit
for bit).  :func:`dualarm.simulate` and a sweep's workers share the
process's cache :data:`CACHE`; :func:`uncached` switches it off for a while.

The cached cell's arrays are shared between the runs that use it: treat a
result's ``cell`` as read-only.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import threading
from collections import OrderedDict

import numpy as np

#: scenario sections that never reach the built cell (the sensor's settings are set per run)
_NOT_IN_CELL = ("name", "description", "sensor", "pid", "run", "outputs")
#: of [dmc], what the cell and the identification depend on
_DMC_IN_CELL = ("P", "model_length", "identification_step_mm", "identification_step_deg")


def _dump(sc) -> dict:
    return sc.model_dump(mode="json")


def geometry_key(sc) -> str:
    """What decides reach: arms, frames, path, timing, limits, the horizon (no disturbance, no seed)."""
    d = _dump(sc)
    for k in _NOT_IN_CELL + ("seed", "disturbance"):
        d.pop(k, None)
    d["dmc"] = {k: d["dmc"][k] for k in _DMC_IN_CELL}
    return json.dumps(d, sort_keys=True)


def cell_key(sc) -> str:
    """The cell-defining parameters: the geometry, the disturbance, the metrics' transient, and the seed if the drift uses it."""
    d = json.loads(geometry_key(sc))
    d["disturbance"] = _dump(sc)["disturbance"]
    d["transient_s"] = sc.run.transient_s  # the cell carries it (for a seam: the start ramp unless given)
    if sc.disturbance.drift_std_mm > 0:
        d["seed"] = sc.seed
    return json.dumps(d, sort_keys=True)


class CellCache:
    """Built cells and identified models per :func:`cell_key` (least recently used dropped beyond ``size``; 0: none kept)."""

    def __init__(self, size: int = 8):
        self.size = size
        self._cells: OrderedDict[str, tuple] = OrderedDict()
        self._lock = threading.Lock()
        self.builds = 0
        self.hits = 0

    def get(self, sc):
        """(cell built for a scenario with the same key, {outputs: step response})."""
        from dualarm.sim.cell import build_cell

        key = cell_key(sc)
        with self._lock:
            if self.size > 0 and key in self._cells:
                self._cells.move_to_end(key)
                self.hits += 1
                return self._cells[key]
        entry = (build_cell(sc), {})
        with self._lock:
            self.builds += 1
            if self.size > 0:
                self._cells[key] = entry
                while len(self._cells) > self.size:
                    self._cells.popitem(last=False)
        return entry

    def model(self, cell, models: dict, outputs: str) -> np.ndarray:
        """The identified (N, ny, ny) step response of ``cell`` for ``outputs``, identified once and kept in ``models``."""
        from dualarm.sim.identify import identify_step_response

        if outputs not in models:
            d = cell.scenario.dmc
            models[outputs] = identify_step_response(
                cell.slave_plant(), cell.q_slave_home, d.model_length, d.identification_step_mm * 1e-3,
                cell.T_w_task[:3, :3], outputs=outputs, step_rad=math.radians(d.identification_step_deg),
            )
        return models[outputs]


#: the process's cache, shared by simulate() and a sweep's runs
CACHE = CellCache()


def cell_for(sc, cache: CellCache | None = None):
    """The cell of scenario ``sc`` from the cache, with ``sc``'s own sensor and scenario; and its models dict."""
    from dualarm.sim.cell import sensor_config

    cache = CACHE if cache is None else cache
    base, models = cache.get(sc)
    return dataclasses.replace(base, scenario=sc, sensor=sensor_config(sc)), models


@contextlib.contextmanager
def uncached():
    """Inside, :data:`CACHE` keeps nothing: every simulate() builds its cell and identifies its model anew."""
    size = CACHE.size
    CACHE.size = 0
    try:
        yield
    finally:
        CACHE.size = size


__all__ = ["CACHE", "CellCache", "cell_for", "cell_key", "geometry_key", "uncached"]
