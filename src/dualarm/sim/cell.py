"""Build a dual-arm cell from a scenario: arms, frames, plans, and the reach check.

Everything is in SI units (m, rad, s) from here on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dualarm.coordination.frames import FrameChain, inv, transform
from dualarm.coordination.sensor import SensorConfig
from dualarm.errors import ConfigError, UnreachableTarget
from dualarm.robot import Arm, DHJoint, JointServo
from dualarm.sim.plant import ArmPlant
from dualarm.task.paths import paper_reference
from dualarm.task.scenario import ArmSpec, Scenario

#: below this Yoshikawa manipulability a configuration counts as near-singular
MIN_MANIPULABILITY = 1e-3


def _arm(spec: ArmSpec, base, name: str) -> Arm:
    dh = None
    if spec.dh is not None:
        dh = [
            DHJoint(r.d_m, r.a_m, math.radians(r.alpha_deg), math.radians(r.offset_deg), tuple(map(math.radians, r.qlim_deg)))
            for r in spec.dh
        ]
    try:
        return Arm(spec.model, base=base, tool=spec.tool.matrix(), dh=dh, name=name)
    except ConfigError as exc:
        raise ConfigError(str(exc).removeprefix("model: "), f"{name}.model") from None


@dataclass
class Cell:
    """A built scenario: everything the closed loop needs, all SI."""

    scenario: Scenario
    period_s: float
    samples: int
    unit_m: float
    master: Arm
    slave: Arm
    chain: FrameChain
    T_w_task: np.ndarray          # task frame in the world (origin: slave tool at home)
    q_slave_home: np.ndarray      # rad
    ref_task: np.ndarray          # (samples + P + 1, 3) desired slave-tool position in the task frame (m)
    R_slave_tool: np.ndarray      # (samples + P + 1, 3, 3) desired slave-tool orientation (world)
    R_home: np.ndarray            # (3, 3) slave tool orientation at home: orientation outputs are relative to it
    master_plan: np.ndarray       # (samples + P + 1, 4, 4) planned master end pose (world)
    offset_plan: np.ndarray       # (samples + P + 1, 3) R_me_plan @ t_me_st (world, m)
    q_master_plan: np.ndarray     # (samples + P + 1, 6) IK of the master plan (rad)
    sensor: SensorConfig
    slave_start_task: np.ndarray  # (3,) m

    def servo(self) -> JointServo:
        s = self.scenario.servo
        return JointServo(6, s.natural_frequency_hz, s.damping, self.period_s, s.max_velocity_rad_s, s.max_acceleration_rad_s2)

    def slave_plant(self) -> ArmPlant:
        return ArmPlant(self.slave, self.servo())

    def master_plant(self) -> ArmPlant:
        return ArmPlant(self.master, self.servo())

    def task_to_world(self, p_task) -> np.ndarray:
        return self.T_w_task[:3, :3] @ np.asarray(p_task) + self.T_w_task[:3, 3]

    def world_to_task(self, p_w) -> np.ndarray:
        return self.T_w_task[:3, :3].T @ (np.asarray(p_w) - self.T_w_task[:3, 3])

    def master_feedforward(self) -> np.ndarray:
        """Joint commands that make the master's second-order servos follow their plan.

        ``q_cmd = q + 2 zeta / wn q' + q'' / wn^2`` along the planned joint
        path, derivatives by central differences (the inverse of the servo
        model, so the position-controlled master tracks its planned path).
        Row k is the command applied at sample k (aimed at sample k + 1).
        """
        s = self.scenario.servo
        wn = 2 * math.pi * s.natural_frequency_hz
        q = self.q_master_plan
        T = self.period_s
        qd = np.gradient(q, T, axis=0)
        qdd = np.gradient(qd, T, axis=0)
        cmd = q + (2 * s.damping / wn) * qd + qdd / wn**2
        # aim at the next sample
        out = np.empty_like(cmd)
        out[:-1] = cmd[1:]
        out[-1] = cmd[-1]
        return out


def _ik_path(arm: Arm, poses: np.ndarray, q0, period_s: float, who: str, check_upto: int) -> np.ndarray:
    """IK along a pose path from seed q0 (the reach check): raises a ConfigError naming the first bad sample."""
    q = np.asarray(q0, dtype=float)
    out = np.empty((len(poses), arm.n))
    for k, T in enumerate(poses):
        try:
            q = arm.ik(T, q)
        except UnreachableTarget:
            raise ConfigError(
                f"{who} cannot reach sample {k} (t={k * period_s:.3f} s) at {np.round(T[:3, 3], 4).tolist()} m "
                "within its joint limits",
                "path",
            ) from None
        if k <= check_upto:
            w = arm.manipulability(q)
            if w < MIN_MANIPULABILITY:
                raise ConfigError(
                    f"{who} is near a singularity at sample {k} (t={k * period_s:.3f} s): manipulability {w:.2e} "
                    f"< {MIN_MANIPULABILITY:g}",
                    "path",
                )
        out[k] = q
    return out


def _check_workspace(sc: Scenario, ref_task: np.ndarray, unit: float) -> None:
    """The reference must start inside the command box (else no command can follow it)."""
    lim = sc.limits
    r1 = ref_task[1] * 1e3  # mm, task frame
    if lim.workspace_min_mm is not None and np.any(r1 < np.asarray(lim.workspace_min_mm) - 1e-9):
        raise ConfigError(
            f"the reference at the first sample {np.round(r1, 3).tolist()} mm is below the workspace box", "limits.workspace_min_mm"
        )
    if lim.workspace_max_mm is not None and np.any(r1 > np.asarray(lim.workspace_max_mm) + 1e-9):
        raise ConfigError(
            f"the reference at the first sample {np.round(r1, 3).tolist()} mm is above the workspace box", "limits.workspace_max_mm"
        )


def build_cell(sc: Scenario) -> Cell:
    """Build arms, frames and plans, and check that both arms can follow the whole path.

    Raises :class:`ConfigError` (field ``path``) naming the first sample that
    is out of reach or near a singularity.
    """
    T = sc.timing.period_s
    K = sc.timing.samples
    P = sc.dmc.P
    chain = FrameChain(
        sc.frames.world_to_master_base.matrix(),
        sc.frames.master_base_to_slave_base.matrix(),
        sc.frames.master_end_to_slave_tool.matrix(),
    )
    master = _arm(sc.master, chain.T_w_mb, "master")
    slave = _arm(sc.slave, chain.T_w_sb, "slave")
    q_s_home = np.radians(sc.slave.home_q_deg) if sc.slave.home_q_deg is not None else slave.q_nominal
    q_m_home = np.radians(sc.master.home_q_deg) if sc.master.home_q_deg is not None else master.q_nominal
    for who, arm, q in (("slave", slave, q_s_home), ("master", master, q_m_home)):
        if not arm.within_limits(q):
            raise ConfigError("home posture is outside the joint limits", f"{who}.home_q_deg")
    T_home = slave.fk(q_s_home)
    T_w_task = np.eye(4)
    T_w_task[:3, 3] = T_home[:3, 3]
    unit = sc.path.unit_m
    ks = np.arange(K + P + 1)
    pth = sc.path
    ref_task = paper_reference(ks, pth.x_amplitude, pth.x_period_samples, pth.y, pth.z) * unit
    amp = np.radians(pth.torch_rpy_amplitude_deg)
    if np.any(amp != 0):
        phase = np.sin(2 * np.pi * ks / pth.torch_period_samples)
        R_st = np.array([T_home[:3, :3] @ transform(rpy_rad=amp * ph)[:3, :3] for ph in phase])
    else:
        R_st = np.repeat(T_home[None, :3, :3], len(ks), axis=0)
    poses_st = np.repeat(np.eye(4)[None], len(ks), axis=0)
    poses_st[:, :3, :3] = R_st
    poses_st[:, :3, 3] = ref_task @ T_w_task[:3, :3].T + T_w_task[:3, 3]
    _check_workspace(sc, ref_task, unit)
    T_st_me = inv(chain.T_me_st)
    master_plan = poses_st @ T_st_me
    offset_plan = master_plan[:, :3, :3] @ chain.T_me_st[:3, 3]
    q_master_plan = _ik_path(master, master_plan, q_m_home, T, "master", K)
    # the slave must be able to follow its desired path too (seeded from home)
    _ik_path(slave, poses_st[: K + 1], q_s_home, T, "slave", K)
    start = np.asarray(pth.start, dtype=float) * unit
    if np.linalg.norm(start) > 0:
        T_start = T_home.copy()
        T_start[:3, 3] = T_home[:3, 3] + T_w_task[:3, :3] @ start
        try:
            q_s_home = slave.ik(T_start, q_s_home)
        except UnreachableTarget:
            raise ConfigError("slave start is out of reach", "path.start") from None
    sn = sc.sensor
    sensor = SensorConfig(
        rate_hz=sn.rate_hz,
        latency_s=sn.latency_ms * 1e-3,
        noise_std_m=sn.noise_std_mm * 1e-3,
        dropout_probability=sn.dropout_probability,
        max_range_m=sn.max_range_mm * 1e-3,
        mount=tuple(map(tuple, sn.mount.matrix())),
        orientation_noise_std_rad=math.radians(sn.orientation_noise_std_deg),
    )
    return Cell(
        scenario=sc,
        period_s=T,
        samples=K,
        unit_m=unit,
        master=master,
        slave=slave,
        chain=chain,
        T_w_task=T_w_task,
        q_slave_home=q_s_home,
        ref_task=ref_task,
        R_slave_tool=R_st,
        R_home=T_home[:3, :3].copy(),
        master_plan=master_plan,
        offset_plan=offset_plan,
        q_master_plan=q_master_plan,
        sensor=sensor,
        slave_start_task=start,
    )
