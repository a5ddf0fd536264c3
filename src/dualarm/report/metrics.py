"""Metrics of a simulation: the dict written to metrics.json.

Lengths are reported in the task frame's units (paper units, see
``units.paper_unit_m``) and also in millimetres (keys ending ``_mm``).

Definitions (per axis, error e = reference - actual, samples k = 1..K):

rms_error
    root mean square of e over the whole run.
max_abs_error_after_transient
    max |e| for t >= ``run.transient_s``.
overshoot
    for an axis whose reference starts away from the slave (a step): the
    largest excursion of the actual position beyond the final reference, as a
    fraction of the step (0 = none).  ``null`` on an axis whose reference
    starts where the slave is (the paper's x).
settling_time_s
    2 % settling time: the first time after which |e| stays within 2 % of the
    step (step axes) or of the reference's amplitude (other axes);
    ``null`` if it never settles within the run.
"""

from __future__ import annotations

import numpy as np


def _f(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else None


def axis_metrics(t_s, reference, actual, transient_s: float, unit_m: float) -> dict:
    """Metrics of one axis; ``reference`` and ``actual`` in metres over k = 0..K."""
    ref = np.asarray(reference, dtype=float)
    act = np.asarray(actual, dtype=float)
    t = np.asarray(t_s, dtype=float)
    e = (ref - act)[1:]
    tt = t[1:]
    after = tt >= transient_s - 1e-12
    step = ref[1] - act[0]
    amplitude = 0.5 * (ref[1:].max() - ref[1:].min())
    is_step = abs(step) > max(0.05 * amplitude, 1e-6 * unit_m, 1e-12) and abs(step) > 1e-3 * max(abs(ref[1:]).max(), 1e-12)
    if is_step:
        final = ref[-1]
        excursion = (act - final) * np.sign(step)
        overshoot = max(0.0, float(excursion.max())) / abs(step)
        band = 0.02 * abs(step)
    else:
        overshoot = None
        band = 0.02 * max(amplitude, 1e-12)
    outside = np.nonzero(np.abs(e) > band)[0]
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == e.size - 1:
        settling = None
    else:
        settling = float(tt[outside[-1] + 1])
    rms = float(np.sqrt(np.mean(e**2)))
    mx = float(np.abs(e[after]).max()) if after.any() else float("nan")
    return {
        "rms_error": rms / unit_m,
        "max_abs_error_after_transient": _f(mx / unit_m),
        "overshoot": _f(overshoot),
        "settling_time_s": _f(settling),
        "rms_error_mm": rms * 1e3,
        "max_abs_error_after_transient_mm": _f(mx * 1e3),
    }


def limit_metrics(run, scenario) -> dict:
    """How fast the command moved and how often it broke the scenario's limits (any controller)."""
    lim = scenario.limits
    T = scenario.timing.period_s
    cmd = run.command[:-1]  # row K repeats K-1
    speed = np.linalg.norm(np.diff(cmd, axis=0), axis=1) / T
    axis_speed = np.abs(np.diff(cmd, axis=0)) / T
    out: dict = {"command_speed_max_m_s": float(speed.max()) if speed.size else 0.0}
    if lim.slave_speed_m_s is not None:
        out["speed_limit_m_s"] = lim.slave_speed_m_s
        # the limit holds per axis (a box on the move), as QDMC enforces it
        out["speed_violations"] = int(np.sum(np.any(axis_speed > lim.slave_speed_m_s * (1 + 1e-6) + 1e-9, axis=1)))
    if run.q_slave_command is not None:
        qd = np.abs(np.diff(run.q_slave_command[:-1], axis=0)) / T
        out["joint_command_speed_max_rad_s"] = float(qd.max()) if qd.size else 0.0
        vmax = scenario.servo.max_velocity_rad_s
        out["joint_speed_limit_rad_s"] = vmax
        out["joint_speed_violations"] = int(np.sum(np.any(qd > vmax * (1 + 1e-6), axis=1)))
    lo, hi = lim.workspace_min_mm, lim.workspace_max_mm
    if lo is not None or hi is not None:
        c = cmd * 1e3
        bad = np.zeros(len(c), dtype=bool)
        if lo is not None:
            bad |= np.any(c < np.asarray(lo) - 1e-6, axis=1)
        if hi is not None:
            bad |= np.any(c > np.asarray(hi) + 1e-6, axis=1)
        out["workspace_violations"] = int(bad.sum())
    out.update(run.controller_stats)
    return out


def run_metrics(run, transient_s: float, unit_m: float, scenario=None) -> dict:
    """Metrics of one controller's :class:`~dualarm.sim.result.ControllerRun`."""
    axes = {
        name: axis_metrics(run.t_s, run.reference[:, i], run.actual[:, i], transient_s, unit_m)
        for i, name in enumerate("xyz")
    }
    after = run.t_s >= transient_s - 1e-12
    after[0] = False
    d = np.linalg.norm(run.error[after], axis=1)
    st = run.step_time_s * 1e6
    pred = run.predicted[1:] - run.actual[1:]
    has_pred = np.all(np.isfinite(pred))
    out = {
        "axes": axes,
        "relative_position_error": {"rms": float(np.sqrt(np.mean(d**2))) / unit_m, "max": float(d.max()) / unit_m},
        "relative_position_error_mm": {"rms": float(np.sqrt(np.mean(d**2))) * 1e3, "max": float(d.max()) * 1e3},
        "step_time_us": {
            "median": float(np.median(st)),
            "p99": float(np.percentile(st, 99)),
            "max": float(st.max()),
        },
        "master_deviation_from_plan_mm": {
            "max": float(np.linalg.norm(run.master_actual - run.master_planned, axis=1).max()) * 1e3
        },
        "max_command_move_mm": float(np.abs(np.diff(run.command[:-1], axis=0)).max()) * 1e3 if len(run.command) > 2 else 0.0,
        "sensor": dict(run.sensor_stats),
        "outputs": run.outputs,
    }
    if run.orientation_error_rad is not None:
        od = np.degrees(run.orientation_error_rad[after])
        out["orientation_error_deg"] = {"rms": float(np.sqrt(np.mean(od**2))), "max": float(od.max())}
    if scenario is not None:
        out["limits"] = limit_metrics(run, scenario)
    if has_pred:
        out["one_step_prediction_error_mm"] = {
            "rms": float(np.sqrt(np.mean(np.sum(pred[after[1:]] ** 2, axis=1)))) * 1e3,
        }
    return out


def compute_metrics(result) -> dict:
    """The metrics dict of a :class:`~dualarm.sim.result.SimResult` (what goes to metrics.json)."""
    sc = result.scenario
    unit = result.unit_m
    tr = result.transient_s if result.transient_s is not None else (sc.run.transient_s or 0.3)
    controllers = {name: run_metrics(run, tr, unit, sc) for name, run in result.runs.items()}
    out = {
        "scenario": sc.name,
        "units": {
            "length": "paper unit" if sc.path.kind == "paper" else "mm",
            "paper_unit_m": unit,
            "lengths_mm": "keys ending in _mm are in millimetres",
            "time": "s",
            "step_time": "microseconds",
            "overshoot": "fraction of the initial step",
            "orientation": "deg",
        },
        "samples": int(len(next(iter(result.runs.values())).t_s) - 1),
        "period_s": float(sc.timing.period_s),
        "transient_s": float(tr),
        "controllers": controllers,
    }
    if sc.path.kind != "paper":
        out["seam"] = {"kind": sc.path.kind, "start_ramp_s": tr}
        return out
    claims = {"x_band_paper_units": 0.05, "x_target_paper_units": 0.005}
    for name, m in controllers.items():
        x = m["axes"]["x"]["max_abs_error_after_transient"]
        claims[f"{name}_x_within_band"] = bool(x is not None and x <= 0.05)
        claims[f"{name}_x_within_target"] = bool(x is not None and x <= 0.005)
    if "dmc" in controllers and "pid" in controllers and "axes" in controllers["pid"]:
        claims["dmc_beats_pid_rms"] = all(
            controllers["dmc"]["axes"][a]["rms_error"] < controllers["pid"]["axes"][a]["rms_error"] for a in "xyz"
        )
    out["claims"] = claims
    return out


def without_timing(metrics: dict) -> dict:
    """A deep copy of ``metrics`` without the wall-clock figures, which vary from run to run."""
    import json

    out = json.loads(json.dumps(metrics))
    for c in out["controllers"].values():
        c.pop("step_time_us", None)
    return out
