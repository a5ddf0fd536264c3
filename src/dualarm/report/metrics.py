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
no_tracking_mm
    ``rms`` and ``max`` (t >= ``transient_s``) of the error a slave would
    have following the master's plan alone, blind to the laser: the distance
    between the torch's desired position from the master's actual end and
    from its plan (the master's disturbance, slips and servo lag, carried
    through the relative pose).
tracked_over_no_tracking
    ``relative_position_error_mm`` over ``no_tracking_mm`` (``rms`` and
    ``max``): what the laser buys (below 1: tracking helps); ``null`` where
    the master never leaves its plan.
no_tracking_orientation_deg, orientation_tracked_over_no_tracking
    with the master's angular disturbance only: the same for the torch's
    orientation (the angle between its desired orientation from the master's
    actual end and from its plan), and ``orientation_error_deg`` over it.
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
    if ref.size < 2:  # a run that stopped at its first command: nothing to measure
        return {key: None for key in ("rms_error", "max_abs_error_after_transient", "overshoot", "settling_time_s",
                                      "rms_error_mm", "max_abs_error_after_transient_mm")}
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


def no_tracking(run, transient_s: float) -> dict:
    """``{"rms", "max"}`` (mm, t >= ``transient_s``) of the error of a slave that follows the master's plan only (no laser).

    The torch's desired position from the master's actual end minus that from
    its plan; ``None`` for a run with no sample after the transient.
    """
    after = run.t_s >= transient_s - 1e-12
    after[0] = False
    d = np.linalg.norm((run.reference - run.planned_reference)[after], axis=1) * 1e3
    if d.size == 0:
        return {"rms": None, "max": None}
    return {"rms": float(np.sqrt(np.mean(d**2))), "max": float(d.max())}


def _ratio(a, b) -> float | None:
    return None if a is None or b is None or not b > 0.0 else _f(a / b)


def run_metrics(run, transient_s: float, unit_m: float, scenario=None) -> dict:
    """Metrics of one controller's :class:`~dualarm.sim.result.ControllerRun`.

    A run with no sample (a robot lost before the real-time loop's first cycle)
    has no metrics: ``{"samples": 0, "no_samples": why, "failure": ...}``.
    """
    if len(run.t_s) == 0:
        return {"samples": 0, "no_samples": "no sample was recorded (the run stopped before its first sample)", "sensor": dict(run.sensor_stats),
                "outputs": run.outputs, **({"failure": dict(run.failure)} if run.failure is not None else {})}
    axes = {
        name: axis_metrics(run.t_s, run.reference[:, i], run.actual[:, i], transient_s, unit_m)
        for i, name in enumerate("xyz")
    }
    after = run.t_s >= transient_s - 1e-12
    after[0] = False
    d = np.linalg.norm(run.error[after], axis=1)
    if d.size == 0:  # a run that stopped before its transient ended
        d = np.array([np.nan])
    st = run.step_time_s * 1e6
    if st.size == 0:
        st = np.array([np.nan])
    pred = run.predicted[1:] - run.actual[1:]
    has_pred = np.all(np.isfinite(pred))
    out = {
        "axes": axes,
        "relative_position_error": {"rms": _f(np.sqrt(np.mean(d**2)) / unit_m), "max": _f(d.max() / unit_m)},
        "relative_position_error_mm": {"rms": _f(np.sqrt(np.mean(d**2)) * 1e3), "max": _f(d.max() * 1e3)},
        "no_tracking_mm": no_tracking(run, transient_s),
        "step_time_us": {
            "median": _f(np.median(st)),
            "p99": _f(np.percentile(st, 99)),
            "max": _f(st.max()),
            "max_after_first": _f(st[1:].max()) if st.size > 1 else _f(st.max()),
            # the deadline monitor: samples whose controller step took longer than the control period
            "over_period_fraction": _f(np.mean(st > scenario.timing.period_s * 1e6)) if scenario is not None else None,
        },
        "master_deviation_from_plan_mm": {
            "max": float(np.linalg.norm(run.master_actual - run.master_planned, axis=1).max()) * 1e3
        },
        "max_command_move_mm": float(np.abs(np.diff(run.command[:-1], axis=0)).max()) * 1e3 if len(run.command) > 2 else 0.0,
        "sensor": dict(run.sensor_stats),
        "outputs": run.outputs,
    }
    rel, none = out["relative_position_error_mm"], out["no_tracking_mm"]
    out["tracked_over_no_tracking"] = {k: _ratio(rel[k], none[k]) for k in ("rms", "max")}
    if run.orientation_error_rad is not None:
        od = np.degrees(run.orientation_error_rad[after]) if after.any() else np.array([np.nan])
        out["orientation_error_deg"] = {"rms": _f(np.sqrt(np.mean(od**2))), "max": _f(od.max())}
    nto = getattr(run, "no_tracking_orientation_rad", None)
    if nto is not None and "orientation_error_deg" in out:
        nd = np.degrees(nto[after]) if after.any() else np.array([np.nan])
        out["no_tracking_orientation_deg"] = {"rms": _f(np.sqrt(np.mean(nd**2))), "max": _f(nd.max())}
        out["orientation_tracked_over_no_tracking"] = {k: _ratio(out["orientation_error_deg"][k], out["no_tracking_orientation_deg"][k])
                                                       for k in ("rms", "max")}
    if scenario is not None:
        out["limits"] = limit_metrics(run, scenario)
    if run.failure is not None:
        out["failure"] = dict(run.failure)
    if has_pred and after[1:].any():
        out["one_step_prediction_error_mm"] = {
            "rms": float(np.sqrt(np.mean(np.sum(pred[after[1:]] ** 2, axis=1)))) * 1e3,
        }
    if getattr(run, "supervisor_state", None) is not None and scenario is not None:  # faults and the safety supervisor
        from dualarm.sim.faults import fault_metrics

        out["supervisor"] = fault_metrics(scenario, run, float(scenario.timing.period_s))
    return out


def compute_metrics(result, controllers: dict | None = None) -> dict:
    """The metrics dict of a :class:`~dualarm.sim.result.SimResult` (what goes to metrics.json).

    ``controllers``: each run's :func:`run_metrics` if already computed (simulate() computes them beside
    the runs), by controller name; None computes them here.
    """
    sc = result.scenario
    unit = result.unit_m
    tr = result.transient_s if result.transient_s is not None else (sc.run.transient_s or 0.3)
    if controllers is None:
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
        "samples": int(max(max(len(r.t_s) for r in result.runs.values()) - 1, 0)),
        "period_s": float(sc.timing.period_s),
        "transient_s": float(tr),
        "controllers": controllers,
    }
    failures = [r.failure for r in result.runs.values() if r.failure is not None]
    out["status"] = "failed" if failures else "ok"
    if failures:
        out["error"] = failures[0]["error"]
    out["warnings"] = run_warnings(result, controllers, tr)
    from dualarm.sim.faults import stop_warnings

    out["warnings"] += stop_warnings(controllers)
    placement = getattr(getattr(result, "cell", None), "placement", None)
    if isinstance(placement, dict) and placement.get("mode") == "auto":  # where the slave's base was put (frames.placement)
        out["placement"] = placement
    if sc.path.kind != "paper":
        out["seam"] = {"kind": sc.path.kind, "start_ramp_s": tr}
        return out
    claims = {"x_band_paper_units": 0.05, "x_target_paper_units": 0.005}
    for name, m in controllers.items():
        x = m["axes"]["x"]["max_abs_error_after_transient"] if "axes" in m else None
        claims[f"{name}_x_within_band"] = bool(x is not None and x <= 0.05)
        claims[f"{name}_x_within_target"] = bool(x is not None and x <= 0.005)
    if "dmc" in controllers and "pid" in controllers and "axes" in controllers["pid"] and "axes" in controllers["dmc"]:
        rms = [(controllers["dmc"]["axes"][a]["rms_error"], controllers["pid"]["axes"][a]["rms_error"]) for a in "xyz"]
        claims["dmc_beats_pid_rms"] = all(d is not None and p is not None and d < p for d, p in rms)
    out["claims"] = claims
    return out


#: the laser must see its target in at least this fraction of its acquisitions
MIN_SEEN_FRACTION = 0.9
#: a command faster than this many times the path's speed is noise fed through
MAX_COMMAND_SPEED_RATIO = 10.0


def _fast_command_why(name: str, run, sc, k: int) -> str:
    """The likely cause of a too fast command at sample ``k`` and what to change, for :func:`run_warnings`."""
    from dualarm.coordination.supervisor import PROTECTIVE_STOP

    limit = "pid.max_speed_m_s" if name.startswith("pid") else "dmc.max_speed_m_s"
    st = run.supervisor_state
    if st is not None and np.any(st[max(0, k - int(round(0.2 / sc.timing.period_s))) : k + 1] == PROTECTIVE_STOP):
        return f"(the catch-up after a protective stop): limit the move with {limit}"
    est = sc.sensor.estimator
    if est == "kalman":
        return f"(noise fed through?): set sensor.noise_std_mm to the laser's real noise, or limit the move with {limit}"
    if est == "polynomial":
        return '(noise fed through?): use sensor.estimator = "kalman" or lower sensor.deviation_filter_hz'
    return f'(noise fed through?): use sensor.estimator = "kalman", or limit the move with {limit}'


def run_warnings(result, controllers: dict, transient_s: float) -> list[str]:
    """One line per silent failure of a run (see README, "Warnings").

    - the laser saw the target in less than 90 % of its acquisitions (out of
      range, dropouts, non-finite frames): the slave tracked blind;
    - the controller's step time p99 exceeded the control period (not real time);
    - after the transient, the command moved faster than 10 x the master
      path's top speed (noise fed through, or the catch-up after a protective
      stop; the advice says which and what to change);
    - a QP fell back to the clipped unconstrained move.
    """
    sc = result.scenario
    T = float(sc.timing.period_s)
    out: list[str] = []
    cell = getattr(result, "cell", None)
    path_speed = None
    if cell is not None and len(cell.master_plan) > 1:
        path_speed = float(np.linalg.norm(np.diff(cell.master_plan[:, :3, 3], axis=0), axis=1).max()) / T
    for name, run in result.runs.items():
        m = controllers[name]
        if m.get("samples") == 0:  # nothing recorded: nothing to warn of (its failure says why)
            continue
        s = run.sensor_stats
        acq = int(s.get("acquired", 0))
        if acq:
            seen = acq - int(s.get("out_of_range", 0)) - int(s.get("dropped", 0))
            if seen < MIN_SEEN_FRACTION * acq:
                why = []
                if s.get("out_of_range"):
                    why.append(f"{s['out_of_range']} out of range")
                if s.get("dropped"):
                    why.append(f"{s['dropped']} dropped")
                out.append(
                    f"{name}: the laser saw the target in {100.0 * seen / acq:.1f} % of its {acq} samples "
                    f"({', '.join(why)}): the slave tracked blind"
                )
        p99 = m["step_time_us"]["p99"]
        if p99 is not None and p99 > T * 1e6:
            out.append(
                f"{name}: controller step time p99 {p99:.0f} us exceeds the control period {T * 1e6:.0f} us: not real time"
            )
        cmd = run.command[:-1] if run.failure is None else run.command
        after = run.t_s[: len(cmd)] >= transient_s - 1e-12
        if path_speed and path_speed > 0 and after.sum() > 1:
            v = np.linalg.norm(np.diff(cmd[after], axis=0), axis=1) / T
            if v.size and float(v.max()) > MAX_COMMAND_SPEED_RATIO * path_speed:
                k = int(np.flatnonzero(after)[0] + np.argmax(v))  # the move from sample k to k + 1
                out.append(
                    f"{name}: command speed {float(v.max()) * 1e3:.0f} mm/s at t = {run.t_s[k]:.3f} s exceeds 10 x the path's "
                    f"{path_speed * 1e3:.1f} mm/s {_fast_command_why(name, run, sc, k)}"
                )
        fb = int(run.controller_stats.get("qp_fallbacks", 0) or 0)
        if fb:
            solves = int(run.controller_stats.get("qp_solves", 0) or 0)
            out.append(f"{name}: the QP fell back to the clipped unconstrained move in {fb} of {solves} samples")
    return out


def without_timing(metrics: dict) -> dict:
    """A deep copy of ``metrics`` without the wall-clock figures (and the warnings, which include them)."""
    import json

    out = json.loads(json.dumps(metrics))
    out.pop("warnings", None)  # the real-time warning depends on the machine's speed
    for c in out["controllers"].values():
        c.pop("step_time_us", None)
    return out
