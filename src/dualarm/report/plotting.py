"""What the figures share: colours, layout, units, run styles and the moving-max envelope.

Matplotlib through :class:`matplotlib.figure.Figure` and the Agg canvas only
(no pyplot state, no display).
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
#: figs. 8 and 9 draw at most about this many points per curve (a moving max beyond)
ENVELOPE_POINTS = 500
#: fig. 7's zoomed column is drawn when it shows the steady error at least this much larger
ZOOM_GAIN = 2.0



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
    """A secondary y axis on the right in millimetres for an axis in paper units (none if the unit is 1 mm)."""
    if abs(unit_m - 1e-3) < 1e-15:
        return
    f = unit_m * 1e3
    sec = ax.secondary_yaxis("right", functions=(lambda v: v * f, lambda v: v / f))
    sec.set_ylabel("mm")


def _right(result) -> float:
    """The right edge of a figure's axes: room for the mm axis only where there is one."""
    return 0.96 if _unit_name(result) == "mm" else 0.9


def _stacked_axes(fig: Figure):
    return fig.subplots(3, 1, sharex=True)


def envelope(t, y, max_points: int = ENVELOPE_POINTS):
    """A moving maximum of ``y(t)`` for plotting: ``(t_env, y_env, window)``.

    With more than ``8 * max_points`` samples, the samples are cut into
    consecutive blocks of ``window = ceil(n / max_points)`` and each block is
    represented by its largest sample (its time and value, unchanged), so the
    largest value of the signal is kept exactly and no point is invented.
    Shorter signals come back as they are (``window`` = 1).  NaN samples are
    skipped (a block of NaN only gives NaN).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(y)
    if len(t) != n:
        raise ValueError(f"envelope: t has {len(t)} samples, y {n}")
    if max_points < 1:
        raise ValueError(f"envelope: max_points must be >= 1, got {max_points}")
    if n <= 8 * max_points:
        return t, y, 1
    w = -(-n // max_points)
    m = -(-n // w)
    padded = np.full(m * w, -np.inf)
    padded[:n] = np.where(np.isnan(y), -np.inf, y)
    idx = np.arange(m) * w + np.argmax(padded.reshape(m, w), axis=1)
    idx = np.minimum(idx, n - 1)
    return t[idx], y[idx], w


_EXTRA_COLOURS = ("tab:green", "tab:purple", "tab:brown", "tab:olive", "tab:cyan")


def _run_style(controller: str, j: int) -> tuple[str, str]:
    """(colour, line style) of the j-th run drawn: DMC blue solid, PID orange dashed, others in turn."""
    if controller == "dmc":
        return C_DMC, "-"
    if controller == "pid":
        return C_PID, "--"
    if j == 0:
        return C_DMC, "-"
    return _EXTRA_COLOURS[(j - 1) % len(_EXTRA_COLOURS)], "-."


def _env_label(label: str, window: int, period_s: float) -> str:
    return label if window <= 1 else f"{label} (max per {window * period_s * 1e3:.0f} ms)"


def _fmt_s(x: float) -> str:
    """A time (s) for a legend: three significant digits."""
    return f"{x:.3g}"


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
