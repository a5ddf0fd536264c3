"""``dualarm run``: simulate a scenario, print a summary, write the results under the output rule."""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from dualarm.cli._common import (
    EXIT_CODES,
    EXIT_WARNINGS,
    err,
    named,
    placement_line,
    warn,
)
from dualarm.errors import ConfigError
from dualarm.outdir import MARKER, ResultDir

RUN_FILES = (
    "metrics.json       per controller: errors (paper units and mm), step times, limits, sensor statistics; "
    "the paper's claims; status (ok or failed), error, warnings",
    "scenario.json      the validated scenario that was run",
    "timeseries.csv     one row per sample: reference, actual, prediction, command, master end, joints "
    "(physics plant: and joint torques) (unless outputs.timeseries = false)",
    "fig4_arms.png      both arms at four instants, and the end paths",
    "fig5_prediction.png  actual and predicted trajectory with prediction horizons",
    "fig6_dmc_vs_pid.png  the controllers over the first second",
    "fig7_error.png     tracking error with the paper's band",
    "fig8_limits.png    command and joint speeds against their limits, orientation error",
    "fig9_seam_error.png  (seams) torch-to-seam position and orientation error",
    "fig10_faults.png   (faults, supervisor) torch-to-seam error with the fault windows and supervisor states",
    "fig11_torques.png  (physics plant) every joint's torque against its limit, slave and master",
    "fig13_forecast.png (Kalman estimator) the master's deviation, its estimate and the forecast with its band",
    "events.json        (faults, supervisor) [{t_s, kind, detail, controller}]: fault starts and ends, supervisor "
    "transitions with their reasons, rejected frames per second",
    f"{MARKER}     marks the directory as dualarm's (version, command), so a later run may replace it",
)



def add_parser(sub) -> None:
    r = sub.add_parser(
        "run",
        help="simulate a scenario and write metrics, time series and figures",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Simulate a scenario (a preset name or a TOML file) with each of its controllers, "
            "print a summary table and write the results to --out.\n\n"
            "--out may be absent (it is created), an empty directory, or a directory an earlier dualarm run "
            "wrote (it is replaced, only at the end); anything else is refused before any work. "
            "The results are written to a temporary directory beside it and moved into place at the end.\n\n"
            "Files written:\n  " + "\n  ".join(RUN_FILES) + "\n\n"
            "Warnings (one line each, also in metrics.json under warnings): the laser saw the target in "
            "less than 90 % of its samples; the controller's step time p99 exceeded the control period; the "
            "command moved faster than 10 x the path's speed; a QP fell back.\n\n" + EXIT_CODES
        ),
    )
    r.add_argument("scenario", help="preset name (see `dualarm presets`) or path to a scenario .toml file")
    r.add_argument(
        "--out",
        required=True,
        type=Path,
        help="output directory: absent, empty, or written by dualarm before (then replaced at the end)",
    )
    r.add_argument(
        "--controller",
        action="append",
        metavar="NAME",
        help=(
            "run this controller instead of the scenario's run.controllers (repeatable): "
            "dmc, qdmc or pid, optionally with :position or :pose (e.g. qdmc:pose)"
        ),
    )
    r.add_argument(
        "--engine",
        choices=("auto", "fused", "stepwise", "compiled", "python"),
        default="auto",
        help="closed-loop runner: fused (one compiled call; DMC and PID), stepwise (the same compiled stages from a "
        "Python loop; any controller), auto (fused where possible); compiled and python: former names of fused and stepwise",
    )
    r.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="closed loops run at the same time, in threads (the fused ones; the results are the same): "
        "default one a controller, at most the CPUs; 1 runs them one after another",
    )
    r.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    r.add_argument("--report", action="store_true", help="also write report.html, the interactive report (see `dualarm report`)")
    r.add_argument("--strict", action="store_true", help="treat warnings as errors: exit 4 after writing the results")
    r.add_argument("--quiet", action="store_true", help="print only the output directory (and warnings)")


def write_outputs(result, out: ResultDir, figures: bool, report: bool = False, extra=None) -> list[str]:
    """Write the result's files under the output rule; returns warnings about files that could not be made.

    ``extra(tmp, problems)``, if given, writes further files into the temporary directory (``dualarm drive``'s timing).
    """
    from dualarm.report.timeseries import write_timeseries

    problems: list[str] = []
    empty = all(len(r.t_s) == 0 for r in result.runs.values())  # stopped before its first sample (a robot lost on the approach)
    if empty:
        problems.append("no sample was recorded (the run stopped before its first sample): timeseries.csv, the figures and "
                        "report.html not written; metrics.json says why")
        figures = report = False
    with out.writing() as tmp:
        (tmp / "metrics.json").write_text(json.dumps(result.metrics, indent=2) + "\n", encoding="utf-8")
        (tmp / "scenario.json").write_text(result.scenario.model_dump_json(indent=2) + "\n", encoding="utf-8")
        if result.scenario.outputs.timeseries and not empty:
            write_timeseries(result, tmp / "timeseries.csv")
        events = [dict(e, controller=name) for name, r in result.runs.items() for e in getattr(r, "events", [])]
        if any(getattr(r, "supervisor_state", None) is not None for r in result.runs.values()):  # faults, the supervisor
            (tmp / "events.json").write_text(json.dumps(events, indent=1) + "\n", encoding="utf-8")
        if figures and result.scenario.outputs.figures:
            from dualarm.report.figures import write_figures

            if result.failed:
                try:  # a run that stopped early: its figures are a help, not a must
                    write_figures(result, tmp)
                except Exception as exc:  # noqa: BLE001 - reported, and the data files are written
                    problems.append(f"figures not written for the failed run ({type(exc).__name__}: {exc})")
            else:
                write_figures(result, tmp)
        if extra is not None:
            extra(tmp, problems)
        if report and result.scenario.outputs.timeseries:  # read back from the files just written, before the move
            from dualarm.report.html import REPORT_FILE, run_report_html, write_text_atomic

            write_text_atomic(tmp / REPORT_FILE, run_report_html(tmp, cell=getattr(result, "cell", None)))
        elif report:
            problems.append("report.html not written: it needs timeseries.csv (outputs.timeseries = false)")
    return problems


def run(args) -> int:
    from rich.console import Console

    from dualarm import load_scenario, simulate
    from dualarm.errors import UnreachableTarget
    from dualarm.report.summary import summary_table

    out = ResultDir(args.out, command=args.command_line)
    out.check()  # before any work
    sc = load_scenario(args.scenario)
    failure = None
    try:
        result = simulate(sc, controllers=args.controller, engine=args.engine, workers=args.workers)
    except ConfigError as exc:
        raise named(exc, args.scenario) from None
    except UnreachableTarget as exc:
        result = getattr(exc, "result", None)
        if result is None:
            raise
        failure = exc
    problems = write_outputs(result, out, figures=not args.no_figures, report=getattr(args, "report", False))
    if not args.quiet:
        Console(width=max(100, shutil.get_terminal_size().columns)).print(summary_table(result.metrics))
        line = placement_line(result.metrics)
        if line:
            print(line)
        from dualarm.report.summary import state_history_lines

        for line in state_history_lines(result.metrics):
            print(line)
    warnings = list(result.metrics.get("warnings", [])) + problems
    for w in warnings:
        warn(w)
    print(f"results written to {args.out}")
    if failure is not None:
        return err(f"{args.scenario}: {failure} (results up to the failure written to {args.out})", failure.exit_code)
    if args.strict and warnings:
        return err(f"{len(warnings)} warning(s) and --strict", EXIT_WARNINGS)
    return 0


