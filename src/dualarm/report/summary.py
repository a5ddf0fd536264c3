"""The short summary table printed after a run (rich).

On the paper path the table has the paper's columns (error in paper units and
mm, overshoot and settling time of the initial steps).  On a seam there is no
step to settle or overshoot and lengths are millimetres already, so the table
shows the error in mm only (RMS over the run, max after the start ramp).
Where the master leaves its plan, two rows more: the error without tracking
(the slave on the plan alone, mm, after the transient) and tracked / not
tracked (the relative error's RMS and max over it).
"""

from __future__ import annotations

from rich.table import Table


def _fmt(v, spec: str = ".4f") -> str:
    return "-" if v is None else format(v, spec)


def _is_seam(metrics: dict) -> bool:
    return "seam" in metrics or metrics.get("units", {}).get("length") == "mm"


def _no_tracking_rows(t: Table, m: dict, ncols: int) -> None:
    """The error without tracking (mm) and tracked / not tracked, RMS and max (``ncols`` columns)."""
    pad = [""] * (ncols - 4)
    nt, ratio = m.get("no_tracking_mm"), m.get("tracked_over_no_tracking")
    if nt is None or nt["rms"] is None or not nt["rms"] > 0.0:
        return
    t.add_row("", "no tracking (mm)", _fmt(nt["rms"]), _fmt(nt["max"]), *pad)
    t.add_row("", "tracked / none", _fmt(ratio["rms"], ".3f"), _fmt(ratio["max"], ".3f"), *pad)


def _tail_rows(t: Table, m: dict, ncols: int, mm: bool) -> None:
    """The orientation, QP and step-time rows of one controller (``ncols`` columns)."""
    pad = [""] * (ncols - 4)
    rot = m.get("orientation_error_deg")
    if rot is not None:
        t.add_row("", "rot (deg)", _fmt(rot["rms"], ".4f"), _fmt(rot["max"], ".4f" if mm else ".5f"), *pad)
    lim = m.get("limits", {})
    if lim.get("qp_fallbacks"):
        t.add_row("", "QP", f"{lim['qp_fallbacks']} fallbacks", "", *pad)
    st = m.get("step_time_us", {})
    med, p99 = st.get("median"), st.get("p99")
    t.add_row("", "step", "-" if med is None else f"{med:.1f} us", "-" if p99 is None else f"p99 {p99:.1f} us",
              *pad, end_section=True)


def _seam_table(metrics: dict) -> Table:
    tr = metrics["transient_s"]
    t = Table(title=f"{metrics['scenario']}: error in mm, max after t >= {tr:.3g} s")
    for col in ("ctrl", "axis", "RMS (mm)", "max (mm)"):
        t.add_column(col, justify="left" if col in ("ctrl", "axis") else "right")
    for name, m in metrics["controllers"].items():
        for i, (ax, a) in enumerate(m["axes"].items()):
            t.add_row(name if i == 0 else "", ax, _fmt(a["rms_error_mm"]), _fmt(a["max_abs_error_after_transient_mm"]))
        rel = m["relative_position_error_mm"]
        t.add_row("", "|torch-seam|", _fmt(rel["rms"]), _fmt(rel["max"]))
        _no_tracking_rows(t, m, 4)
        _tail_rows(t, m, 4, mm=True)
    return t


def summary_table(metrics: dict) -> Table:
    """One row per controller and axis, and one for the relative-position error and the step time."""
    if _is_seam(metrics):
        return _seam_table(metrics)
    units = metrics["units"]
    tr = metrics["transient_s"]
    scale = f"1 paper unit = {units['paper_unit_m'] * 1e3:g} mm"
    t = Table(title=f"{metrics['scenario']}: slave tracking ({scale}; max after t >= {tr:.3g} s)")
    for col in ("ctrl", "axis", "RMS (unit)", "max (unit)", "max (mm)", "overshoot", "settle (s)"):
        t.add_column(col, justify="left" if col in ("ctrl", "axis") else "right")
    for name, m in metrics["controllers"].items():
        for i, (ax, a) in enumerate(m["axes"].items()):
            t.add_row(
                name if i == 0 else "",
                ax,
                _fmt(a["rms_error"]),
                _fmt(a["max_abs_error_after_transient"], ".5f"),
                _fmt(a["max_abs_error_after_transient_mm"], ".3f"),
                _fmt(a["overshoot"], ".1%"),
                _fmt(a["settling_time_s"], ".3f"),
            )
        rel = m["relative_position_error"]
        t.add_row("", "|rel|", _fmt(rel["rms"]), _fmt(rel["max"], ".5f"), _fmt(m["relative_position_error_mm"]["max"], ".3f"), "", "")
        _no_tracking_rows(t, m, 7)
        _tail_rows(t, m, 7, mm=False)
    return t


def state_history_lines(metrics: dict) -> list[str]:
    """The safety supervisor's state history, one line per transition and controller (none for an unsupervised run)."""
    out = []
    for name, m in metrics.get("controllers", {}).items():
        sup = m.get("supervisor")
        if not sup:
            continue
        out.append(f"{name} supervisor: {sup['protective_stops']} protective stop(s); "
                   + ", ".join(f"{k} {v:.3f} s" for k, v in sup["time_in_state_s"].items()))
        for tr in sup["transitions"]:
            out.append(f"  t = {tr['t_s']:8.3f} s  {tr['from']} -> {tr['to']}" + (f": {tr['reason']}" if tr["reason"] else ""))
    return out
