"""The short summary table printed after a run (rich)."""

from __future__ import annotations

from rich.table import Table


def _fmt(v, spec: str = ".4f") -> str:
    return "-" if v is None else format(v, spec)


def summary_table(metrics: dict) -> Table:
    """One row per controller and axis, and one for the relative-position error and the step time."""
    units = metrics["units"]
    tr = metrics["transient_s"]
    scale = "lengths in mm" if units.get("length") == "mm" else f"1 paper unit = {units['paper_unit_m'] * 1e3:g} mm"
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
        st = m["step_time_us"]
        t.add_row("", "|rel|", _fmt(rel["rms"]), _fmt(rel["max"], ".5f"), _fmt(m["relative_position_error_mm"]["max"], ".3f"), "", "")
        rot = m.get("orientation_error_deg")
        if rot is not None:
            t.add_row("", "rot (deg)", _fmt(rot["rms"]), _fmt(rot["max"], ".5f"), "", "", "")
        lim = m.get("limits", {})
        if lim.get("qp_fallbacks"):
            t.add_row("", "QP", f"{lim['qp_fallbacks']} fallbacks", "", "", "", "")
        t.add_row("", "step", f"{st['median']:.1f} us", f"p99 {st['p99']:.1f} us", "", "", "", end_section=True)
    return t
