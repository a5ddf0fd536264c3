"""A video of the arms for slides and papers: ``DIR/arms.mp4`` (H.264, 1280x720) from a run directory.

The arms are rebuilt from ``scenario.json`` and moved by the recorded joint
angles (the same data as the HTML report's animation,
:func:`dualarm.report.html_data.scene_data`); matplotlib draws each frame on
an Agg canvas and the ffmpeg binary of ``imageio-ffmpeg`` (from PyPI)
encodes the raw frames.  A short run is slowed down so that the video lasts
at least :data:`MIN_VIDEO_S` seconds; the caption says by how much.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dualarm.errors import ConfigError

WIDTH, HEIGHT = 1280, 720
VIDEO_FPS = 30
#: a run shorter than this is slowed down (s of video)
MIN_VIDEO_S = 8.0
VIDEO_FILE = "arms.mp4"


def _frames_for_video(t: np.ndarray, max_frames: int | None) -> tuple[np.ndarray, float]:
    """Sample indices of the frames and the playback speed (1 = real time, 0.25 = four times slower)."""
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    speed = 1.0
    for v in (1.0, 0.5, 0.25, 0.1, 0.05):
        speed = v
        if duration / v >= MIN_VIDEO_S:
            break
    n = max(2, int(round(duration / speed * VIDEO_FPS)) + 1)
    if max_frames is not None:
        n = min(n, max_frames)
    idx = np.unique(np.round(np.linspace(0, len(t) - 1, min(n, len(t)))).astype(int))
    return idx, speed


def write_video(path, controller: str | None = None, max_frames: int | None = None) -> Path:
    """Write ``path/arms.mp4`` for the run directory ``path``; returns the file's path.

    ``controller``: the run to show (default: the first); ``max_frames``: a
    cap on the number of frames (tests use it to stay short).
    """
    import imageio_ffmpeg
    from matplotlib.figure import Figure

    from dualarm.report.html_data import build_cell_of, read_run_dir, run_colour, scene_data

    run = read_run_dir(path)
    names = list(run.controllers)
    if not names:
        raise ConfigError(f"{path}: metrics.json names no controller", "DIR", prefix=False)
    name = controller or names[0]
    if name not in names:
        raise ConfigError(f"--controller {name}: not in this run (it has {', '.join(names)})", "--controller", prefix=False)
    cell = build_cell_of(run)
    idx, speed = _frames_for_video(run.t, max_frames)
    sc = scene_data(run, cell, idx)
    if name not in sc["runs"]:
        raise ConfigError(f"{path}: no joint angles of {name} in timeseries.csv", "DIR", prefix=False)
    R = sc["runs"][name]
    box = sc["boxes"]["cell"]

    fig = Figure(figsize=(WIDTH / 100, HEIGHT / 100), dpi=100)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 0.72, 0.94), projection="3d")
    ax2 = fig.add_axes((0.74, 0.1, 0.24, 0.7))
    ax.set_xlim(*box[0])
    ax.set_ylim(*box[1])
    ax.set_zlim(*box[2])
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=20, azim=-50)
    plan = np.asarray(sc["plan"], dtype=float)
    ax.plot(plan[0], plan[1], plan[2], color="0.6", lw=3, label=sc["plan_label"])
    if "torch_path" in R:
        tp = np.asarray(R["torch_path"], dtype=float)
        ax.plot(tp[0], tp[1], tp[2], color="#d62728", lw=1.0, label="torch (actual)")

    def pts(flat):
        return np.asarray(flat, dtype=float).reshape(-1, 3).T

    m0, s0 = pts(R["master"][0]), pts(R["slave"][0])
    (lm,) = ax.plot(*m0, "-o", color="#1f4e9c", lw=5, ms=4, label="master arm")
    (ls,) = ax.plot(*s0, "-o", color="#c0392b", lw=5, ms=4, label="slave arm")
    (lt,) = ax.plot(*pts(R["torch"][0]), color="#222222", lw=3.5, label="torch")
    (ll,) = ax.plot(*pts(R["laser"][0]), color="#17a34a", lw=1.5, label="laser line of sight")
    ax.legend(loc="upper left", fontsize=9)
    title = run.scenario.get("name") or run.metrics.get("scenario") or Path(path).name
    fig.text(0.01, 0.975, f"{title}: {name} run", fontsize=13, weight="bold", va="top")
    clock = fig.text(0.74, 0.9, "", fontsize=12, va="top", family="monospace")
    fig.text(0.74, 0.86, f"playback {speed:g}x real time" if speed != 1 else "real time", fontsize=10, va="top", color="0.35")

    # the error beside the arms: torch-to-seam on a seam, else the torch's position error
    t = run.t
    if run.is_seam and run.column(name, "seam_error_mm") is not None:
        err, label = run.column(name, "seam_error_mm"), "torch-to-seam error (mm)"
    else:
        ref, act = run.vector(name, "ref"), run.vector(name, "actual")
        err, label = 1e3 * np.linalg.norm(act - ref, axis=1), "torch position error (mm)"
    ax2.plot(t, err, color=run_colour(name, 0), lw=0.8)
    ax2.set_xlabel("time (s)")
    ax2.set_title(label, fontsize=10)
    if np.nanmax(err) > 50 * max(float(np.nanmedian(err)), 1e-12):  # a transient would flatten the rest
        ax2.set_yscale("log")
    ax2.grid(alpha=0.3)
    cursor = ax2.axvline(t[0], color="k", lw=1)

    out = Path(path) / VIDEO_FILE
    tmp = out.with_name(f".{VIDEO_FILE}.tmp.mp4")
    writer = imageio_ffmpeg.write_frames(
        str(tmp), (WIDTH, HEIGHT), fps=VIDEO_FPS, codec="libx264", pix_fmt_in="rgb24", pix_fmt_out="yuv420p",
        quality=7, macro_block_size=16, ffmpeg_log_level="error",
    )
    try:
        writer.send(None)
        for n, k in enumerate(idx):
            lm.set_data_3d(*pts(R["master"][n]))
            ls.set_data_3d(*pts(R["slave"][n]))
            lt.set_data_3d(*pts(R["torch"][n]))
            ll.set_data_3d(*pts(R["laser"][n]))
            clock.set_text(f"t = {t[k]:6.3f} s")
            cursor.set_xdata([t[k], t[k]])
            canvas.draw()
            rgb = np.asarray(canvas.buffer_rgba())[:, :, :3]
            writer.send(np.ascontiguousarray(rgb))
        writer.close()
        tmp.replace(out)
    except BaseException:
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    return out


__all__ = ["VIDEO_FILE", "write_video"]
