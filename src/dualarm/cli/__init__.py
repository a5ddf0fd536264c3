"""Command line: ``dualarm run | presets | validate | calibrate | sweep | report | emulate-robot | drive``, one module per command.

A thin shell: it parses arguments, calls the library, prints a table and
writes files.  Errors in the input end with one line on stderr and exit code
2; nothing is half-written (outputs go to a temporary directory that is moved
into place at the end, under the rule of :mod:`dualarm.outdir`).  A run that
fails part-way exits 3 with its results up to the failure written; warnings
exit 4 under ``--strict``.
"""

from __future__ import annotations

import argparse

from dualarm import __version__
from dualarm.cli import calibrate, drive, emulate, presets, report, run, sweep, validate
from dualarm.cli._common import EXIT_CODES, command_line, err
from dualarm.errors import DualArmError

COMMANDS = {"run": run, "presets": presets, "validate": validate, "calibrate": calibrate, "sweep": sweep, "report": report, "emulate-robot": emulate, "drive": drive}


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
    for module in COMMANDS.values():
        module.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    args.command_line = command_line(argv)
    if args.command is None:
        _parser().print_help()
        return 2
    try:
        return COMMANDS[args.command].run(args)
    except DualArmError as exc:
        return err(str(exc), exc.exit_code)
    except KeyboardInterrupt:
        return err("interrupted", 130)


__all__ = ["main"]
