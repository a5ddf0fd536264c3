"""Figure 10: the torch-to-seam error through the injected faults, with the supervisor's states.

Drawn for a supervised run (``ControllerRun.supervisor_state`` not None):
the error of every such run on a log axis (moving maximum for long runs), the
fault windows as labelled bands above it, and the first run's supervisor
states shaded behind (hold amber, protective stop red).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from dualarm.coordination.supervisor import HOLD, PROTECTIVE_STOP
from dualarm.report.plotting import _env_label, _label, _new_figure, _run_style, _save, envelope

FILE = "fig10_faults.png"
STATE_COLOURS = {HOLD: ("#f5c242", "hold"), PROTECTIVE_STOP: ("#e05050", "protective stop")}


def supervised_runs(result) -> dict:
    """The runs of ``result`` that have a supervisor record."""
    return {n: r for n, r in result.runs.items() if getattr(r, "supervisor_state", None) is not None}


def _spans(mask: np.ndarray):
    """(start, stop) index pairs of the True runs of ``mask``."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))


def draw_fig10_faults(result) -> Figure:
    """Fig. 10 of a supervised run (see the module docstring)."""
    runs = supervised_runs(result)
    if not runs:
        raise ValueError("no supervised run: fig. 10 needs [[faults]] or supervisor.enabled")
    sc = result.scenario
    T = float(result.period_s)
    fig = _new_figure(11.0, 5.2, left=0.08, right=0.98, bottom=0.11, top=0.86)
    ax = fig.add_subplot(1, 1, 1)
    first = next(iter(runs.values()))
    t = np.asarray(first.t_s, dtype=float)
    st = np.asarray(first.supervisor_state)
    for code, (col, _) in STATE_COLOURS.items():
        for a, b in _spans(st == code):
            ax.axvspan(t[a], t[min(b, len(t) - 1)], color=col, alpha=0.35, lw=0, zorder=0)
    lo = np.inf
    for j, (name, r) in enumerate(runs.items()):
        e = np.linalg.norm(np.asarray(r.error), axis=1) * 1e3
        te, ee, w = envelope(np.asarray(r.t_s, dtype=float), e)
        ee = np.maximum(ee, 1e-4)
        lo = min(lo, float(np.percentile(ee, 5)))
        ax.plot(te, ee, color=_run_style(r.controller, j)[0], lw=1.1, label=_env_label(_label(name), w, T), zorder=3)
    ax.set_yscale("log")
    ax.set_ylim(max(lo / 2, 1e-3), None)
    top = ax.get_ylim()[1]
    end = float(t[-1])
    for i, f in enumerate(sc.faults):
        a = f.start_s
        b = min(f.end_s, end) if f.kind != "master_jump" else a
        if b > a:
            ax.axvspan(a, b, ymin=0.93, ymax=1.0, color="#4060c0", alpha=0.55, lw=0, zorder=2)
        else:
            ax.axvline(a, color="#4060c0", lw=1.2, ls="--", zorder=2)
        ax.text(a, top * 1.15, f.kind.replace("_", " "), rotation=30, fontsize=7.5, ha="left", va="bottom", clip_on=False)
    handles, labels = ax.get_legend_handles_labels()
    handles += [Patch(color=c, alpha=0.35) for c, _ in STATE_COLOURS.values()] + [Patch(color="#4060c0", alpha=0.55)]
    labels += [lab for _, lab in STATE_COLOURS.values()] + ["fault window"]
    ax.legend(handles, labels, fontsize=8, loc="lower right", ncol=2)
    ax.set_xlim(t[0], end)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|torch - seam| (mm)")
    ax.grid(True, which="both", alpha=0.25)
    sup = result.metrics.get("controllers", {}).get(next(iter(runs)), {}).get("supervisor", {}) if result.metrics else {}
    stops = sup.get("protective_stops")
    fig.suptitle(f"Fig. 10: {sc.name}: torch-to-seam error through the faults"
                 + (f" ({stops} protective stop{'s' if stops != 1 else ''})" if stops is not None else ""), y=0.985)
    return fig


def fig10_faults(result, path) -> object:
    """Write fig. 10 as a PNG; returns the path."""
    return _save(draw_fig10_faults(result), path)


__all__ = ["FILE", "draw_fig10_faults", "fig10_faults", "supervised_runs"]
