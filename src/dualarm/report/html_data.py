"""What a run's HTML report shows, read from a result directory (no simulation).

A run directory holds ``metrics.json``, ``scenario.json`` and
``timeseries.csv`` (see README, "Command line").  The arms are rebuilt from
the scenario through the public API (:func:`~dualarm.task.scenario.scenario_from_dict`,
:func:`~dualarm.sim.cell.build_cell`), and their links are drawn from the joint
angles recorded in the time series (:meth:`~dualarm.robot.arm.Arm.link_points`),
so any run directory can be reported without running it again.

Everything here is plain data (numbers, lists, dicts) for
:mod:`dualarm.report.html`; nothing here knows HTML.  Units: positions of the
3D view in metres (world frame); the time plots in mm, deg, m/s and rad/s as
their titles say; times in seconds.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dualarm.errors import ConfigError

#: animation frames per simulated second (a browser plays 30-60 smoothly)
ANIMATION_FPS = 50
#: at most this many animation frames: a longer run gets fewer per second
MAX_FRAMES = 3000
#: the time plots keep every sample up to this many; beyond, a min/max envelope of this many points
MAX_PLOT_POINTS = 20000
#: length of the torch drawn along the tool's approach axis (m)
TORCH_LENGTH_M = 0.08
#: the paper's band on the x error, in paper units (README, "The paper's claims")
PAPER_BAND_UNITS = 0.05

PALETTE = {"dmc": "#1f77b4", "pid": "#ff7f0e"}
EXTRA_COLOURS = ("#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf")


def run_colour(name: str, j: int) -> str:
    """The colour of the j-th controller run: DMC blue, PID orange, others in turn (as in the PNG figures)."""
    if name in PALETTE:
        return PALETTE[name]
    return EXTRA_COLOURS[j % len(EXTRA_COLOURS)]


def _prefix(name: str) -> str:
    from dualarm.report.timeseries import column_prefix

    return column_prefix(name)


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: missing; is {path.parent} a dualarm result directory?", "DIR", prefix=False) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: cannot be read ({exc})", "DIR", prefix=False) from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: not a JSON object", "DIR", prefix=False)
    return data


@dataclass
class RunDir:
    """A run's result directory, read."""

    path: Path
    metrics: dict
    scenario: dict
    series: dict[str, np.ndarray]
    marker: dict = field(default_factory=dict)
    #: faults and supervisor transitions (``events.json``, where the run wrote one): [{t_s, kind, detail, controller}]
    events: list = field(default_factory=list)

    @property
    def controllers(self) -> list[str]:
        return list(self.metrics.get("controllers", {}))

    @property
    def t(self) -> np.ndarray:
        return self.series["t_s"]

    @property
    def is_seam(self) -> bool:
        return self.scenario.get("path", {}).get("kind", "paper") != "paper"

    def column(self, controller: str, name: str) -> np.ndarray | None:
        return self.series.get(f"{_prefix(controller)}_{name}")

    def vector(self, controller: str, what: str) -> np.ndarray | None:
        """(n, 3) task-frame vector ``what`` (ref, actual, command, master) in metres, or None."""
        cols = [self.column(controller, f"{what}_{a}_m") for a in "xyz"]
        return None if any(c is None for c in cols) else np.column_stack(cols)

    def joints(self, controller: str, arm: str) -> np.ndarray | None:
        cols = [self.column(controller, f"q_{arm}_{j}_rad") for j in range(1, 7)]
        return None if any(c is None for c in cols) else np.column_stack(cols)


def read_run_dir(path) -> RunDir:
    """Read ``metrics.json``, ``scenario.json`` and ``timeseries.csv`` of a run directory."""
    from dualarm.outdir import MARKER
    from dualarm.report.timeseries import read_timeseries

    p = Path(path)
    if not p.is_dir():
        raise ConfigError(f"{path}: not a directory", "DIR", prefix=False)
    metrics = _read_json(p / "metrics.json")
    scenario = _read_json(p / "scenario.json")
    ts = p / "timeseries.csv"
    if not ts.is_file():
        raise ConfigError(
            f"{ts}: missing (the run was made with outputs.timeseries = false); the report needs the time series",
            "DIR",
            prefix=False,
        )
    try:
        series = read_timeseries(ts)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{ts}: cannot be read ({exc})", "DIR", prefix=False) from None
    if "t_s" not in series:
        raise ConfigError(f"{ts}: no t_s column", "DIR", prefix=False)
    marker = {}
    if (p / MARKER).is_file():
        try:
            marker = json.loads((p / MARKER).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            marker = {}
    events = []
    if (p / "events.json").is_file():
        try:
            events = json.loads((p / "events.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{p / 'events.json'}: cannot be read ({exc})", "DIR", prefix=False) from None
    return RunDir(p, metrics, scenario, series, marker if isinstance(marker, dict) else {},
                  events if isinstance(events, list) else [])


def build_cell_of(run: RunDir):
    """The cell (arms, frames, plan) rebuilt from ``scenario.json``."""
    from dualarm.sim.cell import build_cell
    from dualarm.task.scenario import scenario_from_dict

    sc = scenario_from_dict(run.scenario, source=str(run.path / "scenario.json"))
    return build_cell(sc)


# --------------------------------------------------------------------------- decimation


def animation_indices(t: np.ndarray, fps: float = ANIMATION_FPS, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Sample indices of the animation's frames: ``fps`` per simulated second, at most ``max_frames``.

    The first and the last sample are always frames; the indices are sorted and distinct.
    """
    t = np.asarray(t, dtype=float)
    n = len(t)
    if n == 0:
        return np.zeros(0, dtype=int)
    duration = float(t[-1] - t[0])
    frames = int(min(max_frames, max(2, math.ceil(duration * fps) + 1)))
    idx = np.unique(np.round(np.linspace(0, n - 1, min(frames, n))).astype(int))
    return idx


def envelope(y: np.ndarray, max_points: int = MAX_PLOT_POINTS) -> np.ndarray:
    """Indices that keep every peak of ``y`` in at most ``max_points`` points.

    Up to ``max_points`` samples every index is kept.  Beyond, the samples are
    cut into ``max_points // 2`` buckets and each keeps its minimum and its
    maximum (in the order they occur; NaN are ignored, an all-NaN bucket keeps
    its first sample, so a gap stays a gap).
    """
    y = np.asarray(y, dtype=float)
    n = len(y)
    if n <= max_points:
        return np.arange(n)
    edges = np.linspace(0, n, max_points // 2 + 1).astype(int)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        seg = y[a:b]
        if b <= a:
            continue
        if np.all(np.isnan(seg)):
            out.append(a)
            continue
        lo, hi = a + int(np.nanargmin(seg)), a + int(np.nanargmax(seg))
        out.extend(sorted({lo, hi}))
    return np.asarray(out, dtype=int)


def rounded(a, digits: int) -> list:
    """A JSON-ready list: rounded to ``digits`` decimals, NaN and inf as None."""
    a = np.round(np.asarray(a, dtype=float), digits)
    out = a.tolist()
    if np.isfinite(a).all():
        return out
    bad = ~np.isfinite(a)

    def clean(v, m):
        if isinstance(v, list):
            return [clean(x, mm) for x, mm in zip(v, m)]
        return None if m else v

    return clean(out, bad.tolist())


# --------------------------------------------------------------------------- the 3D scene


def _finite_rows(a: np.ndarray) -> np.ndarray:
    return np.isfinite(a).all(axis=1)


def scene_data(run: RunDir, cell, frames: np.ndarray) -> dict:
    """Per controller and frame: link points of both arms, the torch and the laser's line of sight (world, m).

    A frame after a run's last sample (it stopped early) repeats that sample.
    Static paths: the master's planned end path (the seam, on a seam), and per
    controller the master's actual end path and the torch's path.
    """
    T_task = np.asarray(cell.T_w_task, dtype=float)
    mount = np.asarray(cell.sensor.mount, dtype=float)

    def world(p):
        return p @ T_task[:3, :3].T + T_task[:3, 3]

    runs = {}
    for name in run.controllers:
        qm, qs = run.joints(name, "master"), run.joints(name, "slave")
        if qm is None or qs is None:
            continue
        ok = _finite_rows(qm) & _finite_rows(qs)
        if not ok.any():
            continue
        last = int(np.flatnonzero(ok)[-1])
        master, slave, torch, laser = [], [], [], []
        for k in frames:
            k = int(min(k, last))
            master.append(np.asarray(cell.master.link_points(qm[k]), dtype=float).ravel())
            slave.append(np.asarray(cell.slave.link_points(qs[k]), dtype=float).ravel())
            T_st = np.asarray(cell.slave.fk(qs[k]), dtype=float)
            tip = T_st[:3, 3]
            torch.append(np.concatenate([tip - TORCH_LENGTH_M * T_st[:3, 2], tip]))
            sensor = (T_st @ mount)[:3, 3]
            T_me = np.asarray(cell.master.fk(qm[k]), dtype=float)
            laser.append(np.concatenate([sensor, T_me[:3, 3]]))
        entry = {
            "master": rounded(np.array(master), 5),
            "slave": rounded(np.array(slave), 5),
            "torch": rounded(np.array(torch), 5),
            "laser": rounded(np.array(laser), 5),
            "last_t": float(run.t[last]),
        }
        paths = {}
        for key, what in (("master_path", "master"), ("torch_path", "actual")):
            v = run.vector(name, what)
            if v is not None:
                v = v[: last + 1]
                idx = envelope(v[:, 0], 4000) if len(v) > 4000 else np.arange(len(v))
                paths[key] = rounded(world(v[idx]).T, 5)
        entry.update(paths)
        runs[name] = entry
    n_plan = len(run.t)
    plan = np.asarray(cell.master_plan[:n_plan, :3, 3], dtype=float)
    step = max(1, len(plan) // 2000)
    arms = [np.asarray(r[k], dtype=float).reshape(-1, 3) for r in runs.values() for k in ("master", "slave", "torch")]
    ends = [plan] + [np.asarray(r[k], dtype=float).T for r in runs.values() for k in ("master_path", "torch_path") if k in r]
    return {
        "t": rounded(run.t[frames], 6),
        "runs": runs,
        "plan": rounded(plan[::step].T, 5),
        "plan_label": "seam" if run.is_seam else "master's planned end path",
        # fixed axes (a cube, equal scales) so that the view does not rescale while the arms move
        "boxes": {"cell": cube(np.vstack(arms + ends), margin=0.08, floor=True),
                  "close-up": cube(np.vstack(ends), margin=0.35, min_half=0.04)},
    }


def cube(points: np.ndarray, margin: float, min_half: float = 0.05, floor: bool = False) -> list[list[float]]:
    """Axis ranges [[x0, x1], [y0, y1], [z0, z1]] (m) of a cube around ``points`` (``margin``: a fraction of its size).

    ``floor``: the cube stands on the lowest point (the arms' bases), nothing drawn under the floor.
    """
    P = np.asarray(points, dtype=float)
    P = P[np.isfinite(P).all(axis=1)]
    lo, hi = P.min(axis=0), P.max(axis=0)
    ctr = 0.5 * (lo + hi)
    half = max(0.5 * float((hi - lo).max()) * (1.0 + margin), min_half)
    box = [[float(c - half), float(c + half)] for c in ctr]
    if floor:
        z0 = float(lo[2]) - 0.02 * half
        box[2] = [z0, z0 + 2 * half]
    return [[round(a, 4), round(b, 4)] for a, b in box]
