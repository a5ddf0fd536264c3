"""What every command shares: the one-line error and warning, exit codes, naming the scenario."""

from __future__ import annotations

import shlex
import sys

from dualarm.errors import ConfigError, DualArmError

EXIT_CODES = (
    "exit codes: 0 done; 2 bad input or an --out that may not be written (nothing is written); "
    "3 the run failed (e.g. the slave could not reach its command: the results up to the failure are written, "
    'metrics.json has "status": "failed" and the error); 4 --strict and a warning was raised; '
    "5 (drive) a robot's connection was lost: protective stop, the results up to it are written"
)



#: exit code when warnings were raised under --strict
EXIT_WARNINGS = 4


def err(msg: str, code: int) -> int:
    """Print ``dualarm: error: msg`` (one line) on stderr; return ``code``."""
    msg = " ".join(str(msg).splitlines())
    print(f"dualarm: error: {msg}", file=sys.stderr)
    return code


def warn(msg: str) -> None:
    """Print ``dualarm: warning: msg`` (one line) on stderr."""
    print(f"dualarm: warning: {msg}", file=sys.stderr)


def named(exc: DualArmError, source: str) -> DualArmError:
    """The same error, its message prefixed with the scenario it came from (unless it names it already)."""
    if source in str(exc) or not isinstance(exc, ConfigError):
        return exc
    return ConfigError(f"{source}: {exc}", getattr(exc, "field", None), prefix=False)


def placement_line(metrics: dict) -> str | None:
    pl = metrics.get("placement")
    if not isinstance(pl, dict) or pl.get("mode") != "auto":
        return None
    t = pl.get("master_base_to_slave_base", {})
    xyz = ", ".join(f"{1e3 * v:.0f}" for v in t.get("xyz_m", []))
    rpy = ", ".join(f"{v:.1f}" for v in t.get("rpy_deg", []))
    return f"slave base placed automatically: master base <- slave base at [{xyz}] mm, rpy [{rpy}] deg"


def command_line(argv: list[str] | None) -> str:
    return shlex.join(["dualarm", *(sys.argv[1:] if argv is None else argv)])


