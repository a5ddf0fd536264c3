"""The paper's figures 4-7 (and 8-9, from :mod:`dualarm.report.figures_beyond`) as PNG files, drawn from a :class:`~dualarm.sim.result.SimResult`.

Matplotlib is used through :class:`matplotlib.figure.Figure` and the Agg
canvas directly, so nothing here touches pyplot's global state or needs a
display.  Every ``fig*`` function takes the result and an output path, writes
one PNG and returns the path as a :class:`~pathlib.Path`; the matching
``draw_fig*`` function (or :func:`draw_figure`) returns the
:class:`~matplotlib.figure.Figure` without writing it.

Lengths are plotted in paper units (``result.unit_m`` metres each) with the
millimetre equivalent on a secondary axis on the paper path (on a seam the
unit is the millimetre already); fig. 4 is drawn in the world frame in metres.
Long runs (figs. 8 and 9) are drawn as their moving maximum (see
:func:`envelope`), so that noise does not fill the plot.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from dualarm.report.figures_beyond import draw_fig8_limits, draw_fig9_seam_error, fig8_limits, fig9_seam_error
from dualarm.report.figures_faults import draw_fig10_faults, fig10_faults, supervised_runs
from dualarm.report.figures_forecast import draw_fig13_forecast, fig13_forecast, forecast_runs
from dualarm.report.figures_torques import draw_fig11_torques, fig11_torques, torque_runs
from dualarm.report.plotting import (
    AXES,
    C_DMC,
    C_MASTER,
    C_PRED,
    C_REF,
    C_SLAVE,
    ENVELOPE_POINTS,
    FIG6_WINDOW_S,
    PAPER_BAND_UNITS,
    ZOOM_GAIN,
    _fmt_s,
    _label,
    _main_run,
    _mm_axis,
    _new_figure,
    _right,
    _run_style,
    _save,
    _stacked_axes,
    _to_world,
    _transient_s,
    _unit,
    _unit_name,
    envelope,
)

FIGURE_FILES = {
    "fig4_arms": "fig4_arms.png",
    "fig5_prediction": "fig5_prediction.png",
    "fig6_dmc_vs_pid": "fig6_dmc_vs_pid.png",
    "fig7_error": "fig7_error.png",
    "fig8_limits": "fig8_limits.png",
    "fig9_seam_error": "fig9_seam_error.png",
    "fig10_faults": "fig10_faults.png",
    "fig11_torques": "fig11_torques.png",
    "fig13_forecast": "fig13_forecast.png",
}

# --------------------------------------------------------------------------- fig. 4


def _instant_indices(t: np.ndarray, instants_s) -> list[int]:
    if instants_s is None:
        instants_s = np.linspace(t[0], t[-1], 4)
    idx = [int(np.argmin(np.abs(t - float(s)))) for s in np.atleast_1d(instants_s)]
    return sorted(dict.fromkeys(idx))


def draw_fig4_arms(result, instants_s=None) -> Figure:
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
    return fig


def fig4_arms(result, path, instants_s=None) -> Path:
    """Write :func:`draw_fig4_arms` as a PNG at ``path``; returns the path."""
    return _save(draw_fig4_arms(result, instants_s=instants_s), path)


# --------------------------------------------------------------------------- fig. 5


def draw_fig5_prediction(result, max_fans: int = 8) -> Figure:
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
                pred_label += f", {rms_late:.2g} mm after {_fmt_s(tr)} s"
    snaps = dict(getattr(run, "prediction_snapshots", {}) or {})
    keys = sorted(snaps)
    if len(keys) > max_fans > 0:
        keys = [keys[i] for i in np.unique(np.linspace(0, len(keys) - 1, max_fans).round().astype(int))]

    fig = _new_figure(9.0, 8.0, left=0.1, right=_right(result), bottom=0.07, top=0.94, hspace=0.08)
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
    return fig


def fig5_prediction(result, path, max_fans: int = 8) -> Path:
    """Write :func:`draw_fig5_prediction` as a PNG at ``path``; returns the path."""
    return _save(draw_fig5_prediction(result, max_fans=max_fans), path)


# --------------------------------------------------------------------------- fig. 6


def draw_fig6_dmc_vs_pid(result, window_s: float = FIG6_WINDOW_S) -> Figure:
    """Fig. 6: the reference and every run's slave-tool position over the first ``window_s`` (1 s).

    The DMC run (else the first) solid, PID dashed, any other run in its own
    colour; the title names the controllers drawn (the paper's "DMC vs PID"
    when those two ran, and says so when there is only one run).  When a run
    controls the pose, a fourth panel shows each run's orientation error
    (deg), where pose and position-only control differ.
    """
    main = _main_run(result)
    unit = _unit(result)
    runs = [main] + [r for r in result.runs.values() if r is not main]
    t = np.asarray(main.t_s, dtype=float)
    n = int(np.searchsorted(t, t[0] + window_s + 1e-9))
    n = max(n, 2)

    rot = any(getattr(r, "outputs", "position") == "pose" for r in runs) and all(
        getattr(r, "orientation_error_rad", None) is not None for r in runs
    )
    if rot:
        fig = _new_figure(9.0, 10.0, left=0.1, right=_right(result), bottom=0.06, top=0.95, hspace=0.08)
        axs = fig.subplots(4, 1, sharex=True)
        for j, r in enumerate(runs):
            col, ls = _run_style(r.controller, j)
            m = min(n, len(r.t_s))
            axs[3].plot(r.t_s[:m], np.degrees(r.orientation_error_rad[:m]), color=col, lw=1.4, ls=ls,
                        label=_label(r.controller))
        axs[3].set_ylabel("orientation\nerror (deg)")
        axs[3].grid(True, alpha=0.3)
        axs[3].legend(loc="best", fontsize=8)
    else:
        fig = _new_figure(9.0, 8.0, left=0.1, right=_right(result), bottom=0.07, top=0.94, hspace=0.08)
        axs = _stacked_axes(fig)
    for i, ax in enumerate(axs[:3]):
        ax.plot(t[:n], main.reference[:n, i] / unit, color=C_REF, lw=2.5, alpha=0.8, label="reference")
        for j, r in enumerate(runs):
            col, ls = _run_style(r.controller, j)
            m = min(n, len(r.t_s))
            ax.plot(r.t_s[:m], r.actual[:m, i] / unit, color=col, lw=1.4, ls=ls, label=_label(r.controller))
        ax.set_ylabel(f"{AXES[i]} ({_unit_name(result)})")
        ax.grid(True, alpha=0.3)
        _mm_axis(ax, unit)
    axs[-1].set_xlabel("time (s)")
    axs[-1].set_xlim(t[0], t[n - 1])
    axs[0].legend(loc="best", fontsize=8)
    names = [r.controller for r in runs]
    if "dmc" in names and "pid" in names and len(names) == 2:
        title = f"Fig. 6  DMC vs PID tracking, first {window_s:g} s"
    elif len(runs) > 1:
        title = f"Fig. 6  {' vs '.join(_label(c) for c in names)} tracking, first {window_s:g} s"
    else:  # the paper's comparison needs both; a seam preset runs one controller on purpose
        missing = "PID" if "pid" not in result.runs else "DMC"
        note = f" (no {missing} run in this result)" if _unit_name(result) != "mm" else ""
        title = f"Fig. 6  {_label(main.controller)} tracking, first {window_s:g} s{note}"
    fig.suptitle(title)
    return fig


def fig6_dmc_vs_pid(result, path, window_s: float = FIG6_WINDOW_S) -> Path:
    """Write :func:`draw_fig6_dmc_vs_pid` as a PNG at ``path``; returns the path."""
    return _save(draw_fig6_dmc_vs_pid(result, window_s=window_s), path)


# --------------------------------------------------------------------------- fig. 7


def draw_fig7_error(result) -> Figure:
    """Fig. 7: tracking error reference - actual per axis, with the paper's +-0.05 band.

    DMC solid (PID dashed if present); on the paper path the band is drawn as
    horizontal dashed lines; the end of the transient
    (``scenario.run.transient_s``) is a vertical line.  The left column shows
    the whole run; a right column shows the steady part after the transient,
    on a scale that makes the band visible, when it adds something: always on
    the paper path, elsewhere only when the whole run's error is at least
    ``ZOOM_GAIN`` times the steady one on some axis (on a seam whose start
    ramp is short the two columns would be the same plot).
    """
    main = _main_run(result)
    unit = _unit(result)
    runs = [main] + [r for r in result.runs.values() if r is not main]
    tr = _transient_s(result)
    paper_path = _unit_name(result) != "mm"  # the paper's band means nothing on a seam
    band = PAPER_BAND_UNITS if paper_path else 0.0

    errors = []  # [axis][run] -> (t, e)
    zmax = np.full(3, band if paper_path else 1e-6)
    full = np.zeros(3)
    for i in range(3):
        row = []
        for r in runs:
            t = np.asarray(r.t_s, dtype=float)
            e = (np.asarray(r.reference, dtype=float)[:, i] - np.asarray(r.actual, dtype=float)[:, i]) / unit
            row.append((t, e))
            full[i] = max(full[i], float(np.nanmax(np.abs(e))) if e.size else 0.0)
            after = t >= tr - 1e-12 if tr is not None else np.zeros(len(t), dtype=bool)
            zmax[i] = max(zmax[i], float(np.nanmax(np.abs(e[after] if after.any() else e))) if e.size else 0.0)
        errors.append(row)
    zoom = paper_path or bool(np.any(full > ZOOM_GAIN * zmax))

    if zoom:
        fig = _new_figure(12.0, 8.0, left=0.07, right=0.93, bottom=0.07, top=0.91, hspace=0.08, wspace=0.12)
        axs = fig.subplots(3, 2, sharex="col", gridspec_kw={"width_ratios": [1.0, 1.3]})
    else:
        fig = _new_figure(10.0, 8.0, left=0.09, right=0.96, bottom=0.07, top=0.92, hspace=0.08)
        axs = fig.subplots(3, 1, sharex=True)[:, None]
    tmax = max(float(r.t_s[-1]) for r in runs)
    for i in range(3):
        for j, (r, (t, e)) in enumerate(zip(runs, errors[i])):
            col, ls = _run_style(r.controller, j)
            for ax in axs[i]:
                ax.plot(t, e, color=col, ls=ls, lw=1.3 if zoom else 0.9, label=_label(r.controller))
        for ax in axs[i]:
            if paper_path:
                ax.axhline(band, color="k", ls="--", lw=0.9, label=f"paper band \u00b1{band:g}")
                ax.axhline(-band, color="k", ls="--", lw=0.9)
            ax.axhline(0.0, color="0.6", lw=0.6)
            if tr is not None:
                ax.axvline(tr, color="tab:gray", ls="-.", lw=1.0, label=f"transient end {_fmt_s(tr)} s")
            ax.grid(True, alpha=0.3)
        axs[i, 0].set_ylabel(f"e_{AXES[i]} ({_unit_name(result)})")
        axs[i, 0].set_xlim(float(main.t_s[0]), tmax)
        if zoom:
            ax_zoom = axs[i, 1]
            t0 = tr if tr is not None else float(main.t_s[0])
            ax_zoom.set_xlim(t0 - 0.02 * (tmax - t0), tmax)
            ax_zoom.set_ylim(-1.3 * zmax[i], 1.3 * zmax[i])
            _mm_axis(ax_zoom, unit)
    for ax in axs[-1]:
        ax.set_xlabel("time (s)")
    if zoom:
        axs[0, 0].set_title("whole run", fontsize=10)
        axs[0, 1].set_title("after the transient (zoomed)", fontsize=10)
    axs[0, -1].legend(loc="upper right", fontsize=8, ncol=2)
    note = " (no PID run in this result)" if paper_path and len(runs) == 1 and "pid" not in result.runs else ""
    fig.suptitle("Fig. 7  Tracking error (reference \u2212 actual)" + note)
    return fig


def fig7_error(result, path) -> Path:
    """Write :func:`draw_fig7_error` as a PNG at ``path``; returns the path."""
    return _save(draw_fig7_error(result), path)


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
    if supervised_runs(result):  # faults and the safety supervisor
        funcs["fig10_faults"] = fig10_faults
    if torque_runs(result):  # the physics plant
        funcs["fig11_torques"] = fig11_torques
    if forecast_runs(result):  # the Kalman estimator
        funcs["fig13_forecast"] = fig13_forecast
    return {name: f(result, out / FIGURE_FILES[name]) for name, f in funcs.items()}


DRAW = {
    "fig4_arms": draw_fig4_arms,
    "fig5_prediction": draw_fig5_prediction,
    "fig6_dmc_vs_pid": draw_fig6_dmc_vs_pid,
    "fig7_error": draw_fig7_error,
    "fig8_limits": draw_fig8_limits,
    "fig9_seam_error": draw_fig9_seam_error,
}


def draw_figure(name: str, result, **kwargs) -> Figure:
    """The :class:`~matplotlib.figure.Figure` of figure ``name`` (a key of ``FIGURE_FILES``), not written."""
    if name == "fig10_faults":  # supervised runs only (faults, supervisor.enabled)
        return draw_fig10_faults(result, **kwargs)
    if name == "fig11_torques":  # physics-plant runs only
        return draw_fig11_torques(result, **kwargs)
    if name == "fig13_forecast":  # the Kalman estimator only
        return draw_fig13_forecast(result, **kwargs)
    if name not in DRAW:
        raise ValueError(f"unknown figure {name!r}; choose one of {', '.join(DRAW)}")
    return DRAW[name](result, **kwargs)


__all__ = [
    "ENVELOPE_POINTS", "FIGURE_FILES", "draw_figure", "envelope", "write_figures",
    "fig4_arms", "fig5_prediction", "fig6_dmc_vs_pid", "fig7_error", "fig8_limits", "fig9_seam_error",
    "draw_fig4_arms", "draw_fig5_prediction", "draw_fig6_dmc_vs_pid", "draw_fig7_error", "draw_fig8_limits",
    "draw_fig9_seam_error",
]
