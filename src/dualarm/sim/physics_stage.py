"""The closed loop's physics stage: both arms of a cell as :class:`~dualarm.plant.physics.PhysicsArm` (``[plant] kind = "mujoco"``).

The slave at rest at its start, and the master's whole run: its set-points
and feedforward along its plan, and its joint states and torques period by
period.  The master's drive follows its plan whatever the slave does, so its
run is computed once per cell, by the same kernel the loop runs
(:func:`dualarm.plant._mj_kernel.arm_period`), and each closed loop replays
it (bit for bit what stepping it in the loop gives, tested).
:func:`dualarm.sim.loop.prepare` hands the slave's MuJoCo data to the loop,
whose :func:`~dualarm.sim.loop.actuate` runs one control period of the
slave in compiled code, so the fused and the stepwise runner both take the
physics plant.  A robot emulator takes a
:class:`~dualarm.plant.physics.PhysicsArm` (``reset(q)``,
``step(q_cmd, tau_ff) -> q``, ``qd``, ``torque``) per arm.

Built arms (their compiled MuJoCo models) and master runs are kept per set
of cell-defining parameters (:func:`dualarm.sim.cell_cache.cell_key`), as
the cell cache keeps cells, and not at all inside
:func:`~dualarm.sim.cell_cache.uncached`; each run gets arms with data of
their own (:meth:`PhysicsArm.fresh <dualarm.plant.physics.PhysicsArm.fresh>`).
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict

import numpy as np

#: built arms and master runs by key, least recently used dropped beyond _SIZE
_KEPT: OrderedDict = OrderedDict()
_SIZE = 8
_LOCK = threading.Lock()
_BUILDING = threading.RLock()


def _key(cell, *parts) -> tuple:
    from dualarm.sim.cell_cache import cell_key

    digest = hashlib.sha256()
    for p in parts:
        digest.update(np.ascontiguousarray(p, dtype=float).tobytes())
    return (cell_key(cell.scenario), digest.hexdigest())


def _kept(key, build):
    """``build()`` once per key (unless the cell cache is switched off); the kept value after.

    One build at a time (:data:`_BUILDING`): the runs of one simulate() in threads (:mod:`dualarm.sim.runs`)
    ask for the same arms at once; the first builds them, the others wait for it and take its (and MuJoCo's
    model compiler is never run from two threads at once).
    """
    from dualarm.sim.cell_cache import CACHE

    if CACHE.size == 0:
        with _BUILDING:
            return build()
    with _LOCK:
        if key in _KEPT:
            _KEPT.move_to_end(key)
            return _KEPT[key]
    with _BUILDING:
        with _LOCK:
            if key in _KEPT:  # built by another thread meanwhile
                return _KEPT[key]
        value = build()
        with _LOCK:
            _KEPT[key] = value
            while len(_KEPT) > _SIZE:
                _KEPT.popitem(last=False)
    return value


def _build_arm(cell, which: str, q_home):
    from dualarm.plant.physics import PhysicsArm
    from dualarm.robot.dynamics import arm_dynamics

    sc = cell.scenario
    p = sc.plant
    arm = cell.slave if which == "slave" else cell.master
    spec = sc.slave.dynamics if which == "slave" else sc.master.dynamics
    return PhysicsArm(
        arm_dynamics(arm, spec), cell.period_s, q_home, substeps=p.substeps * sc.plant_periods,
        integrator=p.integrator,
        bandwidth_hz=p.bandwidth_hz if p.bandwidth_hz is not None else sc.servo.natural_frequency_hz,
        damping=p.damping if p.damping is not None else sc.servo.damping, friction=p.friction, drive=p.drive,
        name=f"{which} ({sc.slave.model if which == 'slave' else sc.master.model})",
    )


def physics_arm(cell, which: str, q_home):
    """A :class:`~dualarm.plant.physics.PhysicsArm` of the cell's ``"slave"`` or ``"master"``, gains at ``q_home``, at rest there.

    One :meth:`~dualarm.plant.physics.PhysicsArm.step` per control period, which is ``scenario.plant_periods``
    plant periods of ``plant.substeps`` physics steps each (the set-point held over them all, so this is the
    plant period's arm stepped that many times, step for step; the one stepping convention, the emulated
    robot's too).  Its model is built once per cell and ``q_home`` (rad); each call returns an arm with data
    of its own.
    """
    tpl = _kept(("arm", which) + _key(cell, q_home), lambda: _build_arm(cell, which, q_home))
    return tpl.fresh()


def master_run(master, target, ff, n: int) -> np.ndarray:
    """The master's joint positions (rad), velocities (rad/s) and torques (N m), (3, n, 6): row 0 at rest, row k+1 after period k.

    ``master`` a :class:`~dualarm.plant.physics.PhysicsArm` at rest at its
    start (stepped in place), set-points ``target`` and feedforward ``ff``
    (N m) by period.
    """
    from dualarm.plant._mj_kernel import arm_run

    out = np.zeros((3, n, master.n))
    a = master.kernel_args
    arm_run(a[0], a[1], a[2], a[3], a[4], master.data.qfrc_actuator, np.ascontiguousarray(target, dtype=float),
            np.ascontiguousarray(ff, dtype=float), a[5], a[6], a[7], out)
    return out


def _master(cell):
    """The master arm (at the end of its run), its set-points, feedforward and run (see :func:`master_run`)."""
    q = np.asarray(cell.q_master_plan, dtype=float)
    master = _build_arm(cell, "master", q[0])
    T = cell.period_s
    if master.drive == "computed_torque":  # each joint is the kinematic servo: its commands, as the kinematic plant's
        target = np.asarray(cell.master_feedforward(), dtype=float)
        ff = np.zeros_like(target)
    else:  # the plan's inverse dynamics
        qd = np.gradient(q, T, axis=0)
        qdd = np.gradient(qd, T, axis=0)
        f = master.feedforward(q, qd, qdd)
        target, ff = 0.5 * (q[:-1] + q[1:]), 0.5 * (f[:-1] + f[1:])
    n = cell.samples + 1
    return master, target, ff, master_run(master, target, ff, n)


class CellPhysics:
    """The slave of a cell in MuJoCo at rest at its start, and the master's run ``m_run`` (3, samples + 1, 6) (see :func:`master_run`).

    The master's set-point over period k (``m_target``) is its plan half-way
    between samples k and k+1 (what a set-point held over the period tracks
    best), with the feedforward (``m_ff``) of the plan's velocity and
    acceleration there; under the computed-torque drive (every joint the
    kinematic servo) it takes the kinematic plant's master commands instead
    (``Cell.master_feedforward``).
    """

    def __init__(self, cell):
        self.slave = physics_arm(cell, "slave", cell.q_slave_home)
        plan = np.asarray(cell.q_master_plan, dtype=float)
        self.master, self.m_target, self.m_ff, self.m_run = _kept(("master",) + _key(cell, plan), lambda: _master(cell))

    @property
    def torque_limits(self) -> dict:
        """The joints' torque limits (N m), per arm."""
        return {"slave": self.slave.torque_limit.copy(), "master": self.master.torque_limit.copy()}


__all__ = ["CellPhysics", "master_run", "physics_arm"]
