"""Simulation results: plain dataclasses of arrays (SI units), no plotting here."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class ControllerRun:
    """One closed-loop run with one slave controller.

    Arrays have one row per sample k = 0..K (K + 1 rows; row 0 is the initial
    state).  Positions are in the task frame, in metres; joint angles in rad.
    """

    controller: str
    t_s: np.ndarray                 # (K+1,) time (s)
    reference: np.ndarray           # (K+1, 3) desired slave-tool position from the master's actual end
    planned_reference: np.ndarray   # (K+1, 3) desired slave-tool position from the master's plan
    actual: np.ndarray              # (K+1, 3) slave-tool position
    predicted: np.ndarray           # (K+1, 3) y(k|k-1) predicted one sample earlier (NaN if none)
    command: np.ndarray             # (K+1, 3) Cartesian command u(k) (row K repeats K-1)
    master_actual: np.ndarray       # (K+1, 3) master end position (task frame)
    master_planned: np.ndarray      # (K+1, 3) master end planned position (task frame)
    deviation_estimate: np.ndarray  # (K+1, 3) estimated master deviation from plan (task frame)
    q_master: np.ndarray            # (K+1, 6) rad
    q_slave: np.ndarray             # (K+1, 6) rad
    step_time_s: np.ndarray         # (K,) wall time of each controller step (s)
    prediction_snapshots: dict[int, np.ndarray] = field(default_factory=dict)  # k -> (P, 3) y(k+1..k+P|k)
    sensor_stats: dict = field(default_factory=dict)
    outputs: str = "position"                    # controlled output: "position" or "pose"
    orientation_error_rad: np.ndarray | None = None  # (K+1,) angle between torch and its desired orientation
    command_full: np.ndarray | None = None       # (K+1, ny) the whole command (position; rotation vector)
    q_slave_command: np.ndarray | None = None    # (K+1, 6) joint commands of the slave (IK solutions, rad)
    controller_stats: dict = field(default_factory=dict)  # e.g. QP solves and fallbacks
    R_actual: np.ndarray | None = None           # (K+1, 3, 3) torch orientation (world frame)
    R_desired: np.ndarray | None = None          # (K+1, 3, 3) desired torch orientation (world frame)
    #: (K+1,) angle (rad) between the torch's desired orientation from the master's actual end and from its plan (the
    #: orientation error of a slave blind to the laser); None without the master's angular disturbance
    no_tracking_orientation_rad: np.ndarray | None = None
    #: None, or why the run stopped early (the arrays then end at the failed sample):
    #: {"controller", "error", "sample", "time_s", "command_jump_mm", "cause"}
    failure: dict | None = None
    #: the safety supervisor (None when the scenario is not supervised), per sample (int8):
    #: state 0 tracking, 1 hold, 2 protective_stop (coordination.supervisor.STATE_NAMES);
    #: reason of the transition at that sample, 0 where none (supervisor.REASONS);
    #: frame_flag: 0 no frame delivered, 1 used, 2 rejected by the gate, 3 frozen, 4 used as a real step (reacquired)
    supervisor_state: np.ndarray | None = None
    supervisor_reason: np.ndarray | None = None
    frame_flag: np.ndarray | None = None
    #: events.json's list: {"t_s", "kind", "detail"} (fault_start, fault_end, supervisor, rejected_frames)
    events: list = field(default_factory=list)
    #: what failed the first command check of a final protective stop: (joint index or -1, value), or None
    #: (value: the IK's residual, the manipulability, a joint position (rad) or the time at full speed (s))
    supervisor_why: tuple | None = None
    #: the physics plant only (None on the kinematic plant): joint torques the drives applied
    #: at the end of each period, (K+1, 6) N m (N for a prismatic joint), row 0 the torques
    #: holding the arm at its start; the torque limits {"slave": (6,), "master": (6,)}
    torque_slave: np.ndarray | None = None
    torque_master: np.ndarray | None = None
    torque_limits: dict | None = None

    @property
    def error(self) -> np.ndarray:
        """Tracking error reference - actual, (K+1, 3) m."""
        return self.reference - self.actual


@dataclass
class SimResult:
    """What :func:`dualarm.simulate` returns: every controller's run and the metrics."""

    scenario: object                # the validated Scenario
    runs: dict[str, ControllerRun]
    metrics: dict
    step_response: np.ndarray       # (N, ny, ny) identified model of the first run's outputs
    unit_m: float                   # one paper unit in metres
    period_s: float
    cell: object = None             # the built Cell (arms, frames), for drawing
    step_responses: dict = field(default_factory=dict)  # outputs ("position"/"pose") -> model
    transient_s: float | None = None  # metrics "after the transient" start here (s)

    def __getitem__(self, name: str) -> ControllerRun:
        try:
            return self.runs[name]
        except KeyError:
            raise KeyError(f"no run of controller {name!r}; this result has {', '.join(map(repr, self.runs))}") from None

    @property
    def failed(self) -> bool:
        """True if any controller's run stopped early (see :attr:`ControllerRun.failure`)."""
        return any(r.failure is not None for r in self.runs.values())

    @property
    def warnings(self) -> list[str]:
        """One line per silent failure found in the run (also in ``metrics["warnings"]``)."""
        return list(self.metrics.get("warnings", []))
