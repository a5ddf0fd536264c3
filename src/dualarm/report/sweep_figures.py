"""Figures of a sweep: the metric against each grid axis, a heatmap of two axes, a histogram of a Monte-Carlo.

Every figure carries a "no tracking" line (or panel): the error a slave
following the master's plan only would have (the master's unplanned motion
and any calibration error, which only the laser sees), so that what the
tracking buys is in view.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

NO_TRACKING = "no tracking (plan only)"


def _twin(metric: str) -> str | None:
    """The no-tracking column that compares with ``metric`` (None if none does)."""
    if metric.startswith("relative_position_error_mm."):
        return "no_tracking.max_mm" if metric.endswith(".max") else "no_tracking.rms_mm"
    return None


def _label(metric: str) -> str:
    names = {
        "relative_position_error_mm.rms": "torch position error RMS (mm)",
        "relative_position_error_mm.max": "torch position error max (mm)",
        "orientation_error_deg.max": "torch orientation error max (deg)",
    }
    return names.get(metric, metric)


def _save(fig, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def _scalar(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _colors():
    import matplotlib.pyplot as plt

    return plt.rcParams["axes.prop_cycle"].by_key()["color"]


def write_sweep_figures(table, spec, out_dir) -> list[str]:
    """Write the sweep's PNG figures into ``out_dir``; returns the file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = table.to_pydict()
    metric = spec.metric if spec.metric in d else "relative_position_error_mm.rms"
    if metric not in d:
        return []
    twin = _twin(metric)
    twin = twin if twin in d else None
    ok = np.array([s == "ok" for s in d["status"]])
    ctrl = np.array(d["controller"])
    val = np.array([np.nan if v is None else v for v in d[metric]], dtype=float)
    nt = np.array([np.nan if v is None else v for v in d[twin]], dtype=float) if twin else None
    first = ctrl == spec.controllers[0]  # the no-tracking error does not depend on the controller: one per run
    out_dir = Path(out_dir)
    written = []
    axes = [k for k in spec.grid if all(_scalar(v) for v in spec.grid[k]) and k in d]
    colors = _colors()
    title = f"{Path(spec.source).name}: {spec.scenario_ref}"
    for k in axes:
        xs = sorted(set(spec.grid[k]))
        col = np.array(d[k], dtype=float)
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        series = [(c, (ctrl == c) & ok, colors[i % len(colors)]) for i, c in enumerate(spec.controllers)]
        if nt is not None:
            series.append((NO_TRACKING, first & ok, "0.45"))
        for name, mask, color in series:
            y = nt if name == NO_TRACKING else val
            p5, p50, p95, fails = [], [], [], 0
            for x in xs:
                sel = mask & (col == x)
                v = y[sel]
                v = v[np.isfinite(v)]
                if v.size:
                    a, b, c_ = np.percentile(v, [5, 50, 95])
                else:
                    a = b = c_ = np.nan
                p5.append(a)
                p50.append(b)
                p95.append(c_)
            ls = "--" if name == NO_TRACKING else "-"
            ax.plot(xs, p50, ls, marker="o", ms=3.5, color=color, label=f"{name} (median)")
            if spec.runs > 1 or spec.random or len(spec.grid) > 1:
                ax.fill_between(xs, p5, p95, color=color, alpha=0.18, lw=0)
        fails = {c: int(np.sum((ctrl == c) & ~ok)) for c in spec.controllers}
        note = ", ".join(f"{c}: {n} failed" for c, n in fails.items() if n)
        ax.set_xlabel(k)
        ax.set_ylabel(_label(metric))
        ax.set_title(title + (" (band: p5-p95)" if spec.runs > 1 or spec.random or len(spec.grid) > 1 else ""), fontsize=10)
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=8, title=note or None, title_fontsize=8)
        fig.tight_layout()
        name = f"sweep_{k.replace('.', '_')}.png"
        _save(fig, out_dir / name)
        plt.close(fig)
        written.append(name)
    if len(axes) == 2:
        ka, kb = axes
        xa, xb = sorted(set(spec.grid[ka])), sorted(set(spec.grid[kb]))
        ca, cb = np.array(d[ka], dtype=float), np.array(d[kb], dtype=float)
        panels = [(c, (ctrl == c) & ok, val) for c in spec.controllers]
        if nt is not None:
            panels.append((NO_TRACKING, first & ok, nt))
        grids = []
        for _, mask, y in panels:
            g = np.full((len(xb), len(xa)), np.nan)
            for i, b in enumerate(xb):
                for j, a in enumerate(xa):
                    v = y[mask & (ca == a) & (cb == b)]
                    v = v[np.isfinite(v)]
                    if v.size:
                        g[i, j] = np.median(v)
            grids.append(g)
        finite = [g[np.isfinite(g)] for g in grids]
        vmax = max((float(f.max()) for f in finite if f.size), default=1.0)
        fig, axs = plt.subplots(1, len(panels), figsize=(4.2 * len(panels) + 1.5, 4.4), squeeze=False, layout="constrained")
        for n_ax, (ax, (name, _, _), g) in enumerate(zip(axs[0], panels, grids)):
            im = ax.imshow(g, origin="lower", aspect="auto", cmap="viridis", vmin=0, vmax=vmax)
            ax.set_xticks(range(len(xa)), [f"{a:g}" for a in xa])
            ax.set_yticks(range(len(xb)), [f"{b:g}" for b in xb])
            ax.set_xlabel(ka)
            if n_ax == 0:
                ax.set_ylabel(kb)
            ax.set_title(name, fontsize=10)
            for i in range(len(xb)):
                for j in range(len(xa)):
                    if np.isfinite(g[i, j]):
                        ax.text(j, i, f"{g[i, j]:.3g}", ha="center", va="center", fontsize=7,
                                color="white" if g[i, j] < 0.6 * vmax else "black")
                    else:
                        ax.text(j, i, "failed", ha="center", va="center", fontsize=7, color="red")
        fig.colorbar(im, ax=axs[0].tolist(), label=f"median {_label(metric)}")
        fig.suptitle(title, fontsize=10)
        name = "sweep_heatmap.png"
        _save(fig, out_dir / name)
        plt.close(fig)
        written.append(name)
    if not spec.grid:
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        series = [(c, (ctrl == c) & ok, val, colors[i % len(colors)]) for i, c in enumerate(spec.controllers)]
        if nt is not None:
            series.append((NO_TRACKING, first & ok, nt, "0.45"))
        allv = np.concatenate([y[m][np.isfinite(y[m])] for _, m, y, _ in series])
        if allv.size:
            hi = float(allv.max()) * 1.05 or 1.0
            lo = float(allv.min())
            log = lo > 0 and hi / lo > 20  # distributions an order of magnitude apart: a log axis shows both
            bins = np.geomspace(lo * 0.9, hi, 60) if log else np.linspace(0.0, hi, 50)
            if log:
                ax.set_xscale("log")
            for name, mask, y, color in series:
                v = y[mask]
                v = v[np.isfinite(v)]
                if not v.size:
                    continue
                p50, p95 = np.percentile(v, [50, 95])
                ax.hist(v, bins=bins, color=color, alpha=0.55, label=f"{name}: median {p50:.3g}, p95 {p95:.3g}")
        ax.set_xlabel(_label(metric))
        ax.set_ylabel("runs")
        n_ok = int(np.sum(first & ok))
        ax.set_title(f"{title}: {n_ok} runs", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        name = "sweep_histogram.png"
        _save(fig, out_dir / name)
        plt.close(fig)
        written.append(name)
    return written


__all__ = ["write_sweep_figures"]
