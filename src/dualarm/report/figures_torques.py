"""Figure 11: the joint torques of a physics-plant run against their limits.

Drawn when the runs carry torques (``[plant] kind = "mujoco"``): one panel
per joint, the slave's torque for every controller and the master's (the
same plan for every controller: the first run's), with the joint's torque
limit as dashed lines, and the peak as a fraction of the limit in each
panel's title.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from dualarm.report.plotting import _label, _new_figure, _run_style, _save

FILE = "fig11_torques.png"


def torque_runs(result) -> dict:
    """The runs of ``result`` that recorded joint torques (the physics plant)."""
    return {n: r for n, r in result.runs.items() if getattr(r, "torque_slave", None) is not None}


def draw_fig11_torques(result) -> Figure:
    """Fig. 11 (see the module docstring)."""
    runs = torque_runs(result)
    if not runs:
        raise ValueError('no joint torques: fig. 11 needs the physics plant ([plant] kind = "mujoco")')
    first = next(iter(runs.values()))
    lim_s, lim_m = (np.asarray(first.torque_limits[k], dtype=float) for k in ("slave", "master"))
    n = len(lim_s)
    fig = _new_figure(11.0, 1.45 * n + 0.9, left=0.08, right=0.98, bottom=0.06, top=0.93, hspace=0.55, wspace=0.18)
    for j in range(n):
        for col, (who, lim) in enumerate((("slave", lim_s), ("master", lim_m))):
            ax = fig.add_subplot(n, 2, 2 * j + col + 1)
            peak = 0.0
            items = runs.items() if who == "slave" else [(next(iter(runs)), first)]
            for i, (name, r) in enumerate(items):
                tau = np.asarray(r.torque_slave if who == "slave" else r.torque_master, dtype=float)[:, j]
                c, ls = _run_style(r.controller, i)
                ax.plot(r.t_s, tau, color=c if who == "slave" else "0.3", ls=ls, lw=0.9,
                        label=_label(name) if who == "slave" else "master (plan)")
                peak = max(peak, float(np.abs(tau).max()))
            for s in (1, -1):
                ax.axhline(s * lim[j], color="#c03030", ls="--", lw=0.9)
            ax.set_title(f"{who} joint {j + 1}: peak {peak:.1f} N m = {peak / lim[j]:.0%} of {lim[j]:g}", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(True, alpha=0.25)
            if j == 0 and col == 0:
                ax.legend(fontsize=7, loc="upper right")
            if j == n - 1:
                ax.set_xlabel("t (s)", fontsize=8)
    fig.suptitle(f"Fig. 11: {result.scenario.name}: joint torques (N m) against their limits (dashed)", y=0.985)
    return fig


def fig11_torques(result, path) -> object:
    """Write fig. 11 as a PNG; returns the path."""
    return _save(draw_fig11_torques(result), path)


__all__ = ["FILE", "draw_fig11_torques", "fig11_torques", "torque_runs"]
