"""The time plots, events and tables of a run's HTML report, as plain data.

Each plot is a plotly figure spec whose traces name their ``x`` and ``y`` by
a key of a shared ``series`` table (so the time axis is sent once);
:mod:`dualarm.report.html` puts both into the page and the page's script
resolves the keys.  Units are in every title: position in mm (task frame),
errors in mm or paper units, orientation in deg, speeds in m/s and rad/s.
"""

from __future__ import annotations

import html
import math

import numpy as np

from dualarm.report.html_data import PAPER_BAND_UNITS, RunDir, envelope, rounded, run_colour


class Series:
    """The shared series table: one decimation for all (every peak of the listed columns kept)."""

    def __init__(self, t: np.ndarray, idx: np.ndarray):
        self.idx = idx
        self.data: dict[str, list] = {"t": rounded(t[idx], 6)}

    def add(self, key: str, y: np.ndarray, digits: int) -> str:
        self.data[key] = rounded(np.asarray(y, dtype=float)[self.idx], digits)
        return key


def _plot_index(run: RunDir) -> np.ndarray:
    """One decimation shared by every plot: the union of the envelopes of the actual positions and errors."""
    t = run.t
    if len(t) <= 20000:
        return np.arange(len(t))
    keep = set()
    for name in run.controllers:
        for a in "xyz":
            col = run.column(name, f"actual_{a}_m")
            if col is not None:
                keep.update(envelope(col, 6000).tolist())
        col = run.column(name, "seam_error_mm")
        if col is not None:
            keep.update(envelope(col, 6000).tolist())
    keep.update([0, len(t) - 1])
    return np.array(sorted(keep), dtype=int)


def _trace(x: str, y: str, name: str, colour: str, *, dash: str = "solid", width: float = 1.6,
           group: str | None = None, show: bool = True, xaxis: str = "x", yaxis: str = "y") -> dict:
    return {
        "type": "scatter", "mode": "lines", "x": x, "y": y, "name": html.escape(name),
        "line": {"color": colour, "width": width, "dash": dash},
        "legendgroup": group or name, "showlegend": show, "xaxis": xaxis, "yaxis": yaxis,
        "hovertemplate": "%{y:.4g}<extra>" + html.escape(name) + "</extra>",
    }


def _layout(title: str, rows: list[str], height: int) -> dict:
    n = len(rows)
    gap = 0.06
    h = (1.0 - gap * (n - 1)) / n
    lay = {
        "title": {"text": title, "x": 0.0, "xanchor": "left", "font": {"size": 14}},
        "height": height,
        "margin": {"l": 70, "r": 20, "t": 36, "b": 36},
        "legend": {"orientation": "h", "y": -0.08 if n > 1 else -0.2, "x": 0},
        "hovermode": "x unified",
        "showlegend": True,
        # shape 0 is the cursor at the animation's time, drawn across every row
        "shapes": [{"type": "line", "name": "cursor", "xref": "x", "yref": "paper", "x0": 0, "x1": 0, "y0": 0, "y1": 1,
                    "line": {"color": "#333", "width": 1.5}}],
    }
    for i, label in enumerate(rows):
        top = 1.0 - i * (h + gap)
        sfx = "" if i == 0 else str(i + 1)
        lay[f"yaxis{sfx}"] = {"title": {"text": label, "font": {"size": 12}}, "domain": [top - h, top],
                              "zeroline": False, "anchor": f"x{sfx}"}
        lay[f"xaxis{sfx}"] = {"anchor": f"y{sfx}", "showticklabels": i == n - 1}
        if i:
            lay[f"xaxis{sfx}"]["matches"] = "x"
        if i == n - 1:
            lay[f"xaxis{sfx}"]["title"] = {"text": "time (s)"}
    return lay


def _axes(i: int) -> tuple[str, str]:
    return ("x", "y") if i == 0 else (f"x{i + 1}", f"y{i + 1}")


def time_plots(run: RunDir) -> tuple[dict, list[dict], str]:
    """(series table, plot specs, note on the decimation) of a run."""
    idx = _plot_index(run)
    s = Series(run.t, idx)
    names = run.controllers
    unit_m = float(run.metrics.get("units", {}).get("paper_unit_m", 1e-3 if run.is_seam else 0.1))
    plots = []

    # ---- reference vs actual, per axis (mm, task frame)
    traces, drawn_ref = [], False
    for j, name in enumerate(names):
        ref, act = run.vector(name, "ref"), run.vector(name, "actual")
        if ref is None or act is None:
            continue
        col = run_colour(name, j)
        for i, a in enumerate("xyz"):
            xa, ya = _axes(i)
            if not drawn_ref:
                traces.append(_trace("t", s.add(f"ref_{a}", 1e3 * ref[:, i], 4), "reference", "#9a9a9a",
                                     width=3.5, group="reference", show=i == 0, xaxis=xa, yaxis=ya))
            traces.append(_trace("t", s.add(f"{name}_act_{a}", 1e3 * act[:, i], 4), name, col,
                                 show=i == 0, xaxis=xa, yaxis=ya))
        drawn_ref = True
    if traces:
        plots.append({"id": "plot-position", "data": traces,
                      "layout": _layout("Torch position against its reference (task frame)", ["x (mm)", "y (mm)", "z (mm)"], 430)})

    # ---- the error: torch-to-seam (seams) or per axis against the paper's band (paper path)
    traces = []
    shapes = []
    if run.is_seam:
        for j, name in enumerate(names):
            e = run.column(name, "seam_error_mm")
            if e is not None:
                traces.append(_trace("t", s.add(f"{name}_seam_err", e, 5), name, run_colour(name, j)))
        title = "Torch-to-seam error (mm): the torch's distance from where the seam wants it"
        rows = ["error (mm)"]
    else:
        for j, name in enumerate(names):
            ref, act = run.vector(name, "ref"), run.vector(name, "actual")
            if ref is None or act is None:
                continue
            err = (act - ref) / unit_m
            for i, a in enumerate("xyz"):
                xa, ya = _axes(i)
                traces.append(_trace("t", s.add(f"{name}_err_{a}", err[:, i], 6), name, run_colour(name, j),
                                     show=i == 0, xaxis=xa, yaxis=ya))
        for i in range(3):
            sfx = "" if i == 0 else str(i + 1)
            for sign in (-1, 1):
                shapes.append({"type": "line", "xref": f"x{sfx} domain", "yref": f"y{sfx}", "x0": 0, "x1": 1,
                               "y0": sign * PAPER_BAND_UNITS, "y1": sign * PAPER_BAND_UNITS,
                               "line": {"color": "#2ca02c", "width": 1, "dash": "dot"}})
        title = ("Tracking error (paper units, 1 unit = %g mm); dotted: the paper's \u00b1%g band "
                 "(zoomed to it: double-click for the whole error)" % (unit_m * 1e3, PAPER_BAND_UNITS))
        rows = ["x error", "y error", "z error"]
    if traces:
        from dualarm.report.html_faults import error_plot_shapes

        lay = _layout(title, rows, 330 if len(rows) == 1 else 430)
        lay["shapes"] += shapes + error_plot_shapes(run)
        if not run.is_seam:  # zoom into the band after the transient: the steps' error would hide it
            lay["yaxis"]["range"] = [-2.5 * PAPER_BAND_UNITS, 2.5 * PAPER_BAND_UNITS]
            for i in (2, 3):
                lay[f"yaxis{i}"]["range"] = [-2.5 * PAPER_BAND_UNITS, 2.5 * PAPER_BAND_UNITS]
        plots.append({"id": "plot-error", "data": traces, "layout": lay})

    # ---- faults and the supervisor's states, where the run has them
    from dualarm.report.html_faults import supervisor_plot

    sup = supervisor_plot(run, s.data, _layout)
    if sup is not None:
        plots.append(sup)

    # ---- orientation error (deg)
    traces = []
    for j, name in enumerate(names):
        e = run.column(name, "orientation_error_deg")
        if e is not None and np.nanmax(np.abs(e), initial=0.0) > 0:
            traces.append(_trace("t", s.add(f"{name}_rot_err", e, 5), name, run_colour(name, j)))
    if traces:
        plots.append({"id": "plot-orientation", "data": traces,
                      "layout": _layout("Torch orientation error (deg)", ["error (deg)"], 300)})

    # ---- commands and joint speeds against their limits
    traces = []
    T = float(run.metrics.get("period_s") or run.scenario.get("timing", {}).get("period_s", 1e-3))
    for j, name in enumerate(names):
        cmd, qs = run.vector(name, "command"), run.joints(name, "slave")
        col = run_colour(name, j)
        if cmd is not None:
            v = np.concatenate([[np.nan], np.linalg.norm(np.diff(cmd, axis=0), axis=1) / T])
            traces.append(_trace("t", s.add(f"{name}_cmd_speed", v, 4), name, col))
        if qs is not None:
            w = np.concatenate([[np.nan], np.abs(np.diff(qs, axis=0)).max(axis=1) / T])
            traces.append(_trace("t", s.add(f"{name}_joint_speed", w, 4), name, col, show=cmd is None,
                                 xaxis="x2", yaxis="y2"))
    if traces:
        lay = _layout("Command speed and fastest slave joint, against their limits (dashed)",
                      ["torch command (m/s)", "joint speed (rad/s)"], 400)
        lim = run.scenario.get("limits", {}) or {}
        servo = run.scenario.get("servo", {}) or {}
        band = []
        if lim.get("slave_speed_m_s"):
            band.append(("", float(lim["slave_speed_m_s"])))
        if servo.get("max_velocity_rad_s"):
            band.append(("2", float(servo["max_velocity_rad_s"])))
        lay["shapes"] += [{"type": "line", "xref": f"x{sfx} domain", "yref": f"y{sfx}", "x0": 0, "x1": 1,
                               "y0": v, "y1": v, "line": {"color": "#d62728", "width": 1.2, "dash": "dash"}}
                              for sfx, v in band]
        lay["yaxis"]["type"] = "log"
        lay["yaxis2"]["rangemode"] = "tozero"
        plots.append({"id": "plot-limits", "data": traces, "layout": lay})

    n = len(run.t)
    note = (f"every one of the {n} samples is drawn" if len(idx) == n else
            f"{len(idx)} of {n} samples drawn: each bucket's minimum and maximum, so every peak is kept")
    return s.data, plots, note


def events(run: RunDir) -> list[dict]:
    """Timed events: each run's failure, its peak error after the transient, the end of the transient.

    Each is ``{"t": s, "text": ..., "kind": "failure" | "peak" | "info"}``, sorted by time; ``text`` is not escaped.
    """
    out = []
    tr = run.metrics.get("transient_s")
    if isinstance(tr, (int, float)):
        what = "the start ramp ends" if run.is_seam else "the transient ends: errors are scored from here"
        out.append({"t": float(tr), "text": what, "kind": "info"})
    t = run.t
    for name in run.controllers:
        m = run.metrics["controllers"].get(name, {})
        fail = m.get("failure")
        if isinstance(fail, dict):
            ft = fail.get("time_s")
            out.append({"t": float(ft) if isinstance(ft, (int, float)) else float(t[-1]),
                        "text": f"{name} failed: {fail.get('error', 'unknown error')}", "kind": "failure"})
        after = t >= (tr if isinstance(tr, (int, float)) else 0.0)
        if run.is_seam:
            e = run.column(name, "seam_error_mm")
            label, unit, scale = "torch-to-seam error", "mm", 1.0
        else:
            ref, act = run.vector(name, "ref"), run.vector(name, "actual")
            e = None if ref is None or act is None else np.linalg.norm(act - ref, axis=1)
            label, unit, scale = "torch position error", "mm", 1e3
        if e is not None and after.any() and np.isfinite(e[after]).any():
            ea = np.where(after & np.isfinite(e), e, -np.inf)
            k = int(np.argmax(ea))
            out.append({"t": float(t[k]), "text": f"{name}: peak {label} after the transient, {scale * e[k]:.4g} {unit}",
                        "kind": "peak"})
    # faults and supervisor transitions, where the run wrote them (events.json: [{t_s, kind, detail, controller}])
    for ev in run.events:
        if isinstance(ev, dict) and isinstance(ev.get("t_s"), (int, float)) and math.isfinite(ev["t_s"]):
            who = f"{ev['controller']}: " if ev.get("controller") else ""
            detail = f" ({ev['detail']})" if ev.get("detail") else ""
            out.append({"t": float(ev["t_s"]), "text": f"{who}{ev.get('kind', 'event')}{detail}", "kind": "info"})
    out.sort(key=lambda ev: ev["t"])
    return out


def settings_rows(sc: dict, metrics: dict, seam_length_mm: float | None = None) -> list[tuple[str, str]]:
    """(label, value) rows of the scenario's key settings (values not escaped)."""
    rows = []
    p = sc.get("path", {})
    kind = p.get("kind", "?")
    if kind == "paper":
        rows.append(("path", f"paper (sine in x, steps in y, z; 1 unit = {1e3 * p.get('unit_m', 0.1):g} mm)"))
    else:
        desc = kind + (f", {seam_length_mm:.4g} mm long" if seam_length_mm else "")
        for key, label in (("radius_mm", "mm radius"), ("speed_mm_s", "mm/s"), ("stand_off_mm", "mm stand-off"),
                           ("work_angle_deg", "deg work angle"), ("travel_angle_deg", "deg travel angle")):
            if isinstance(p.get(key), (int, float)):
                desc += f", {p[key]:g} {label}"
        if p.get("file"):
            desc += f", file {p['file']}"
        rows.append(("seam", desc))
    tm = sc.get("timing", {})
    T = tm.get("period_s")
    n = metrics.get("samples")
    if T:
        rows.append(("control period", f"{1e3 * T:g} ms" + (f", {n} samples ({n * T:.3g} s)" if n else "")))
    rows.append(("controllers", ", ".join(metrics.get("controllers", {})) or "-"))
    d = sc.get("dmc", {})
    if d:
        rows.append(("DMC", f"P = {d.get('P')}, M = {d.get('M')}, Q = {d.get('Q')}, R = {d.get('R')}, "
                            f"alpha = {d.get('alpha')}, outputs = {d.get('outputs')}"))
    rows.append(("arms", f"master {sc.get('master', {}).get('model', '?')}, slave {sc.get('slave', {}).get('model', '?')}"))
    sv = sc.get("servo", {})
    if sv:
        rows.append(("servos", f"{sv.get('natural_frequency_hz')} Hz, damping {sv.get('damping')}, "
                               f"max {sv.get('max_velocity_rad_s')} rad/s"))
    sn = sc.get("sensor", {})
    if sn:
        rows.append(("laser", f"{sn.get('rate_hz'):g} Hz, latency {sn.get('latency_ms'):g} ms, noise {sn.get('noise_std_mm'):g} mm, "
                              f"dropouts {100 * sn.get('dropout_probability', 0):g} %"))
    ds = sc.get("disturbance", {})
    if ds and (ds.get("vibration_amplitude_mm") or ds.get("drift_std_mm")):
        rows.append(("disturbance", f"vibration {ds.get('vibration_amplitude_mm'):g} mm at {ds.get('vibration_frequency_hz'):g} Hz, "
                                    f"drift {ds.get('drift_std_mm'):g} mm"))
    lim = sc.get("limits", {}) or {}
    on = [f"{k} = {v}" for k, v in lim.items() if v not in (None, False) and k not in ("slack_weight", "joint_velocity_margin")]
    if on:
        rows.append(("limits", ", ".join(on)))
    pl = metrics.get("placement")
    if isinstance(pl, dict) and pl.get("mode") == "auto":
        t = pl.get("master_base_to_slave_base", {})
        xyz = ", ".join(f"{1e3 * v:.0f}" for v in t.get("xyz_m", []))
        rows.append(("slave base", f"placed automatically at [{xyz}] mm, yaw {t.get('rpy_deg', [0, 0, 0])[2]:.1f} deg"))
    return rows


def claims_rows(metrics: dict) -> list[tuple[str, str, bool]]:
    """(claim, our number, holds) rows of the paper's claims (paper path only)."""
    c = metrics.get("claims")
    if not isinstance(c, dict):
        return []
    band, target = c.get("x_band_paper_units", 0.05), c.get("x_target_paper_units", 0.005)
    rows = []
    for name, m in metrics.get("controllers", {}).items():
        x = m.get("axes", {}).get("x", {}).get("max_abs_error_after_transient")
        val = "-" if x is None else f"{x:.5f} units"
        if f"{name}_x_within_band" in c:
            rows.append((f"{name}: x error after the transient within \u00b1{band:g} units (the paper's band)", val,
                         bool(c[f"{name}_x_within_band"])))
        if f"{name}_x_within_target" in c:
            rows.append((f"{name}: ... and within \u00b1{target:g} units (our target)", val, bool(c[f"{name}_x_within_target"])))
    if "dmc_beats_pid_rms" in c:
        ctr = metrics.get("controllers", {})
        val = ", ".join(
            f"{a}: {ctr['dmc']['axes'][a]['rms_error']:.4f} vs {ctr['pid']['axes'][a]['rms_error']:.4f}" for a in "xyz"
        ) if "dmc" in ctr and "pid" in ctr else "-"
        rows.append(("DMC tracks better than PID (RMS error, every axis)", val, bool(c["dmc_beats_pid_rms"])))
    return rows
