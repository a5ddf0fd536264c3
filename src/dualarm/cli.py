"""Command line: ``dualarm run | presets | validate | calibrate``.

A thin shell: it parses arguments, calls the library, prints a table and
writes files.  Errors in the input end with one line on stderr and exit code
2; nothing is half-written (outputs go to a temporary directory that is moved
into place at the end).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from dualarm import __version__
from dualarm.errors import ConfigError, DualArmError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dualarm",
        description=(
            "Dual-manipulator master-slave coordination with dynamic matrix control: "
            "simulate a master arm on its path and a slave arm that tracks it through a laser sensor."
        ),
    )
    p.add_argument("--version", action="version", version=f"dualarm {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    r = sub.add_parser(
        "run",
        help="simulate a scenario and write metrics, time series and figures",
        description=(
            "Simulate a scenario (a preset name or a TOML file) with each of its controllers, "
            "print a summary table and write metrics.json, timeseries.csv and the figures "
            "(fig4_arms.png, fig5_prediction.png, fig6_dmc_vs_pid.png, fig7_error.png, fig8_limits.png) to --out."
        ),
    )
    r.add_argument("scenario", help="preset name (see `dualarm presets`) or path to a scenario .toml file")
    r.add_argument("--out", required=True, type=Path, help="output directory (created; replaced if it exists)")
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
    r.add_argument("--quiet", action="store_true", help="print only the output directory")
    sub.add_parser("presets", help="list the shipped scenario presets", description="List the scenario presets shipped with dualarm.")
    v = sub.add_parser(
        "validate",
        help="check a scenario file or preset without running it",
        description="Load and validate a scenario (schema, units, horizons) and check that both arms can reach the whole path.",
    )
    v.add_argument("scenario", help="preset name or path to a scenario .toml file")
    from dualarm import cli_calibrate

    cli_calibrate.add_parser(sub)
    return p


def _err(msg: str, code: int) -> int:
    print(f"dualarm: error: {msg}", file=sys.stderr)
    return code


def _write_outputs(result, out: Path, figures: bool) -> None:
    from dualarm.report.timeseries import write_timeseries

    out = out.resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        (tmp / "metrics.json").write_text(json.dumps(result.metrics, indent=2) + "\n", encoding="utf-8")
        (tmp / "scenario.json").write_text(result.scenario.model_dump_json(indent=2) + "\n", encoding="utf-8")
        if result.scenario.outputs.timeseries:
            write_timeseries(result, tmp / "timeseries.csv")
        if figures and result.scenario.outputs.figures:
            from dualarm.report.figures import write_figures

            write_figures(result, tmp)
        old = None
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            os.replace(out, old / out.name)
        os.replace(tmp, out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _named(exc: DualArmError, source: str) -> DualArmError:
    """The same error, its message prefixed with the scenario it came from (unless it names it already)."""
    if source in str(exc) or not isinstance(exc, ConfigError):
        return exc
    return ConfigError(f"{source}: {exc}", getattr(exc, "field", None), prefix=False)


def _cmd_run(args) -> int:
    from rich.console import Console

    from dualarm import load_scenario, simulate
    from dualarm.report.summary import summary_table

    sc = load_scenario(args.scenario)
    try:
        result = simulate(sc, controllers=args.controller, engine=args.engine)
    except ConfigError as exc:
        raise _named(exc, args.scenario) from None
    _write_outputs(result, args.out, figures=not args.no_figures)
    if not args.quiet:
        Console(width=max(100, shutil.get_terminal_size().columns)).print(summary_table(result.metrics))
    print(f"results written to {args.out}")
    return 0


def _cmd_presets(args) -> int:
    from dualarm.task.scenario import load_scenario, preset_names

    for name in preset_names():
        print(f"{name:16s} {load_scenario(name).description}")
    return 0


def _cmd_validate(args) -> int:
    from dualarm import load_scenario
    from dualarm.sim.cell import build_cell

    sc = load_scenario(args.scenario)
    try:
        cell = build_cell(sc)
    except ConfigError as exc:
        raise _named(exc, args.scenario) from None
    print(f"{args.scenario}: valid ({cell.samples} samples, both arms reach the whole path)")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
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
