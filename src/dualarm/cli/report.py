"""``dualarm report``: the interactive HTML report (and, on request, a video) of a run or sweep directory."""

from __future__ import annotations

from pathlib import Path


def add_parser(sub) -> None:
    r = sub.add_parser(
        "report",
        help="write DIR/report.html (an interactive report that opens offline in any browser) for a result directory",
        description=(
            "Write DIR/report.html for a directory written by `dualarm run` (or `dualarm sweep`): one "
            "self-contained file (plotly inlined, no server, works offline) with the scenario, the summary and "
            "the paper's claims, a 3D animation of both arms with linked time plots, and the warnings and events. "
            "The arms are rebuilt from scenario.json and moved by the recorded joint angles: nothing is simulated "
            "again. --video also writes DIR/arms.mp4 (1280x720, H.264). Exit codes: 0 done; 2 DIR is not a "
            "dualarm result directory or its files cannot be read. A sweep directory's report holds the "
            "sweep's figures as interactive plots, the table of cells and every failed run's message."
        ),
    )
    r.add_argument("dir", type=Path, metavar="DIR", help="a result directory written by dualarm run (or sweep)")
    r.add_argument("--video", action="store_true", help="also write DIR/arms.mp4 (a run directory; 1280x720, H.264)")
    r.add_argument("--controller", metavar="NAME", help="the run shown in the video (default: the first)")


def run(args) -> int:
    from dualarm.report.html import is_sweep_dir, write_report

    path = write_report(args.dir)
    print(f"report written to {path}")
    if args.video:
        from dualarm.cli._common import err

        if is_sweep_dir(args.dir):
            return err(f"--video: {args.dir} is a sweep directory; a video shows one run", 2)
        from dualarm.report.video import write_video

        print(f"video written to {write_video(args.dir, controller=args.controller)}")
    return 0
