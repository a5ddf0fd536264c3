"""The supervisor's states and the injected faults in a run's HTML report.

Where a run has ``[[faults]]`` or a supervisor (``metrics.json`` carries a
``supervisor`` block per controller), the report gets a timeline plot (one
row of fault windows, one row per supervised controller with its hold and
protective-stop windows) linked to the others like every time plot, and the
error plot gets the same windows shaded: the first supervised controller's
states behind the error, the fault windows as a band along its top (as in
fig. 10).  Fault windows come from ``scenario.json`` (start, duration; a
slip is an instant, a master stop lasts to the run's end), the states from
each controller's recorded transitions (``supervisor.transitions``).
"""

from __future__ import annotations

import html
import math

FAULT_COLOUR = "#4060c0"
STATE_COLOURS = {"hold": "#f5c242", "protective_stop": "#e05050"}
STATE_LABELS = {"hold": "hold", "protective_stop": "protective stop"}


def fault_windows(sc: dict, t_end: float) -> list[dict]:
    """``[{kind, start, end}]`` (s) of the scenario's faults that begin within the run (a jump: start == end)."""
    out = []
    for f in sc.get("faults") or []:
        if not isinstance(f, dict) or not isinstance(f.get("start_s"), (int, float)):
            continue
        a = float(f["start_s"])
        if a > t_end:
            continue
        kind = str(f.get("kind", "fault"))
        if kind == "master_stop":
            b = t_end
        elif kind == "master_jump":
            b = a
        else:
            b = min(t_end, a + float(f.get("duration_s") or 0.0))
        out.append({"kind": kind, "start": a, "end": b})
    return out


def state_windows(metrics: dict, name: str, t_end: float) -> list[dict] | None:
    """``[{state, start, end}]`` (s) of controller ``name`` outside tracking; None if it was not supervised."""
    sup = (metrics.get("controllers", {}).get(name) or {}).get("supervisor")
    if not isinstance(sup, dict):
        return None
    out, state, since = [], None, 0.0
    for tr in sup.get("transitions") or []:
        t = tr.get("t_s")
        if not isinstance(t, (int, float)) or not math.isfinite(t):
            continue
        if state is None:
            state = str(tr.get("from", "tracking"))
        if state != "tracking" and t > since:
            out.append({"state": state, "start": since, "end": float(t)})
        state, since = str(tr.get("to", "tracking")), float(t)
    if state not in (None, "tracking") and t_end > since:
        out.append({"state": state, "start": since, "end": t_end})
    return out


def _boxes(windows: list[tuple[float, float]], row: float, half: float, min_width: float) -> tuple[list, list]:
    """x and y of closed rectangles (separated by None) around ``row``: one polygon per window."""
    xs, ys = [], []
    for a, b in windows:
        if b - a < min_width:
            a, b = a - min_width / 2, b + min_width / 2
        xs += [a, b, b, a, a, None]
        ys += [row - half, row - half, row + half, row + half, row - half, None]
    return xs, ys


def _rgba(hex_colour: str, alpha: float) -> str:
    h = hex_colour.lstrip("#")
    return f"rgba({int(h[0:2], 16)}, {int(h[2:4], 16)}, {int(h[4:6], 16)}, {alpha})"


def supervisor_plot(run, series: dict, layout) -> dict | None:
    """The timeline plot spec (traces name their x and y in ``series``, which this adds to); None without faults or supervisor.

    ``layout``: the time plots' layout builder (``html_plots._layout``).
    """
    t_end = float(run.t[-1]) if len(run.t) else 0.0
    faults = fault_windows(run.scenario, t_end)
    states = {n: state_windows(run.metrics, n, t_end) for n in run.controllers}
    states = {n: w for n, w in states.items() if w is not None}
    if not faults and not states:
        return None
    names = list(states)
    n = len(names)
    min_w = max(t_end, 1e-9) * 0.003  # an instant (a slip) stays visible
    traces, shown = [], set()

    def add(key: str, xs: list, ys: list, name: str, colour: str, group: str, hover: str) -> None:
        series[f"{key}_x"], series[f"{key}_y"] = xs, ys
        traces.append({
            "type": "scatter", "mode": "lines", "x": f"{key}_x", "y": f"{key}_y", "fill": "toself",
            "fillcolor": _rgba(colour, 0.55), "line": {"color": colour, "width": 0.5}, "name": html.escape(name),
            "legendgroup": group, "showlegend": group not in shown, "hoveron": "fills", "text": html.escape(hover),
            "hoverinfo": "text",
        })
        shown.add(group)

    for i, f in enumerate(faults):
        xs, ys = _boxes([(f["start"], f["end"])], n, 0.32, min_w)
        when = f"{f['start']:.3g} s" if f["end"] == f["start"] else f"{f['start']:.3g}-{f['end']:.3g} s"
        add(f"fault{i}", xs, ys, "fault window", FAULT_COLOUR, "fault", f"{f['kind'].replace('_', ' ')}, {when}")
    for j, name in enumerate(names):
        for state, colour in STATE_COLOURS.items():
            w = [(x["start"], x["end"]) for x in states[name] if x["state"] == state]
            if w:
                xs, ys = _boxes(w, n - 1 - j, 0.32, min_w)
                add(f"sup{j}_{state}", xs, ys, STATE_LABELS[state], colour, state, f"{name}: {STATE_LABELS[state]}")
    # the fault kinds written above their windows
    if faults:
        series["fault_label_x"] = [0.5 * (f["start"] + f["end"]) for f in faults]
        series["fault_label_y"] = [n + 0.36] * len(faults)
        traces.append({"type": "scatter", "mode": "text", "x": "fault_label_x", "y": "fault_label_y",
                       "text": [html.escape(f["kind"].replace("_", " ")) for f in faults], "textposition": "top center",
                       "textfont": {"size": 10, "color": "#2b3f7a"}, "showlegend": False, "hoverinfo": "skip"})
    lay = layout("Faults injected and the supervisor's states (tracking: unshaded)", ["row"], 170 + 34 * (n + 1))
    lay["yaxis"].update(
        title={"text": ""}, tickvals=list(range(n + 1)),
        ticktext=[html.escape(f"{nm} supervisor") for nm in reversed(names)] + ["faults"],
        range=[-0.6, n + 0.95], fixedrange=True, showgrid=False,
    )
    lay["xaxis"]["range"] = [float(run.t[0]) if len(run.t) else 0.0, t_end]
    lay["hovermode"] = "closest"
    lay["margin"].update(l=130, b=86)
    lay["legend"].update(y=-0.9, yanchor="top")
    return {"id": "plot-faults", "data": traces, "layout": lay}


def error_plot_shapes(run) -> list[dict]:
    """Shapes for the error plot: the first supervised controller's hold / stop windows behind the error, the fault windows
    as a band along the top of the plot (paper coordinates of the first row)."""
    t_end = float(run.t[-1]) if len(run.t) else 0.0
    shapes = []
    for name in run.controllers:
        w = state_windows(run.metrics, name, t_end)
        if w is None:
            continue
        for x in w:
            shapes.append({"type": "rect", "xref": "x", "yref": "y domain", "x0": x["start"], "x1": x["end"], "y0": 0, "y1": 1,
                           "fillcolor": _rgba(STATE_COLOURS.get(x["state"], "#999999"), 0.22), "line": {"width": 0},
                           "layer": "below"})
        break
    for f in fault_windows(run.scenario, t_end):
        wide = f["end"] > f["start"]
        shapes.append({"type": "rect" if wide else "line", "xref": "x", "yref": "y domain", "x0": f["start"],
                       "x1": f["end"], "y0": 0.94 if wide else 0.0, "y1": 1.0,
                       **({"fillcolor": _rgba(FAULT_COLOUR, 0.55), "line": {"width": 0}} if wide else
                          {"line": {"color": FAULT_COLOUR, "width": 1.2, "dash": "dash"}})})
    return shapes


__all__ = ["error_plot_shapes", "fault_windows", "state_windows", "supervisor_plot"]
