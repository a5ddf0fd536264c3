"""Figures 8 and 9, beyond the paper's: commands against their limits, and the torch's error along a seam.

Both take a :class:`~dualarm.sim.result.SimResult`; ``draw_*`` returns the
:class:`~matplotlib.figure.Figure`, the other writes it as a PNG.  Long runs
are drawn as their moving maximum (:func:`dualarm.report.plotting.envelope`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from dualarm.report.plotting import _env_label, _label, _new_figure, _run_style, _save, _stacked_axes, _transient_s, envelope

# --------------------------------------------------------------------------- fig. 8


def draw_fig8_limits(result) -> Figure:
    """Fig. 8: commands against their limits, and the torch orientation error, for every run.

    Top: the fastest command axis, |du|/T (m/s), with the scenario's torch
    speed limit; middle: the fastest joint command (rad/s) with the joint speed
    limit; bottom: the angle between torch and its desired orientation (deg).
    A long run is drawn as its moving maximum (:func:`envelope`; the legend
    says over how long), which keeps every peak that could touch a limit.
    """
    sc = getattr(result, "scenario", None)
    lim = getattr(sc, "limits", None)
    T = float(result.period_s)
    fig = _new_figure(9.0, 8.0, left=0.13, right=0.95, bottom=0.07, top=0.93, hspace=0.12)
    axs = _stacked_axes(fig)
    for j, (name, r) in enumerate(result.runs.items()):
        col = _run_style(r.controller, j)[0]
        t = np.asarray(r.t_s, dtype=float)
        cmd = np.asarray(r.command, dtype=float)[:-1]
        v = np.abs(np.diff(cmd, axis=0)).max(axis=1) / T
        te, ve, w = envelope(t[1 : len(v) + 1], v)
        axs[0].plot(te, np.maximum(ve, 1e-3), color=col, lw=1.1, label=_env_label(_label(name), w, T))
        qc = getattr(r, "q_slave_command", None)
        if qc is not None:
            qd = np.abs(np.diff(np.asarray(qc)[:-1], axis=0)).max(axis=1) / T
            te, qe, w = envelope(t[1 : len(qd) + 1], qd)
            axs[1].plot(te, np.maximum(qe, 1e-3), color=col, lw=1.1, label=_env_label(_label(name), w, T))
        oe = getattr(r, "orientation_error_rad", None)
        if oe is not None:
            te, oee, w = envelope(t[: len(oe)], np.degrees(oe))
            axs[2].plot(te, oee, color=col, lw=1.1, label=_env_label(_label(name), w, T))
    if lim is not None and getattr(lim, "slave_speed_m_s", None) is not None:
        axs[0].axhline(lim.slave_speed_m_s, color="k", ls="--", lw=1.0, label=f"torch speed limit {lim.slave_speed_m_s:.3g} m/s")
    vmax = getattr(getattr(sc, "servo", None), "max_velocity_rad_s", None)
    if vmax is not None:
        axs[1].axhline(vmax, color="k", ls="--", lw=1.0, label=f"joint speed limit {vmax:.3g} rad/s")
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
    fig.suptitle("Fig. 8  Commands against their limits, and torch orientation error")
    return fig


def fig8_limits(result, path) -> Path:
    """Write :func:`draw_fig8_limits` as a PNG at ``path``; returns the path."""
    return _save(draw_fig8_limits(result), path)


# --------------------------------------------------------------------------- fig. 9


def draw_fig9_seam_error(result) -> Figure:
    """Fig. 9: torch-to-seam errors along the seam: relative position (mm) and orientation (deg) against the distance welded (mm).

    Only for a seam (``result.cell.seam_s_m``); the start ramp is shaded.  A
    long run is drawn as its moving maximum (:func:`envelope`), the worst
    error over each stretch of the seam.
    """
    cell = getattr(result, "cell", None)
    s_m = getattr(cell, "seam_s_m", None)
    if s_m is None:
        raise ValueError("not a seam scenario: no arc length to plot against")
    tr = _transient_s(result)
    T = float(result.period_s)
    fig = _new_figure(10.0, 6.5, left=0.1, right=0.96, bottom=0.09, top=0.92, hspace=0.12)
    ax_p, ax_o = fig.subplots(2, 1, sharex=True)
    s_mm = np.asarray(s_m) * 1e3
    for j, (name, r) in enumerate(result.runs.items()):
        col = _run_style(r.controller, j)[0]
        e = np.linalg.norm(np.asarray(r.reference) - np.asarray(r.actual), axis=1) * 1e3
        m = min(len(e), len(s_mm))
        se, ee, w = envelope(s_mm[:m], e[:m])
        ax_p.plot(se, ee, color=col, lw=1.0, label=_env_label(_label(name), w, T))
        if getattr(r, "orientation_error_rad", None) is not None:
            se, oe, w = envelope(s_mm[:m], np.degrees(r.orientation_error_rad[:m]))
            ax_o.plot(se, oe, color=col, lw=1.0, label=_env_label(_label(name), w, T))
    if tr is not None:
        k = min(int(round(tr / T)), len(s_mm) - 1)
        for ax in (ax_p, ax_o):
            ax.axvspan(s_mm[0], s_mm[k], color="0.85", label="start ramp")
    ax_p.set_ylabel("|torch - desired| (mm)")
    ax_o.set_ylabel("orientation error (deg)")
    ax_o.set_xlabel("distance along the seam (mm)")
    for ax in (ax_p, ax_o):
        ax.grid(True, alpha=0.3)
        ax.set_ylim(bottom=0.0)
        ax.legend(loc="upper right", fontsize=8)
    name = str(getattr(getattr(result, "scenario", None), "name", "") or "")
    if not name:
        where = "the seam"
    elif "seam" in name.lower():
        where = name
    else:
        where = f"the seam ({name})"
    fig.suptitle(f"Fig. 9  Torch error along {where}")
    return fig


def fig9_seam_error(result, path) -> Path:
    """Write :func:`draw_fig9_seam_error` as a PNG at ``path``; returns the path."""
    return _save(draw_fig9_seam_error(result), path)
