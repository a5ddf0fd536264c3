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


class RobotConnectionLost(UnreachableTarget):
    """A robot's connection or data stream was lost while driving it (``dualarm drive``): a protective stop.

    Like :class:`UnreachableTarget` it ends a run part-way, with the results
    up to the stop (``result``, when attached); its own exit code tells the two apart.
    """

    exit_code = 5


class InfeasibleProblem(DualArmError):
    """An optimisation problem has no solution."""

    exit_code = 3


class MeasurementError(DualArmError, ValueError):
    """A controller was given a measurement or reference that is not finite (NaN or inf).

    ``argument`` names the argument (``"y_measured"`` or ``"reference"``);
    the message names the element, e.g. ``y_measured[2] is nan``.  The
    controller refused the sample before touching its state: the next good
    sample continues as if the bad one had never been offered.
    """

    exit_code = 3

    def __init__(self, message: str, argument: str | None = None):
        self.argument = argument
        super().__init__(message)

    @classmethod
    def check(cls, argument: str, values) -> None:
        """Raise for the first element of ``values`` (an array or scalar) that is not finite.

        The index is the element's in the shape given, e.g. ``reference[13, 1] is inf``.
        """
        import numpy as np  # here, not at the top: `import dualarm` stays light

        a = np.asarray(values, dtype=float)
        if np.isfinite(a).all():
            return
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
        where = f"[{', '.join(map(str, idx))}]" if idx else ""
        raise cls(f"{argument}{where} is {float(a[idx])!r}", argument)


class SensorFault(DualArmError):
    """The laser sensor delivered no usable measurement when one was required."""

    exit_code = 3
