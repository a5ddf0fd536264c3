"""The closed loop's controllers: the built-in ones from the scenario, yours checked and named, and the runner each takes.

:func:`make_controller` builds DMC, QDMC (with the scenario's ``[limits]``,
:func:`qdmc_limits`) and PID (tuned once per model, :func:`_tuned`);
:func:`joint_move_matrix` is QDMC's joint-speed move matrix at a posture;
:func:`_entries` names the entries of a run (built-in names and your
objects); :func:`fusable` and :func:`_engine` pick the runner
(:mod:`dualarm.sim.loop`) a controller can take.  All importable from
:mod:`dualarm.sim.closed_loop` as before.
"""

from __future__ import annotations

import copy
import math
import threading
from collections import OrderedDict
from functools import lru_cache

import numpy as np

from dualarm.control import DMC, PID, QDMC, tune_pid
from dualarm.errors import ConfigError
from dualarm.sim._qdmc_fused import joint_move_matrix_into
from dualarm.sim.cell import Cell
from dualarm.task.scenario import parse_controller


def controller_outputs(name: str, scenario) -> str:
    """'position' or 'pose' for a controller name such as ``qdmc:pose``."""
    try:
        _, outputs = parse_controller(name)
    except ValueError as exc:
        raise ConfigError(str(exc), "controller") from None
    return outputs or scenario.dmc.outputs


def make_controller(name: str, cell: Cell, a: np.ndarray):
    """Build the named controller from the scenario and the identified (N, ny, ny) model."""
    sc = cell.scenario
    kind, _ = parse_controller(name)
    ny = a.shape[1]
    d = sc.dmc
    if kind == "dmc":
        if d.max_speed_m_s is None:
            return _built(DMC, a, d, {})
        du = np.full(ny, 1e30)  # the rotation unlimited (pose outputs)
        du[:3] = d.max_speed_m_s * cell.period_s
        return _built(DMC, a, d, {"du_max": du})
    if kind == "qdmc":
        return _built(QDMC, a, d, qdmc_limits(cell, ny))
    p = sc.pid
    if p.tune:
        a00 = np.ascontiguousarray(a[:, 0, 0], dtype=float)
        kp, ki, kd, tf = _tuned(a00.tobytes(), cell.period_s)
    else:
        kp, ki, kd, tf = p.kp, p.ki, p.kd, None
    du = np.full(ny, p.max_speed_m_s * cell.period_s)
    if ny == 6:
        # the rotational loops: the same gains (the servo response is the same), rate limit 1 rad/s
        du[3:] = cell.period_s
    return PID(kp, ki, kd, cell.period_s, n_axes=ny, derivative_filter_s=tf, du_max=du)


#: built DMC / QDMC controllers by everything they are made of, copied for each run (least recently used dropped beyond 8)
_BUILT: OrderedDict = OrderedDict()
_BUILT_SIZE = 8
_BUILT_LOCK = threading.Lock()  # simulate() builds its controllers in threads (sim/runs.py)


def _built(cls, a: np.ndarray, d, kw: dict):
    """A fresh ``cls(a, d.P, d.M, Q, R, h, alpha, **kw)``: a copy of the one built for the same model, weights and limits.

    Building costs the gain (and for QDMC the QP's factors: 0.3-0.6 s for
    the 6D pose with joint-speed rows), a copy a few milliseconds; runs of a
    study and repeated simulations of one cell share them.  A copy is what
    the constructor would give (the controllers copy and unpickle to the same
    state; run_loop resets it).
    """
    key = (cls.__name__, a.shape, a.tobytes(), d.P, d.M, repr(d.Q), repr(d.R), repr(d.h), repr(d.alpha),
           tuple((k, np.asarray(v).tobytes() if isinstance(v, np.ndarray) else v) for k, v in sorted(kw.items())))
    with _BUILT_LOCK:
        tpl = _BUILT.get(key)
        if tpl is not None:
            _BUILT.move_to_end(key)
    if tpl is None:  # built outside the lock: two threads building two controllers build them at the same time
        tpl = cls(a, d.P, d.M, Q=d.Q, R=d.R, h=d.h, alpha=d.alpha, **kw)
        with _BUILT_LOCK:
            _BUILT[key] = tpl
            while len(_BUILT) > _BUILT_SIZE:
                _BUILT.popitem(last=False)
    return copy.deepcopy(tpl)  # the template is only ever read (copied), never run


@lru_cache(maxsize=32)
def _tuned(step_response_bytes: bytes, period_s: float) -> tuple[float, float, float, float]:
    """PID gains tuned for one axis's step response (see tune_pid), remembered per model.

    Tuning costs about a second (hundreds of closed-loop evaluations); runs of
    the same cell (a study varying the sensor, the DMC weights, ...) reuse it.
    """
    g = tune_pid(np.frombuffer(step_response_bytes, dtype=float).copy(), period_s)
    return g.kp, g.ki, g.kd, g.derivative_filter_s


def qdmc_limits(cell: Cell, ny: int) -> dict:
    """The QDMC keyword arguments from the scenario's ``[limits]`` (task-frame units: m, rad) and ``dmc.qdmc_move_blocks``."""
    lim = cell.scenario.limits
    T = cell.period_s
    kw: dict = {"slack_weight": lim.slack_weight}
    if cell.scenario.dmc.qdmc_move_blocks is not None:
        kw["move_blocks"] = tuple(cell.scenario.dmc.qdmc_move_blocks)
    if lim.slave_speed_m_s is not None or lim.slave_angular_speed_deg_s is not None:
        du = np.full(ny, 1e30)  # no limit on an axis without one
        if lim.slave_speed_m_s is not None:
            du[:3] = lim.slave_speed_m_s * T
        if ny == 6 and lim.slave_angular_speed_deg_s is not None:
            du[3:] = math.radians(lim.slave_angular_speed_deg_s) * T
        kw["du_max"] = du
    for key, arg in (("workspace_min_mm", "u_min"), ("workspace_max_mm", "u_max"), ("output_min_mm", "y_min"), ("output_max_mm", "y_max")):
        v = getattr(lim, key)
        if v is not None:
            full = np.full(ny, -1e30 if arg.endswith("min") else 1e30)
            full[:3] = np.asarray(v) * 1e-3
            kw[arg] = full
    if lim.joint_velocity:
        kw["move_matrix"] = np.zeros((6, ny))
        kw["move_matrix_limit"] = np.full(6, cell.scenario.servo.max_velocity_rad_s * lim.joint_velocity_margin * T)
    return kw


def joint_move_matrix(cell: Cell, q, ny: int) -> np.ndarray:
    """G with dq = G du: the slave's inverse Jacobian at q for task-frame moves (position, or position + rotation).

    The fused loop's own arithmetic (:func:`dualarm.sim._qdmc_fused.joint_move_matrix_into`).
    """
    from dualarm.robot._kin_kernels import kin_table

    consts, jtype, _ = kin_table(cell.slave, exact=True)
    out = np.zeros((6, ny))
    if not joint_move_matrix_into(consts, jtype, np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(cell.T_w_task, dtype=float),
                                  np.zeros((6, 6)), out):
        raise np.linalg.LinAlgError("the slave's Jacobian is singular")
    return out


#: closed-loop engines: "auto" fuses when the controller allows it; "compiled" and
#: "python" are the former names of "fused" and "stepwise", still accepted
ENGINES = ("auto", "fused", "stepwise", "compiled", "python")
_ALIASES = {"compiled": "fused", "python": "stepwise"}


def _check_engine(engine: str) -> str:
    if engine not in ENGINES:
        raise ConfigError(f"must be one of {', '.join(ENGINES)}, got {engine!r}", "engine")
    return _ALIASES.get(engine, engine)


def fusable(controller) -> bool:
    """True if the fused runner can run this controller inside its compiled loop: DMC on its compiled workspace, PID, QDMC on its compiled solver."""
    if type(controller) is DMC:
        return controller._ws is not None
    if type(controller) is QDMC:
        return controller._pack is not None and (controller._G is None or controller._G.shape[0] == 6)
    return type(controller) is PID


def fusable_name(name: str) -> bool:
    """True if the built-in controller ``name`` (dmc, qdmc, pid, with or without ``:outputs``) is built fusable (:func:`fusable`)."""
    from dualarm.control import _qp
    from dualarm.control._kernels import HAVE_NUMBA

    kind, _ = parse_controller(name)
    return kind == "pid" or (kind == "qdmc" and _qp.HAVE_NUMBA) or (kind == "dmc" and HAVE_NUMBA)


def _engine(engine: str, controller) -> str:
    use = _check_engine(engine)
    if use == "stepwise":
        return use
    if fusable(controller):
        return "fused"
    if use == "fused":
        raise ConfigError(
            f"the fused loop runs DMC on its compiled backend, QDMC on its compiled solver and PID, not {type(controller).__name__}"
            + (" with backend='numpy'" if type(controller) is DMC else " with solver='daqp'" if type(controller) is QDMC else "")
            + "; use engine 'auto' or 'stepwise'",
            "engine",
        )
    return "stepwise"


def _entries(items: list, scenario) -> list[tuple[str, object, str]]:
    """(name, controller object or None for a built-in, outputs) per entry; names unique."""
    out: list[tuple[str, object, str]] = []
    names = [it for it in items if isinstance(it, str)]
    if len(set(names)) != len(names):
        raise ConfigError("controllers must not repeat", "controller")
    taken = set(names)
    for it in items:
        if isinstance(it, str):
            out.append((it, None, controller_outputs(it, scenario)))
            continue
        if not (callable(getattr(it, "reset", None)) and callable(getattr(it, "step", None))):
            raise ConfigError(
                f"{type(it).__name__} is neither a controller name nor an object with reset(y0, u0) and step(y_measured, reference)",
                "controller",
            )
        base = getattr(it, "name", None) or "custom"
        if not isinstance(base, str):
            raise ConfigError(f"a controller's name must be a string, got {base!r}", "controller")
        outputs = getattr(it, "outputs", None) or "position"
        if outputs not in ("position", "pose"):
            raise ConfigError(f"{base}: outputs must be 'position' or 'pose', got {outputs!r}", "controller")
        name, i = base, 2
        while name in taken:
            name, i = f"{base}-{i}", i + 1
        taken.add(name)
        out.append((name, it, outputs))
    return out


__all__ = [
    "ENGINES", "controller_outputs", "fusable", "fusable_name", "joint_move_matrix", "make_controller", "qdmc_limits",
]
