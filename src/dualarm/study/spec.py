"""The sweep file (TOML): which scenario, which values, how many runs; parsed and validated whole.

```toml
scenario = "seam-line"            # a preset or a path, relative to this file
controllers = ["dmc", "pid"]      # optional; default: the scenario's
runs = 5                          # Monte-Carlo repetitions per grid cell (default 1)
seed = 1                          # master seed (default 0)
metric = "relative_position_error_mm.rms"   # the figures' metric (default)

[set]                             # fixed overrides of every run
"timing.dwell_s" = 0.1

[grid]                            # the full cartesian product of these values
"sensor.latency_ms" = [0, 5, 10, 20, 50]

[random]                          # drawn anew for every run
"sensor.noise_std_mm" = { uniform = [0.01, 0.05] }
"dmc.R" = { loguniform = [1.0, 10.0] }
"dmc.Q" = { normal = { mean = 1.0, std = 0.1 } }
"pid.max_speed_m_s" = { choice = [0.5, 1.0] }
"calibration_error.xyz_mm" = { normal_std = 0.2 }  # added to the nominal value, per component
```

Keys are the scenario's dotted keys, plus two of the study's own:
``calibration_error.xyz_mm`` and ``calibration_error.rpy_deg`` (3 values each,
nominal zero): the slave's base is really where the cell believes it is,
moved by this much (translation in mm, then roll-pitch-yaw in deg, in the
slave base's frame).  The cell keeps what it believes; the laser sees the
truth (see :func:`dualarm.study.worker.calibration_offset`).  Perturbing
``frames.master_base_to_slave_base`` itself moves the slave, and the cell
knows where it went.

Every run's scenario is built through the same validation as a scenario
file before anything runs (:func:`SweepSpec.validate`): a bad key, a value
the schema refuses, or a grid cell out of reach is one
:class:`~dualarm.errors.ConfigError` naming the axis and the value.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from dualarm.errors import ConfigError
from dualarm.study.seeds import draw_rng, run_seed
from dualarm.task.overrides import get_dotted

#: keys of the study itself (not of the scenario): name -> number of components
STUDY_KEYS = {"calibration_error.xyz_mm": 3, "calibration_error.rpy_deg": 3}
TOP_KEYS = ("scenario", "description", "controllers", "runs", "seed", "metric", "set", "grid", "random")
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "normal_std", "choice")
DEFAULT_METRIC = "relative_position_error_mm.rms"


def _err(source: str, where: str, msg: str) -> ConfigError:
    return ConfigError(f"{source}: {where}: {msg}", where, prefix=False)


def _num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class Distribution:
    """One ``[random]`` entry: ``kind`` in :data:`DISTRIBUTIONS` and its parameters."""

    kind: str
    params: tuple

    def draw(self, rng, nominal):
        """One value: a float, one of the choices, or (normal_std) the nominal plus N(0, std) per component."""
        k, p = self.kind, self.params
        if k == "uniform":
            return float(rng.uniform(p[0], p[1]))
        if k == "loguniform":
            return float(math.exp(rng.uniform(math.log(p[0]), math.log(p[1]))))
        if k == "normal":
            return float(rng.normal(p[0], p[1]))
        if k == "choice":
            return p[int(rng.integers(len(p)))]
        if isinstance(nominal, list):
            return [float(v + rng.normal(0.0, p[0])) for v in nominal]
        return float(nominal + rng.normal(0.0, p[0]))

    def as_json(self):
        return {self.kind: list(self.params)}


def _distribution(source: str, key: str, spec) -> Distribution:
    where = f"random {key}"
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise _err(source, where, f"must be one table of {', '.join(DISTRIBUTIONS)}, e.g. {{ uniform = [0.01, 0.05] }}")
    kind, v = next(iter(spec.items()))
    if kind in ("uniform", "loguniform"):
        if not (isinstance(v, list) and len(v) == 2 and all(map(_num, v)) and v[0] < v[1]):
            raise _err(source, where, f"{kind} needs [low, high] with low < high, got {v!r}")
        if kind == "loguniform" and v[0] <= 0:
            raise _err(source, where, f"loguniform needs low > 0, got {v!r}")
        return Distribution(kind, (float(v[0]), float(v[1])))
    if kind == "normal":
        if not (isinstance(v, dict) and set(v) == {"mean", "std"} and _num(v["mean"]) and _num(v["std"]) and v["std"] >= 0):
            raise _err(source, where, f"normal needs {{ mean = ..., std = ... }} with std >= 0, got {v!r}")
        return Distribution(kind, (float(v["mean"]), float(v["std"])))
    if kind == "normal_std":
        if not (_num(v) and v >= 0):
            raise _err(source, where, f"normal_std needs a number >= 0 (the std added to the nominal value), got {v!r}")
        return Distribution(kind, (float(v),))
    if not (isinstance(v, list) and v):
        raise _err(source, where, f"choice needs a non-empty list, got {v!r}")
    return Distribution(kind, tuple(v))


@dataclass
class SweepSpec:
    """A parsed sweep: the base scenario and what varies (see the module's docstring)."""

    source: str
    scenario_ref: str
    base: object  # the validated base Scenario (with [set] applied)
    controllers: list[str]
    runs: int = 1
    seed: int = 0
    grid: dict = field(default_factory=dict)
    random: dict = field(default_factory=dict)
    fixed: dict = field(default_factory=dict)
    metric: str = DEFAULT_METRIC
    description: str = ""

    # ------------------------------------------------------------ structure
    @property
    def cells(self) -> list[dict]:
        """The grid's cells in file order (the last axis fastest); one empty cell without a grid."""
        keys = list(self.grid)
        return [dict(zip(keys, vals)) for vals in itertools.product(*(self.grid[k] for k in keys))]

    @property
    def n_runs(self) -> int:
        return len(self.cells) * self.runs

    @property
    def varied_keys(self) -> list[str]:
        return list(self.grid) + [k for k in self.random if k not in self.grid]

    def cell_of(self, run: int) -> int:
        return run // self.runs

    def run_values(self, run: int) -> tuple[dict, dict]:
        """(scenario overrides, study values) of run ``run``: its grid cell, its draws and its seed."""
        if not 0 <= run < self.n_runs:
            raise IndexError(run)
        cell = self.cells[self.cell_of(run)]
        over = {k: v for k, v in cell.items() if k not in STUDY_KEYS}
        study = {k: v for k, v in cell.items() if k in STUDY_KEYS}
        grid_over = dict(over)
        rng = draw_rng(self.seed, run)
        nominal_sc = None
        for key, dist in self.random.items():
            if key in STUDY_KEYS:
                nominal = study.get(key, [0.0] * STUDY_KEYS[key])
            else:
                nominal = over.get(key)
                if nominal is None and dist.kind == "normal_std":
                    if nominal_sc is None:
                        nominal_sc = self._nominal(self.cell_of(run), grid_over)
                    try:
                        nominal = get_dotted(nominal_sc, key)
                    except KeyError:
                        raise _err(self.source, f"random {key}", "unknown key") from None
                    if nominal is None or not (_num(nominal) or (isinstance(nominal, list) and all(map(_num, nominal)))):
                        raise _err(
                            self.source, f"random {key}",
                            f"normal_std needs a numeric nominal value, and the scenario's is {nominal!r}"
                            + (" (placed automatically: perturb calibration_error.xyz_mm / rpy_deg instead)" if nominal is None else ""),
                        )
            value = dist.draw(rng, nominal)
            (study if key in STUDY_KEYS else over)[key] = value
        over["seed"] = run_seed(self.seed, run)
        return over, study

    def _nominal(self, cell: int, over: dict) -> dict:
        """The scenario of grid cell ``cell`` (``over``: its grid values) as a dict: the nominal values that
        ``normal_std`` perturbs, built once per cell (not once per run)."""
        cache = self.__dict__.setdefault("_nominal_dumps", {})
        if cell not in cache:
            cache[cell] = self.base.with_overrides(over, self.source).model_dump()
        return cache[cell]

    def scenario(self, run: int):
        over, _ = self.run_values(run)
        return self.base.with_overrides(over, self.source)

    # ------------------------------------------------------------ identity
    def fingerprint(self) -> str:
        """SHA-256 of what decides the numbers: the base scenario, controllers, runs, seed and every axis."""
        doc = {
            "scenario": self.base.model_dump(mode="json"),
            "controllers": self.controllers,
            "runs": self.runs,
            "seed": self.seed,
            "grid": self.grid,
            "random": {k: d.as_json() for k, d in self.random.items()},
        }
        return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()

    # ------------------------------------------------------------ validation
    def _blame(self, exc: ConfigError, values: dict) -> str:
        """The axis (and its value) that a scenario error is about, else every varied value."""
        fld = exc.field or ""
        for key, v in values.items():
            if key == fld or fld.startswith(key + ".") or key.startswith(fld + "."):
                kind = "grid" if key in self.grid else "random"
                return f"{kind} {key} = {json.dumps(v)}"
        return ", ".join(f"{k} = {json.dumps(v)}" for k, v in values.items()) or "the base scenario"

    def validate(self, reach: bool = True) -> None:
        """Build every run's scenario through the schema; with ``reach``, build every distinct grid cell once.

        Raises a :class:`ConfigError` naming the axis and the value.
        """
        from dualarm.study.worker import geometry_key

        geometries: dict[str, tuple[object, dict]] = {}
        for run in range(self.n_runs):
            over, study = self.run_values(run)
            values = {k: v for k, v in {**over, **study}.items() if k != "seed"}
            try:
                sc = self.base.with_overrides(over, "scenario")
            except ConfigError as exc:
                msg = str(exc).removeprefix("scenario: ")
                raise ConfigError(f"{self.source}: {self._blame(exc, values)}: {msg}", exc.field, prefix=False) from None
            if reach and run % self.runs == 0:  # one check per grid cell (random draws are checked by their run)
                geometries.setdefault(geometry_key(sc), (sc, {k: v for k, v in values.items() if k in self.grid}))
        if not reach:
            return
        from dualarm.sim.cell import build_cell

        for sc, values in geometries.values():
            try:
                build_cell(sc)
            except ConfigError as exc:
                where = ", ".join(f"grid {k} = {json.dumps(v)}" for k, v in values.items()) or "the base scenario"
                raise ConfigError(f"{self.source}: {where}: {exc}", exc.field, prefix=False) from None


def _check_key(source: str, table: str, key: str, base_dump: dict) -> None:
    if key in STUDY_KEYS:
        return
    if key.startswith("calibration_error."):
        raise _err(source, f"{table} {key}", f"unknown key; the study's own keys are {', '.join(STUDY_KEYS)}")
    if key == "seed":
        raise _err(source, f"{table} {key}", "every run's seed comes from the sweep's seed and the run's index; set seed at the top")


def load_sweep(path_or_text, base_dir: Path | None = None, source: str | None = None) -> SweepSpec:
    """Parse and check a sweep file (a path, or a dict already read from TOML) into a :class:`SweepSpec`.

    Checks the file's own structure and that the scenario loads; call
    :meth:`SweepSpec.validate` to build every run's scenario.
    """
    from dualarm.task.scenario import load_scenario

    if isinstance(path_or_text, dict):
        data = path_or_text
        source = source or "sweep"
        base_dir = base_dir or Path.cwd()
    else:
        p = Path(path_or_text)
        source = source or str(p)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ConfigError(f"{p}: no such file", "sweep", prefix=False) from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{p}: cannot read ({type(exc).__name__}: {exc})", "sweep", prefix=False) from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{p}: not valid TOML: {exc}", "sweep", prefix=False) from None
        base_dir = p.parent
    for k in data:
        if k not in TOP_KEYS:
            raise _err(source, k, f"unknown key; a sweep file has {', '.join(TOP_KEYS)}")
    ref = data.get("scenario")
    if not isinstance(ref, str) or not ref:
        raise _err(source, "scenario", "needs a preset name or a scenario file path")
    looks_like_path = ref.endswith(".toml") or "/" in ref or "\\" in ref
    target = str((base_dir / ref)) if looks_like_path and not Path(ref).is_absolute() else ref
    try:
        base = load_scenario(target)
    except ConfigError as exc:
        raise _err(source, "scenario", str(exc)) from None
    runs, seed = data.get("runs", 1), data.get("seed", 0)
    if not (isinstance(runs, int) and not isinstance(runs, bool) and runs >= 1):
        raise _err(source, "runs", f"must be an integer >= 1, got {runs!r}")
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise _err(source, "seed", f"must be an integer >= 0, got {seed!r}")
    metric = data.get("metric", DEFAULT_METRIC)
    if not isinstance(metric, str):
        raise _err(source, "metric", f"must be a metric column name such as {DEFAULT_METRIC!r}")
    tables = {}
    for t in ("set", "grid", "random"):
        v = data.get(t, {})
        if not isinstance(v, dict):
            raise _err(source, t, "must be a table of dotted keys")
        tables[t] = v
    base_dump = base.model_dump()
    fixed = dict(tables["set"])
    for k in fixed:
        _check_key(source, "set", k, base_dump)
        if k in STUDY_KEYS:
            raise _err(source, f"set {k}", "vary it under [grid] or [random]")
    if fixed:
        try:
            base = base.with_overrides(fixed, "scenario")
        except ConfigError as exc:
            raise _err(source, "set", str(exc).removeprefix("scenario: ")) from None
    grid = {}
    for k, vals in tables["grid"].items():
        _check_key(source, "grid", k, base_dump)
        if not isinstance(vals, list) or not vals:
            raise _err(source, f"grid {k}", f"must be a non-empty list of values, got {vals!r}")
        if k in STUDY_KEYS and not all(isinstance(v, list) and len(v) == STUDY_KEYS[k] and all(map(_num, v)) for v in vals):
            raise _err(source, f"grid {k}", f"each value must be {STUDY_KEYS[k]} numbers")
        grid[k] = vals
    random = {}
    for k, d in tables["random"].items():
        _check_key(source, "random", k, base_dump)
        if k in grid:
            raise _err(source, f"random {k}", "is also a grid axis; vary it in one place")
        random[k] = _distribution(source, k, d)
        if k in STUDY_KEYS and random[k].kind != "normal_std":
            raise _err(source, f"random {k}", "a calibration error is drawn with normal_std (per component)")
    controllers = data.get("controllers", list(base.run.controllers))
    if not (isinstance(controllers, list) and controllers and all(isinstance(c, str) for c in controllers)):
        raise _err(source, "controllers", "must be a non-empty list of controller names")
    try:
        base = base.with_overrides({"run.controllers": controllers}, "scenario")
    except ConfigError as exc:
        raise _err(source, "controllers", str(exc).split(": ", 2)[-1]) from None
    return SweepSpec(
        source=source, scenario_ref=ref, base=base, controllers=list(controllers), runs=runs, seed=seed,
        grid=grid, random=random, fixed=fixed, metric=metric, description=str(data.get("description", "")),
    )


__all__ = ["DEFAULT_METRIC", "DISTRIBUTIONS", "STUDY_KEYS", "Distribution", "SweepSpec", "load_sweep"]
