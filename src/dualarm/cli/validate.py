"""``dualarm validate``: schema, reach and a dry run of every controller, without writing anything."""

from __future__ import annotations

from dualarm.cli._common import (
    EXIT_CODES,
    EXIT_WARNINGS,
    err,
    named,
    placement_line,
    warn,
)
from dualarm.errors import ConfigError, DualArmError


def add_parser(sub) -> None:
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


def run(args) -> int:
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
        raise named(exc, args.scenario) from None
    except DualArmError as exc:
        return err(f"{args.scenario}: the dry run failed: {exc}", exc.exit_code)
    warnings = list(result.metrics.get("warnings", []))
    for w in warnings:
        warn(w)
    names = ", ".join(result.runs)
    print(f"{args.scenario}: valid ({cell.samples} samples, both arms reach the whole path, dry run of {names} completed)")
    line = placement_line(result.metrics)
    if line:
        print(line)
    if args.strict and warnings:
        return err(f"{len(warnings)} warning(s) and --strict", EXIT_WARNINGS)
    return 0


