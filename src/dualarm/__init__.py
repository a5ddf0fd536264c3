"""dualarm: dual-manipulator master-slave coordination with model predictive control.

Library entry points::

    from dualarm import load_scenario, simulate
    result = simulate(load_scenario("paper"))
    result.metrics          # the dict written to metrics.json

Units are SI everywhere inside the library (m, rad, s).
"""

from __future__ import annotations

from dualarm.errors import ConfigError, DualArmError, InfeasibleProblem, MeasurementError, SensorFault, UnreachableTarget

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "DualArmError",
    "InfeasibleProblem",
    "MeasurementError",
    "SensorFault",
    "UnreachableTarget",
    "load_scenario",
    "simulate",
    "sweep",
    "__version__",
]


def __getattr__(name: str):
    # Lazy so that `import dualarm` (and `dualarm --help`) stays fast and the
    # kinematics library is only loaded when a scenario is simulated.
    if name == "load_scenario":
        from dualarm.task.scenario import load_scenario

        return load_scenario
    if name == "simulate":
        from dualarm.sim.closed_loop import simulate

        return simulate
    if name == "sweep":
        from dualarm.study import sweep

        return sweep
    raise AttributeError(f"module 'dualarm' has no attribute {name!r}")


def __dir__() -> list[str]:
    # the lazy entry points are part of the package's surface: show them
    return sorted(set(globals()) | set(__all__))
