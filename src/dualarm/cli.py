"""Command line: ``dualarm run | presets | validate | calibrate``.

A thin shell: it parses arguments, calls the library, prints a table and
writes files.  Errors in the input end with one line on stderr and exit code
2; nothing is half-written (outputs go to a temporary directory that is moved
into place at the end, under the rule of :mod:`dualarm.outdir`).  A run that
fails part-way exits 3 with its results up to the failure written; warnings
exit 4 under ``--strict``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from dualarm import __version__
from dualarm.errors import ConfigError, DualArmError
from dualarm.outdir import MARKER, ResultDir


RUN_FILES = (
    "metrics.json       per controller: errors (paper units and mm), step times, limits, sensor statistics; "
    "the paper's claims; status (ok or failed), error, warnings",
    "scenario.json      the validated scenario that was run",
    "timeseries.csv     one row per sample: reference, actual, prediction, command, master end, joints "
    "(unless outputs.timeseries = false)",
    "fig4_arms.png      both arms at four instants, and the end paths",
    "fig5_prediction.png  actual and predicted trajectory with prediction horizons",
    "fig6_dmc_vs_pid.png  the controllers over the first second",
    "fig7_error.png     tracking error with the paper's band",
    "fig8_limits.png    command and joint speeds against their limits, orientation error",
    "fig9_seam_error.png  (seams) torch-to-seam position and orientation error",
    f"{MARKER}     marks the directory as dualarm's (version, command), so a later run may replace it",
)

EXIT_CODES = (
    "exit codes: 0 done; 2 bad input or an --out that may not be written (nothing is written); "
    "3 the run failed (e.g. the slave could not reach its command: the results up to the failure are written, "
    'metrics.json has "status": "failed" and the error); 4 --strict and a warning was raised'
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dualarm",
        description=(
            "Dual-manipulator master-slave coordination with dynamic matrix control: "
            "simulate a master arm on its path and a slave arm that tracks it through a laser sensor."
        ),
        epilog=EXIT_CODES,
    )
    p.add_argument("--version", action="version", version=f"dualarm {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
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
        choices=("auto", "compiled", "python"),
        default="auto",
        help="closed-loop implementation: compiled (numba, DMC and PID), python (the reference), auto (compiled where possible)",
    )
    r.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    r.add_argument("--strict", action="store_true", help="treat warnings as errors: exit 4 after writing the results")
    r.add_argument("--quiet", action="store_true", help="print only the output directory (and warnings)")
    sub.add_parser("presets", help="list the shipped scenario presets", description="List the scenario presets shipped with dualarm.")
    v = sub.add_parser(
        "validate",
        help="check a scenario file or preset without writing anything",
        description=(
            "Load and validate a scenario (schema, units, horizons), check that both arms can reach the whole "
            "path, then run every controller once without writing anything (a dry run), so that valid means "
            "runs. " + EXIT_CODES
        ),
    )
    v.add_argument("scenario", help="preset name or path to a scenario .toml file")
    v.add_argument(
        "--no-dry-run", action="store_true", help="check the schema and the reach only, without running the controllers"
    )
    v.add_argument("--strict", action="store_true", help="treat warnings of the dry run as errors (exit 4)")
    from dualarm import cli_calibrate

    cli_calibrate.add_parser(sub)
    return p


def _err(msg: str, code: int) -> int:
    print(f"dualarm: error: {msg}", file=sys.stderr)
    return code


def _write_outputs(result, out: ResultDir, figures: bool) -> list[str]:
    """Write the result's files under the output rule; returns warnings about files that could not be made."""
    from dualarm.report.timeseries import write_timeseries

    problems: list[str] = []
    with out.writing() as tmp:
        (tmp / "metrics.json").write_text(json.dumps(result.metrics, indent=2) + "\n", encoding="utf-8")
        (tmp / "scenario.json").write_text(result.scenario.model_dump_json(indent=2) + "\n", encoding="utf-8")
        if result.scenario.outputs.timeseries:
            write_timeseries(result, tmp / "timeseries.csv")
        if figures and result.scenario.outputs.figures:
            from dualarm.report.figures import write_figures

            if result.failed:
                try:  # a run that stopped early: its figures are a help, not a must
                    write_figures(result, tmp)
                except Exception as exc:  # noqa: BLE001 - reported, and the data files are written
                    problems.append(f"figures not written for the failed run ({type(exc).__name__}: {exc})")
            else:
                write_figures(result, tmp)
    return problems


def _named(exc: DualArmError, source: str) -> DualArmError:
    """The same error, its message prefixed with the scenario it came from (unless it names it already)."""
    if source in str(exc) or not isinstance(exc, ConfigError):
        return exc
    return ConfigError(f"{source}: {exc}", getattr(exc, "field", None), prefix=False)


def _warn(msg: str) -> None:
    print(f"dualarm: warning: {msg}", file=sys.stderr)


def _placement_line(metrics: dict) -> str | None:
    pl = metrics.get("placement")
    if not isinstance(pl, dict) or pl.get("mode") != "auto":
        return None
    t = pl.get("master_base_to_slave_base", {})
    xyz = ", ".join(f"{1e3 * v:.0f}" for v in t.get("xyz_m", []))
    rpy = ", ".join(f"{v:.1f}" for v in t.get("rpy_deg", []))
    return f"slave base placed automatically: master base <- slave base at [{xyz}] mm, rpy [{rpy}] deg"


def _command_line(argv: list[str] | None) -> str:
    import shlex

    return shlex.join(["dualarm", *(sys.argv[1:] if argv is None else argv)])


def _cmd_run(args) -> int:
    from rich.console import Console

    from dualarm import load_scenario, simulate
    from dualarm.errors import UnreachableTarget
    from dualarm.report.summary import summary_table

    out = ResultDir(args.out, command=args.command_line)
    out.check()  # before any work
    sc = load_scenario(args.scenario)
    failure = None
    try:
        result = simulate(sc, controllers=args.controller, engine=args.engine)
    except ConfigError as exc:
        raise _named(exc, args.scenario) from None
    except UnreachableTarget as exc:
        result = getattr(exc, "result", None)
        if result is None:
            raise
        failure = exc
    problems = _write_outputs(result, out, figures=not args.no_figures)
    if not args.quiet:
        Console(width=max(100, shutil.get_terminal_size().columns)).print(summary_table(result.metrics))
        line = _placement_line(result.metrics)
        if line:
            print(line)
    warnings = list(result.metrics.get("warnings", [])) + problems
    for w in warnings:
        _warn(w)
    print(f"results written to {args.out}")
    if failure is not None:
        return _err(f"{args.scenario}: {failure} (results up to the failure written to {args.out})", failure.exit_code)
    if args.strict and warnings:
        return _err(f"{len(warnings)} warning(s) and --strict", 4)
    return 0


def _cmd_presets(args) -> int:
    from dualarm.task.scenario import load_scenario, preset_names

    names = preset_names()
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name:<{width}}  {load_scenario(name).description}")
    return 0


def _cmd_validate(args) -> int:
    from dualarm import load_scenario, simulate
    from dualarm.sim.cell import build_cell

    sc = load_scenario(args.scenario)
    try:
        cell = build_cell(sc)
        if args.no_dry_run:
            print(f"{args.scenario}: valid ({cell.samples} samples, both arms reach the whole path; no dry run)")
            return 0
        result = simulate(sc)
    except ConfigError as exc:
        raise _named(exc, args.scenario) from None
    except DualArmError as exc:
        return _err(f"{args.scenario}: the dry run failed: {exc}", exc.exit_code)
    warnings = list(result.metrics.get("warnings", []))
    for w in warnings:
        _warn(w)
    names = ", ".join(result.runs)
    print(f"{args.scenario}: valid ({cell.samples} samples, both arms reach the whole path, dry run of {names} completed)")
    line = _placement_line(result.metrics)
    if line:
        print(line)
    if args.strict and warnings:
        return _err(f"{len(warnings)} warning(s) and --strict", 4)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    args.command_line = _command_line(argv)
    if args.command is None:
        _parser().print_help()
        return 2
    if args.command == "calibrate":
        from dualarm import cli_calibrate

        return cli_calibrate.run(args)
    try:
        return {"run": _cmd_run, "presets": _cmd_presets, "validate": _cmd_validate}[args.command](args)
    except DualArmError as exc:
        return _err(str(exc), exc.exit_code)
    except KeyboardInterrupt:
        return _err("interrupted", 130)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
