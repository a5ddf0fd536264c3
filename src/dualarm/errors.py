"""One exception hierarchy for the whole package.

Every error the library raises on purpose derives from :class:`DualArmError`,
so a caller (and the command line) can catch one type.  Each carries a
one-line message that names the offending field, sample or file.
"""

from __future__ import annotations


class DualArmError(Exception):
    """Base of every error raised on purpose by dualarm."""

    #: process exit code the command line uses for this kind of error
    exit_code: int = 1


class ConfigError(DualArmError, ValueError):
    """A scenario, preset or argument is invalid (bad field, unknown key, ...).

    ``field`` names the offending key (dotted path) when known; it is put in
    front of the message unless ``prefix=False`` (for messages that already
    name the file, row or key themselves).
    """

    exit_code = 2

    def __init__(self, message: str, field: str | None = None, *, prefix: bool = True):
        self.field = field
        super().__init__(f"{field}: {message}" if field and prefix else message)


class UnreachableTarget(DualArmError):
    """Inverse kinematics found no joint solution for a pose (within limits)."""

    exit_code = 3

    def __init__(self, message: str, sample: int | None = None, time_s: float | None = None):
        self.sample = sample
        self.time_s = time_s
        super().__init__(message)


class InfeasibleProblem(DualArmError):
    """An optimisation problem has no solution."""

    exit_code = 3


class SensorFault(DualArmError):
    """The laser sensor delivered no usable measurement when one was required."""

    exit_code = 3
