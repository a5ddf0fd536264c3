"""The paper's figures 4-7 as PNG files, drawn from a :class:`~dualarm.sim.result.SimResult`.

Matplotlib is used through :class:`matplotlib.figure.Figure` and the Agg
canvas directly, so nothing here touches pyplot's global state or needs a
display.  Every ``fig*`` function takes the result and an output path, writes
one PNG and returns the path as a :class:`~pathlib.Path`.

Lengths are plotted in paper units (``result.unit_m`` metres each) with the
millimetre equivalent on a secondary axis where it helps; fig. 4 is drawn in
the world frame in metres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

DPI = 120
AXES = "xyz"

#: colours shared by all figures
C_MASTER = "tab:blue"
C_SLAVE = "tab:red"
C_REF = "0.55"
C_DMC = "tab:blue"
C_PID = "tab:orange"
C_PRED = "tab:green"

#: the paper's tracking band (paper units) and the horizon of fig. 6 (s)
PAPER_BAND_UNITS = 0.05
FIG6_WINDOW_S = 1.0

FIGURE_FILES = {
    "fig4_arms": "fig4_arms.png",
    "fig5_prediction": "fig5_prediction.png",
    "fig6_dmc_vs_pid": "fig6_dmc_vs_pid.png",
    "fig7_error": "fig7_error.png",
    "fig8_limits": "fig8_limits.png",
    "fig9_seam_error": "fig9_seam_error.png",
}


# --------------------------------------------------------------------------- helpers


def _new_figure(width_in: float, height_in: float, **adjust) -> Figure:
    # a fixed layout (subplots_adjust) rather than "constrained": it renders
    # about twice as fast and these figures have a known, fixed arrangement
    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(**adjust)
    return fig


def _save(fig: Figure, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, format="png")
    return path


def _main_run(result):
    """The DMC run if there is one, else the first run."""
    if not result.runs:
        raise ValueError("the result holds no controller run")
    if "dmc" in result.runs:
        return result.runs["dmc"]
    return next(iter(result.runs.values()))


def _unit(result) -> float:
    u = float(getattr(result, "unit_m", 1.0) or 1.0)
    return u if u > 0 else 1.0


def _unit_name(result) -> str:
    """How lengths are labelled: paper units, or mm on a seam (unit 1 mm)."""
    return "mm" if abs(_unit(result) - 1e-3) < 1e-15 else "paper units"


def _label(name: str) -> str:
    return name.upper()


def _mm_axis(ax, unit_m: float) -> None:
    """A secondary y axis on the right in millimetres for an axis in paper units."""
    f = unit_m * 1e3
    sec = ax.secondary_yaxis("right", functions=(lambda v: v * f, lambda v: v / f))
    sec.set_ylabel("mm")


def _stacked_axes(fig: Figure):
    return fig.subplots(3, 1, sharex=True)


def _transient_s(result) -> float | None:
    """The result's transient end (s), else ``scenario.run.transient_s``, else None."""
    tr = getattr(result, "transient_s", None)
    if tr is not None:
        return float(tr)
    try:
        return float(result.scenario.run.transient_s)
    except (AttributeError, TypeError, ValueError):
        return None


def _to_world(cell, p_task: np.ndarray) -> np.ndarray:
    T = np.asarray(cell.T_w_task, dtype=float)
    return np.asarray(p_task, dtype=float) @ T[:3, :3].T + T[:3, 3]


# --------------------------------------------------------------------------- fig. 4


def _instant_indices(t: np.ndarray, instants_s) -> list[int]:
    if instants_s is None:
        instants_s = np.linspace(t[0], t[-1], 4)
    idx = [int(np.argmin(np.abs(t - float(s)))) for s in np.atleast_1d(instants_s)]
    return sorted(dict.fromkeys(idx))


def fig4_arms(result, path, instants_s=None) -> Path:
    """Fig. 4: both arms in 3D at a few instants, with the master-end and slave-tool paths.

    Drawn for the ``"dmc"`` run (else the first run).  ``instants_s`` are the
    times (s) at which the arms are drawn (nearest samples); by default four
    instants spread evenly over the run.  Earlier instants are drawn fainter.
    The left panel shows the whole cell in world coordinates (m), the right
    panel a close-up of the two end paths in the task frame (paper units).
    """
    run = _main_run(result)
    cell = getattr(result, "cell", None)
    unit = _unit(result)
    t = np.asarray(run.t_s, dtype=float)
    idx = _instant_indices(t, instants_s)
    alphas = np.linspace(0.3, 1.0, len(idx)) if len(idx) > 1 else np.array([1.0])

    fig = _new_figure(12.0, 6.0, left=0.0, right=0.96, bottom=0.04, top=0.9, wspace=0.08)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2, projection="3d")

    # ---- left: the cell in the world frame
    pts_all = []
    if cell is not None:
        for n, (k, a) in enumerate(zip(idx, alphas)):
            pm = np.asarray(cell.master.link_points(run.q_master[k]), dtype=float)
            ps = np.asarray(cell.slave.link_points(run.q_slave[k]), dtype=float)
            pts_all += [pm, ps]
            last = n == len(idx) - 1
            ax.plot(pm[:, 0], pm[:, 1], pm[:, 2], "-o", color=C_MASTER, alpha=a, lw=2.0, ms=3,
                    label="master arm" if last else None)
            ax.plot(ps[:, 0], ps[:, 1], ps[:, 2], "-o", color=C_SLAVE, alpha=a, lw=2.0, ms=3,
                    label="slave arm" if last else None)
        me = _to_world(cell, run.master_actual)
        st = _to_world(cell, run.actual)
        pts_all += [me, st]
        ax.plot(me[:, 0], me[:, 1], me[:, 2], color="navy", lw=1.2, label="master end path")
        ax.plot(st[:, 0], st[:, 1], st[:, 2], color="darkred", lw=1.2, ls="--", label="slave tool path")
        P = np.vstack(pts_all)
        lo, hi = P.min(axis=0), P.max(axis=0)
        ctr, span = 0.5 * (lo + hi), np.maximum(hi - lo, 1e-3)
        half = 0.5 * span.max() * 1.05
        # a cube around the drawing (equal scales on all three axes)
        ax.set_xlim(ctr[0] - half, ctr[0] + half)
        ax.set_ylim(ctr[1] - half, ctr[1] + half)
        ax.set_zlim(max(lo[2] - 0.05 * half, ctr[2] - half), max(lo[2] - 0.05 * half, ctr[2] - half) + 2 * half)
        ax.set_box_aspect((1, 1, 1))
        ax.legend(loc="upper left", fontsize=8)
        ax.text2D(0.98, 0.98, "instants (faint \u2192 solid): " + ", ".join(f"{t[k]:.2f}" for k in idx) + " s",
                  transform=ax.transAxes, fontsize=8, ha="right", va="top")
        ax.set_title("arms at selected instants (world frame)", fontsize=10)
    else:
        ax.text2D(0.5, 0.5, "no cell in the result:\narms not drawn", ha="center", va="center", transform=ax.transAxes)
        ax.set_title("arms (not available)", fontsize=10)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=22, azim=-60)

    # ---- right: close-up of the end paths, task frame, paper units
    me_t = np.asarray(run.master_actual, dtype=float) / unit
    st_t = np.asarray(run.actual, dtype=float) / unit
    rf_t = np.asarray(run.reference, dtype=float) / unit
    ax2.plot(rf_t[:, 0], rf_t[:, 1], rf_t[:, 2], color=C_REF, lw=3.0, alpha=0.6, label="slave reference")
    ax2.plot(me_t[:, 0], me_t[:, 1], me_t[:, 2], color="navy", lw=1.2, label="master end")
    ax2.plot(st_t[:, 0], st_t[:, 1], st_t[:, 2], color="darkred", lw=1.2, ls="--", label="slave tool")
    for k, a in zip(idx, alphas):
        ax2.scatter(*me_t[k], color=C_MASTER, alpha=a, s=18)
        ax2.scatter(*st_t[k], color=C_SLAVE, alpha=a, s=18)
    ax2.scatter(*st_t[0], color="k", marker="x", s=30, label="slave start")
    Q = np.vstack([me_t, st_t, rf_t])
    lo, hi = Q.min(axis=0), Q.max(axis=0)
    ctr = 0.5 * (lo + hi)
    half = 0.5 * max(float((hi - lo).max()), 1e-6) * 1.05
    ax2.set_xlim(ctr[0] - half, ctr[0] + half)
    ax2.set_ylim(ctr[1] - half, ctr[1] + half)
    ax2.set_zlim(ctr[2] - half, ctr[2] + half)
    ax2.set_box_aspect((1, 1, 1))
    un = _unit_name(result)
    ax2.set_xlabel(f"x ({un})")
    ax2.set_ylabel(f"y ({un})")
    ax2.set_zlabel(f"z ({un})")
    ax2.legend(loc="upper left", fontsize=8)
    ax2.set_title(f"end paths (task frame, 1 unit = {unit * 1e3:g} mm)", fontsize=10)
    ax2.view_init(elev=22, azim=-60)

    fig.suptitle(f"Fig. 4  Master and slave arms during the task ({_label(run.controller)} run)")
    return _save(fig, path)


# --------------------------------------------------------------------------- fig. 5


def fig5_prediction(result, path, max_fans: int = 8) -> Path:
    """Fig. 5: actual slave-tool trajectory vs the DMC's one-step prediction, per axis.

    Solid: actual y(k); dotted: one-step prediction y(k|k-1); thin grey: the
    reference.  Up to ``max_fans`` stored horizon predictions
    ``y(k+1..k+P|k)`` are drawn as faint thin lines.
    """
    run = _main_run(result)
    unit = _unit(result)
    t = np.asarray(run.t_s, dtype=float)
    pred = np.asarray(run.predicted, dtype=float)
    has_pred = bool(np.isfinite(pred).any())
    pred_label = "predicted y(k|k-1)"
    if has_pred:
        d = pred[1:] - np.asarray(run.actual, dtype=float)[1:]
        ok = np.all(np.isfinite(d), axis=1)
        if ok.any():
            rms_mm = float(np.sqrt(np.mean(np.sum(d[ok] ** 2, axis=1)))) * 1e3
            pred_label += f"; rms |y(k|k-1) - y(k)|: {rms_mm:.2g} mm over the run"
            tr = _transient_s(result)
            late = ok & (t[1:] >= tr - 1e-12) if tr is not None else None
            if late is not None and late.any():
                rms_late = float(np.sqrt(np.mean(np.sum(d[late] ** 2, axis=1)))) * 1e3
                pred_label += f", {rms_late:.2g} mm after {tr:g} s"
    snaps = dict(getattr(run, "prediction_snapshots", {}) or {})
    keys = sorted(snaps)
    if len(keys) > max_fans > 0:
        keys = [keys[i] for i in np.unique(np.linspace(0, len(keys) - 1, max_fans).round().astype(int))]

    fig = _new_figure(9.0, 8.0, left=0.1, right=0.9, bottom=0.07, top=0.94, hspace=0.08)
    axs = _stacked_axes(fig)
    for i, ax in enumerate(axs):
        ax.plot(t, run.reference[:, i] / unit, color=C_REF, lw=0.8, label="reference")
        ax.plot(t, run.actual[:, i] / unit, color=C_DMC, lw=1.6, label="actual y(k)")
        if has_pred:
            ax.plot(t, pred[:, i] / unit, color=C_PRED, lw=1.6, ls=":", label=pred_label)
        for n, k in enumerate(keys):
            fan = np.asarray(snaps[k], dtype=float)
            ts = t[0] + (k + 1 + np.arange(len(fan))) * float(result.period_s)
            ax.plot(ts, fan[:, i] / unit, color="tab:purple", lw=0.9, alpha=0.55,
                    label=f"horizon y(k+1..k+{len(fan)}|k)" if n == 0 else None)
        ax.set_ylabel(f"{AXES[i]} ({_unit_name(result)})")
        ax.grid(True, alpha=0.3)
        _mm_axis(ax, unit)
    axs[-1].set_xlabel("time (s)")
    axs[-1].set_xlim(t[0], t[-1])
    axs[1].legend(loc="center right", fontsize=8, ncol=1)
    note = "" if has_pred else f" (no prediction in the {_label(run.controller)} run)"
    fig.suptitle(f"Fig. 5  Actual and DMC-predicted slave trajectory{note}")
    return _save(fig, path)


# --------------------------------------------------------------------------- fig. 6


def fig6_dmc_vs_pid(result, path, window_s: float = FIG6_WINDOW_S) -> Path:
    """Fig. 6: reference, DMC and PID slave-tool positions over the first ``window_s`` (1 s).

    If the result has no ``"pid"`` run only DMC (or the first run) is drawn and
    the title says so.
    """
    main = _main_run(result)
    unit = _unit(result)
    pid = result.runs.get("pid")
    if pid is main:
        pid = None
    t = np.asarray(main.t_s, dtype=float)
    n = int(np.searchsorted(t, t[0] + window_s + 1e-9))
    n = max(n, 2)

    fig = _new_figure(9.0, 8.0, left=0.1, right=0.9, bottom=0.07, top=0.94, hspace=0.08)
    axs = _stacked_axes(fig)
    for i, ax in enumerate(axs):
        ax.plot(t[:n], main.reference[:n, i] / unit, color=C_REF, lw=2.5, alpha=0.8, label="reference")
        ax.plot(t[:n], main.actual[:n, i] / unit, color=C_DMC, lw=1.4, label=_label(main.controller))
        if pid is not None:
            m = min(n, len(pid.t_s))
            ax.plot(pid.t_s[:m], pid.actual[:m, i] / unit, color=C_PID, lw=1.4, ls="--", label="PID")
        ax.set_ylabel(f"{AXES[i]} ({_unit_name(result)})")
        ax.grid(True, alpha=0.3)
        _mm_axis(ax, unit)
    axs[-1].set_xlabel("time (s)")
    axs[-1].set_xlim(t[0], t[n - 1])
    axs[0].legend(loc="best", fontsize=8)
    if pid is not None:
        title = f"Fig. 6  DMC vs PID tracking, first {window_s:g} s"
    else:
        missing = "PID" if "pid" not in result.runs else "DMC"
        title = f"Fig. 6  {_label(main.controller)} tracking, first {window_s:g} s (no {missing} run in this result)"
    fig.suptitle(title)
    return _save(fig, path)


# --------------------------------------------------------------------------- fig. 7


def fig7_error(result, path) -> Path:
    """Fig. 7: tracking error reference - actual per axis, with the paper's +-0.05 band.

    DMC solid (PID dashed if present); the band is drawn as horizontal dashed
    lines and the end of the transient (``scenario.run.transient_s``) as a
    vertical line.  The left column shows the whole run, the right column the
    steady part after the transient on a scale that makes the band visible.
    """
    main = _main_run(result)
    unit = _unit(result)
    runs = [main] + [r for r in result.runs.values() if r is not main]
    styles = {"dmc": (C_DMC, "-"), "pid": (C_PID, "--")}
    extra = ["tab:green", "tab:purple", "tab:brown"]
    tr = _transient_s(result)

    fig = _new_figure(12.0, 8.0, left=0.07, right=0.93, bottom=0.07, top=0.91, hspace=0.08, wspace=0.12)
    axs = fig.subplots(3, 2, sharex="col", gridspec_kw={"width_ratios": [1.0, 1.3]})
    paper_path = _unit_name(result) != "mm"  # the paper's band means nothing on a seam
    band = PAPER_BAND_UNITS if paper_path else 0.0
    for i in range(3):
        ax_full, ax_zoom = axs[i]
        zmax = band if paper_path else 1e-6
        for j, r in enumerate(runs):
            col, ls = styles.get(r.controller, (extra[j % len(extra)], "-."))
            t = np.asarray(r.t_s, dtype=float)
            e = (np.asarray(r.reference, dtype=float)[:, i] - np.asarray(r.actual, dtype=float)[:, i]) / unit
            for ax in (ax_full, ax_zoom):
                ax.plot(t, e, color=col, ls=ls, lw=1.3, label=_label(r.controller))
            if tr is not None:
                after = t >= tr - 1e-12
                if after.any():
                    zmax = max(zmax, float(np.nanmax(np.abs(e[after]))))
            if tr is None or not np.any(t >= tr - 1e-12):
                zmax = max(zmax, float(np.nanmax(np.abs(e))))
        for ax in (ax_full, ax_zoom):
            if paper_path:
                ax.axhline(band, color="k", ls="--", lw=0.9, label=f"paper band \u00b1{band:g}")
                ax.axhline(-band, color="k", ls="--", lw=0.9)
            ax.axhline(0.0, color="0.6", lw=0.6)
            if tr is not None:
                ax.axvline(tr, color="tab:gray", ls="-.", lw=1.0, label=f"transient end {tr:.3g} s")
            ax.grid(True, alpha=0.3)
        ax_full.set_ylabel(f"e_{AXES[i]} ({_unit_name(result)})")
        tmax = max(float(r.t_s[-1]) for r in runs)
        t0 = tr if tr is not None else float(main.t_s[0])
        ax_zoom.set_xlim(t0 - 0.02 * (tmax - t0), tmax)
        ax_zoom.set_ylim(-1.3 * zmax, 1.3 * zmax)
        _mm_axis(ax_zoom, unit)
        ax_full.set_xlim(float(main.t_s[0]), tmax)
    axs[0, 0].set_title("whole run", fontsize=10)
    axs[0, 1].set_title("after the transient (zoomed)", fontsize=10)
    axs[-1, 0].set_xlabel("time (s)")
    axs[-1, 1].set_xlabel("time (s)")
    axs[0, 1].legend(loc="upper right", fontsize=8, ncol=2)
    fig.suptitle("Fig. 7  Tracking error (reference \u2212 actual)"
                 + ("" if "pid" in result.runs else " (no PID run in this result)"))
    return _save(fig, path)


# --------------------------------------------------------------------------- fig. 8


def fig8_limits(result, path) -> Path:
    """Commands against their limits, and the torch orientation error, for every run.

    Top: the fastest command axis, |du|/T (m/s), with the scenario's torch
    speed limit; middle: the fastest joint command (rad/s) with the joint speed
    limit; bottom: the angle between torch and its desired orientation (deg).
    """
    sc = getattr(result, "scenario", None)
    lim = getattr(sc, "limits", None)
    T = float(result.period_s)
    fig = _new_figure(9.0, 8.0, left=0.13, right=0.95, bottom=0.07, top=0.93, hspace=0.12)
    axs = _stacked_axes(fig)
    colors = [C_DMC, "tab:green", C_PID, "tab:purple", "tab:brown"]
    for j, (name, r) in enumerate(result.runs.items()):
        col = colors[j % len(colors)]
        t = np.asarray(r.t_s, dtype=float)
        cmd = np.asarray(r.command, dtype=float)[:-1]
        v = np.abs(np.diff(cmd, axis=0)).max(axis=1) / T
        axs[0].plot(t[1:-1], np.maximum(v, 1e-3), color=col, lw=1.1, label=_label(name))
        qc = getattr(r, "q_slave_command", None)
        if qc is not None:
            qd = np.abs(np.diff(np.asarray(qc)[:-1], axis=0)).max(axis=1) / T
            axs[1].plot(t[1:-1], np.maximum(qd, 1e-3), color=col, lw=1.1, label=_label(name))
        oe = getattr(r, "orientation_error_rad", None)
        if oe is not None:
            axs[2].plot(t, np.degrees(oe), color=col, lw=1.1, label=_label(name))
    if lim is not None and getattr(lim, "slave_speed_m_s", None) is not None:
        axs[0].axhline(lim.slave_speed_m_s, color="k", ls="--", lw=1.0, label="torch speed limit")
    vmax = getattr(getattr(sc, "servo", None), "max_velocity_rad_s", None)
    if vmax is not None:
        axs[1].axhline(vmax, color="k", ls="--", lw=1.0, label="joint speed limit")
    for ax in axs[:2]:
        ax.set_yscale("log")
        ax.set_ylim(bottom=1e-2)
    axs[0].set_ylabel("max axis command\nspeed (m/s)")
    axs[1].set_ylabel("max joint command\nspeed (rad/s)")
    axs[2].set_ylabel("orientation\nerror (deg)")
    axs[-1].set_xlabel("time (s)")
    for ax in axs:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=8)
    fig.suptitle("Commands against their limits, and torch orientation error")
    return _save(fig, path)


# --------------------------------------------------------------------------- fig. 9


def fig9_seam_error(result, path) -> Path:
    """Torch-to-seam errors along the seam: relative position (mm) and orientation (deg) against the distance welded (mm).

    Only for a seam (``result.cell.seam_s_m``); the start ramp is shaded.
    """
    cell = getattr(result, "cell", None)
    s_m = getattr(cell, "seam_s_m", None)
    if s_m is None:
        raise ValueError("not a seam scenario: no arc length to plot against")
    tr = _transient_s(result)
    fig = _new_figure(10.0, 6.5, left=0.1, right=0.96, bottom=0.09, top=0.92, hspace=0.12)
    ax_p, ax_o = fig.subplots(2, 1, sharex=True)
    colors = [C_DMC, "tab:green", C_PID, "tab:purple", "tab:brown"]
    s_mm = np.asarray(s_m) * 1e3
    for j, (name, r) in enumerate(result.runs.items()):
        col = colors[j % len(colors)]
        e = np.linalg.norm(np.asarray(r.reference) - np.asarray(r.actual), axis=1) * 1e3
        ax_p.plot(s_mm, e, color=col, lw=1.0, label=_label(name))
        if getattr(r, "orientation_error_rad", None) is not None:
            ax_o.plot(s_mm, np.degrees(r.orientation_error_rad), color=col, lw=1.0, label=_label(name))
    if tr is not None:
        k = min(int(round(tr / float(result.period_s))), len(s_mm) - 1)
        for ax in (ax_p, ax_o):
            ax.axvspan(s_mm[0], s_mm[k], color="0.85", label="start ramp")
    ax_p.set_ylabel("|torch - desired| (mm)")
    ax_o.set_ylabel("orientation error (deg)")
    ax_o.set_xlabel("distance along the seam (mm)")
    for ax in (ax_p, ax_o):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    name = getattr(getattr(result, "scenario", None), "name", "")
    fig.suptitle(f"Torch error along the seam {name}".rstrip())
    return _save(fig, path)


# --------------------------------------------------------------------------- all


def write_figures(result, out_dir) -> dict[str, Path]:
    """Write figures 4-8 (and 9 for a seam) into ``out_dir`` (created if needed); returns name -> path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    funcs = {
        "fig4_arms": fig4_arms,
        "fig5_prediction": fig5_prediction,
        "fig6_dmc_vs_pid": fig6_dmc_vs_pid,
        "fig7_error": fig7_error,
        "fig8_limits": fig8_limits,
    }
    if getattr(getattr(result, "cell", None), "seam_s_m", None) is not None:
        funcs["fig9_seam_error"] = fig9_seam_error
    return {name: f(result, out / FIGURE_FILES[name]) for name, f in funcs.items()}


__all__ = ["fig4_arms", "fig5_prediction", "fig6_dmc_vs_pid", "fig7_error", "fig8_limits", "fig9_seam_error", "write_figures", "FIGURE_FILES"]
