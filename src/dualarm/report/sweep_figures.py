"""Figures of a sweep (PNG): the metric against each grid axis, a heatmap of two axes, a histogram of a Monte-Carlo.

What they show is computed in :mod:`dualarm.report.sweep_data` (the HTML
report draws the same numbers).  Every figure carries a "no tracking" line
(or panel): the error a slave following the master's plan only would have,
so that what the tracking buys is in view.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dualarm.report.sweep_data import (
    NO_TRACKING,
    banded,
    columns,
    curves,
    heatmap,
    histogram,
    label,
)

__all__ = ["NO_TRACKING", "write_sweep_figures"]


def _save(fig, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def _colors(view) -> dict:
    import matplotlib.pyplot as plt

    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    out = {c: cycle[i % len(cycle)] for i, c in enumerate(view.controllers)}
    out[NO_TRACKING] = "0.45"
    return out


def write_sweep_figures(table, spec, out_dir) -> list[str]:
    """Write the sweep's PNG figures into ``out_dir``; returns the file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = table.to_pydict()
    cols = columns(d, spec)
    if cols is None:
        return []
    out_dir = Path(out_dir)
    written = []
    colors = _colors(spec)
    title = f"{Path(spec.source).name}: {spec.scenario_ref}"
    band = banded(spec)
    for cv in curves(spec, d, cols):
        k = cv["axis"]
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        for s in cv["series"]:
            color = colors[s["name"]]
            ax.plot(cv["x"], s["p50"], "--" if s["no_tracking"] else "-", marker="o", ms=3.5, color=color,
                    label=f"{s['name']} (median)")
            if band:
                ax.fill_between(cv["x"], s["p5"], s["p95"], color=color, alpha=0.18, lw=0)
        note = ", ".join(f"{c}: {n} failed" for c, n in cv["failed"].items() if n)
        ax.set_xlabel(k)
        ax.set_ylabel(label(cols.metric))
        ax.set_title(title + (" (band: p5-p95)" if band else ""), fontsize=10)
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=8, title=note or None, title_fontsize=8)
        fig.tight_layout()
        name = f"sweep_{k.replace('.', '_')}.png"
        _save(fig, out_dir / name)
        plt.close(fig)
        written.append(name)
    hm = heatmap(spec, d, cols)
    if hm is not None:
        ka, kb, xa, xb, vmax = hm["x_axis"], hm["y_axis"], hm["x"], hm["y"], hm["vmax"]
        n = len(hm["panels"])
        fig, axs = plt.subplots(1, n, figsize=(4.2 * n + 1.5, 4.4), squeeze=False, layout="constrained")
        for n_ax, (ax, panel) in enumerate(zip(axs[0], hm["panels"])):
            g = panel["z"]
            im = ax.imshow(g, origin="lower", aspect="auto", cmap="viridis", vmin=0, vmax=vmax)
            ax.set_xticks(range(len(xa)), [f"{a:g}" for a in xa])
            ax.set_yticks(range(len(xb)), [f"{b:g}" for b in xb])
            ax.set_xlabel(ka)
            if n_ax == 0:
                ax.set_ylabel(kb)
            ax.set_title(panel["name"], fontsize=10)
            for i in range(len(xb)):
                for j in range(len(xa)):
                    if np.isfinite(g[i, j]):
                        ax.text(j, i, f"{g[i, j]:.3g}", ha="center", va="center", fontsize=7,
                                color="white" if g[i, j] < 0.6 * vmax else "black")
                    else:
                        ax.text(j, i, "failed", ha="center", va="center", fontsize=7, color="red")
        fig.colorbar(im, ax=axs[0].tolist(), label=f"median {label(cols.metric)}")
        fig.suptitle(title, fontsize=10)
        name = "sweep_heatmap.png"
        _save(fig, out_dir / name)
        plt.close(fig)
        written.append(name)
    hist = histogram(spec, d, cols)
    if hist is not None:
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        if hist["log"]:
            ax.set_xscale("log")
        for s in hist["series"]:
            ax.hist(s["values"], bins=hist["edges"], color=colors[s["name"]], alpha=0.55,
                    label=f"{s['name']}: median {s['p50']:.3g}, p95 {s['p95']:.3g}")
        ax.set_xlabel(label(cols.metric))
        ax.set_ylabel("runs")
        ax.set_title(f"{title}: {hist['n_ok']} runs", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        name = "sweep_histogram.png"
        _save(fig, out_dir / name)
        plt.close(fig)
        written.append(name)
    return written
