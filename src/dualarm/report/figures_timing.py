"""The real-time loop's timing (``dualarm drive``): cycle times and start jitter against the period.

Left: histogram of each cycle's busy time (read both arms, observe, the
controller, actuate, both commands), log count; right: histogram of each
cycle's start against its ideal start (the previous ideal start + T; after
a stall, the stalled cycle's start), log count; the period T marked
on both, and the deadline misses and percentiles in the titles.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from dualarm.report.plotting import _new_figure, _save

FILE = "fig12_timing.png"


def draw_timing(start_s: np.ndarray, end_s: np.ndarray, ideal_s: np.ndarray, period_s: float, timing: dict) -> Figure:
    """The figure of one real-time run: each cycle's start, end and ideal start (s from the first start)."""
    ok = np.isfinite(start_s) & np.isfinite(end_s) & np.isfinite(ideal_s)
    cycle_ms = (end_s - start_s)[ok] * 1e3
    jitter_ms = (start_s - ideal_s)[ok] * 1e3
    T_ms = period_s * 1e3
    fig = _new_figure(10.0, 3.6, left=0.08, right=0.98, bottom=0.16, top=0.84, wspace=0.25)
    for i, (data, label, what) in enumerate(((cycle_ms, "cycle busy time (ms)", "cycle_time_s"),
                                             (jitter_ms, "start - ideal start (ms)", "start_jitter_s"))):
        ax = fig.add_subplot(1, 2, i + 1)
        hi = max(float(data.max()) if data.size else T_ms, 1.2 * T_ms)
        lo = min(0.0, float(data.min()) if data.size else 0.0)
        ax.hist(data, bins=np.linspace(lo, hi, 80), color="#3b6ea8", log=True)
        ax.axvline(T_ms, color="#e05050", lw=1.2, label=f"period T = {T_ms:g} ms")
        ax.set_xlabel(label)
        ax.set_ylabel("cycles")
        p = timing.get(what, {})
        ax.set_title(" ".join(f"{k} {1e3 * v:.3f}" for k, v in p.items() if v is not None) + " ms", fontsize=9)
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(f"real-time loop: {timing['cycles']} cycles at {1 / period_s:.0f} Hz, "
                 f"{timing['deadline_misses']} deadline misses ({100 * timing['deadline_miss_fraction']:.2f} %)", fontsize=10)
    return fig


def write_timing(start_s, end_s, ideal_s, period_s: float, timing: dict, out_dir) -> None:
    """fig12_timing.png into ``out_dir``."""
    _save(draw_timing(start_s, end_s, ideal_s, period_s, timing), out_dir / FILE)
