"""Build a dual-arm cell from a scenario: arms, frames, plans, and the reach check.

Everything is in SI units (m, rad, s) from here on.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from dualarm.coordination.frames import FrameChain, inv, transform
from dualarm.coordination.sensor import SensorConfig
from dualarm.errors import ConfigError, UnreachableTarget
from dualarm.robot import Arm, DHJoint, JointServo
from dualarm.robot.postures import MIN_MANIPULABILITY  # below it a configuration counts as near-singular
from dualarm.sim.plant import ArmPlant
from dualarm.task.paths import paper_reference
from dualarm.task.scenario import ArmSpec, Scenario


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
    T_me_st_path: np.ndarray      # (samples + P + 1, 4, 4) master end <- torch, per sample (seams vary it)
    transient_s: float            # metrics "after the transient" start here (s)
    disturbance_w: np.ndarray     # (samples + 1, 3) unplanned master-end displacement (world, m)
    seam_s_m: np.ndarray | None = None  # (samples + 1,) arc length along the seam at each sample (m); None on the paper path
    #: where the slave's base is: {"mode": "manual"}, or the auto placement's record
    #: ({"mode": "auto", "master_base_to_slave_base": {"xyz_m", "rpy_deg"}, ...}, see Placement.as_dict)
    placement: dict | None = None
    disturbance_rotvec_w: np.ndarray | None = None  # (samples + 1, 3) the end's unplanned rotation (world rotvec, rad) or None

    def servo(self) -> JointServo:
        """The joint servos of either arm: one :meth:`~JointServo.step` per control period, ``scenario.plant_periods`` plant periods each."""
        s = self.scenario.servo
        return JointServo(6, s.natural_frequency_hz, s.damping, self.period_s, s.max_velocity_rad_s, s.max_acceleration_rad_s2,
                          substeps=self.scenario.plant_periods)

    @property
    def physics(self) -> bool:
        """True when the arms are rigid-body dynamics (``[plant] kind = "mujoco"``)."""
        return self.scenario.plant.kind == "mujoco"

    def slave_plant(self) -> ArmPlant:
        """The slave under its joint servos, or in MuJoCo under its drives (the physics plant)."""
        if self.physics:
            from dualarm.sim.physics_stage import physics_arm

            return ArmPlant(self.slave, physics_arm(self, "slave", self.q_slave_home))
        return ArmPlant(self.slave, self.servo())

    def master_plant(self) -> ArmPlant:
        return ArmPlant(self.master, self.servo())

    def task_to_world(self, p_task) -> np.ndarray:
        """Task-frame point(s) (3,) or (n, 3) to the world (m)."""
        return np.asarray(p_task) @ self.T_w_task[:3, :3].T + self.T_w_task[:3, 3]

    def world_to_task(self, p_w) -> np.ndarray:
        """World point(s) (3,) or (n, 3) to the task frame (m)."""
        return (np.asarray(p_w) - self.T_w_task[:3, 3]) @ self.T_w_task[:3, :3]

    def master_feedforward(self) -> np.ndarray:
        """Joint commands that make the master's second-order servos follow their plan.

        ``q_cmd = q + 2 zeta / wn q' + q'' / wn^2`` along the planned joint
        path, derivatives by central differences (the inverse of the servo
        model, so the position-controlled master tracks its planned path).
        Row k is the command applied at sample k (aimed at sample k + 1).
        """
        s = self.scenario.servo
        q = self.q_master_plan
        T = self.period_s
        # every closed loop of a cell asks for it: computed once per plan and servo, a copy each call; the plan's
        # values are compared too (a few us), so a plan changed in place is not answered from the cache
        key = (id(q), float(s.natural_frequency_hz), float(s.damping), float(T))
        with _FF_LOCK:
            hit = _FF.get(key)
            if hit is not None and hit[0] is q and np.array_equal(hit[1], q):
                _FF.move_to_end(key)
                return hit[2].copy()
        out = _feedforward(q, s.natural_frequency_hz, s.damping, T)
        with _FF_LOCK:
            _FF[key] = (q, q.copy(), out)
            while len(_FF) > 8:
                _FF.popitem(last=False)
        return out.copy()


#: the master's feedforward by (plan object, servo): (the plan, kept so that its id stays its own; its values then; the feedforward)
_FF: OrderedDict = OrderedDict()
_FF_LOCK = threading.Lock()


def _feedforward(q: np.ndarray, natural_frequency_hz: float, damping: float, T: float) -> np.ndarray:
    """:meth:`Cell.master_feedforward` of the planned joint path ``q`` (n, 6) rad, the servo's frequency (Hz), damping and period ``T`` (s)."""
    wn = 2 * math.pi * natural_frequency_hz
    qd = np.gradient(q, T, axis=0)
    qdd = np.gradient(qd, T, axis=0)
    cmd = q + (2 * damping / wn) * qd + qdd / wn**2
    # aim at the next sample
    out = np.empty_like(cmd)
    out[:-1] = cmd[1:]
    out[-1] = cmd[-1]
    return out


def _unreachable(who: str, k: int, period_s: float, T, arm: Arm | None = None, q0=None, hint: str = "") -> ConfigError:
    why = f": {arm.why_unreachable(T, q0)}" if arm is not None else ""
    return ConfigError(
        f"{who} cannot reach sample {k} (t={k * period_s:.3f} s) at {np.round(np.asarray(T)[:3, 3], 4).tolist()} m "
        f"within its joint limits{why}{hint}",
        "path",
    )


def _singular(who: str, k: int, period_s: float, w: float) -> ConfigError:
    return ConfigError(
        f"{who} is near a singularity at sample {k} (t={k * period_s:.3f} s): manipulability {w:.2e} "
        f"< {MIN_MANIPULABILITY:g}",
        "path",
    )


def _ik_path(arm: Arm, poses: np.ndarray, q0, period_s: float, who: str, check_upto: int, compiled: bool = True, hint: str = "") -> np.ndarray:
    """IK along a pose path from seed q0 (the reach check): raises a ConfigError naming the first bad sample.

    ``compiled`` runs the whole path in one numba function
    (:func:`dualarm.sim._fast_loop.ik_path_kernel`, the same LM iterations);
    False (or no numba) calls :meth:`Arm.ik` sample by sample, the reference.
    """
    if compiled:
        try:
            from dualarm.robot._kin_kernels import kin_table
            from dualarm.sim._fast_loop import ik_path_kernel
        except ImportError:  # pragma: no cover - numba is pinned
            compiled = False
    if compiled:
        consts, jtype, qlim = kin_table(arm, exact=True)
        poses_c = np.ascontiguousarray(poses, dtype=float)
        out = np.empty((len(poses_c), arm.n))
        status, k, w = ik_path_kernel(consts, jtype, qlim, poses_c, np.asarray(q0, dtype=float).copy(), check_upto, MIN_MANIPULABILITY, out)
        if status == 1:
            raise _unreachable(who, k, period_s, poses_c[k], arm, out[k - 1] if k > 0 else q0, hint)
        if status == 2:
            raise _singular(who, k, period_s, w)
        return out
    q = np.asarray(q0, dtype=float)
    out = np.empty((len(poses), arm.n))
    for k, T in enumerate(poses):
        try:
            q_next = arm.ik(T, q, explain=False)
        except UnreachableTarget:
            raise _unreachable(who, k, period_s, T, arm, q, hint) from None
        q = q_next
        if k <= check_upto:
            w = arm.manipulability(q)
            if w < MIN_MANIPULABILITY:
                raise _singular(who, k, period_s, w)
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


def _min_twist(R: np.ndarray) -> np.ndarray:
    """Keep each torch's z axis; choose x closest to the first torch's x (no spin about the torch axis).

    A welding torch is symmetric about its axis, so the seam frame's twist
    (a full turn on a circle) need not reach the slave's wrist.
    """
    x_ref = R[0, :, 0]
    z = R[:, :, 2]
    x = x_ref[None, :] - (z @ x_ref)[:, None] * z
    norm = np.linalg.norm(x, axis=1)
    bad = norm < 1e-6
    if np.any(bad):  # the axis swung onto the reference: fall back to the seam frame's own x
        x[bad] = R[bad, :, 0]
        norm[bad] = np.linalg.norm(x[bad], axis=1)
    x /= norm[:, None]
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def _seam_geometry(sc: Scenario):
    """The seam object (workpiece frame, m) from the scenario."""
    from dualarm.task import seams

    pth = sc.path
    mm = 1e-3
    nrm = pth.normal
    try:
        if pth.kind == "line":
            return seams.line_seam(np.array(pth.start_mm) * mm, np.array(pth.end_mm) * mm, normal=nrm)
        if pth.kind == "arc":
            return seams.arc_seam(
                np.array(pth.center_mm) * mm, pth.radius_mm * mm, math.radians(pth.start_angle_deg), math.radians(pth.sweep_deg), normal=nrm
            )
        if pth.kind == "circle":
            return seams.circle_seam(np.array(pth.center_mm) * mm, pth.radius_mm * mm, normal=nrm, start_angle_rad=math.radians(pth.start_angle_deg))
        if pth.kind == "spline":
            return seams.spline_seam(np.array(pth.points_mm) * mm, normal=nrm)
        return seams.polyline_seam_from_csv(pth.file, frame=pth.frame.matrix(), normal=nrm, smooth=pth.smooth)
    except ConfigError as exc:
        msg = str(exc)
        if pth.kind == "csv":
            raise ConfigError(msg) from None
        names = {"start_m": "start_mm", "end_m": "end_mm", "radius_m": "radius_mm", "sweep_rad": "sweep_deg", "points_m": "points_mm"}
        field = names.get(exc.field or "", exc.field or "")
        text = msg.split(": ", 1)[-1]
        for a, b in names.items():
            text = text.replace(a, b)
        raise ConfigError(f"path.{field}: {text}" if field else msg, f"path.{field}", prefix=False) from None


def _disturbance(sc: Scenario, n: int, T: float, R_w_wp: np.ndarray) -> np.ndarray:
    """Master-end disturbance in the world (m), (n, 3): the vibration components plus seeded OU drift."""
    d = sc.disturbance
    out = np.zeros((n, 3))
    t = np.arange(n) * T
    tones = [(d.vibration_amplitude_mm, d.vibration_frequency_hz, d.vibration_direction, 0.0)]
    tones += [(v.amplitude_mm, v.frequency_hz, v.direction, v.phase_deg) for v in d.vibrations]
    for amp_mm, f_hz, direction, phase_deg in tones:
        if amp_mm > 0:
            u = np.asarray(direction, dtype=float)
            u = u / np.linalg.norm(u)
            out += (amp_mm * 1e-3) * np.sin(2 * np.pi * f_hz * t + math.radians(phase_deg))[:, None] * u[None, :]
    if d.drift_std_mm > 0:
        rng = np.random.default_rng(sc.seed + 7919)
        a = math.exp(-T / d.drift_time_constant_s)
        sig = d.drift_std_mm * 1e-3
        x = np.zeros(3)
        w = rng.normal(0.0, 1.0, (n, 3)) * sig * math.sqrt(1 - a * a)
        drift = np.empty((n, 3))
        for k in range(n):
            drift[k] = x
            x = a * x + w[k]
        out += drift
    return out @ R_w_wp.T


def _angular_disturbance(sc: Scenario, n: int, T: float, R_w_task: np.ndarray) -> np.ndarray | None:
    """The master end's unplanned rotation (world rotation vector, rad), (n, 3): the angular vibrations' sum; None without any."""
    tones = [v for v in sc.disturbance.angular_vibrations if v.amplitude_deg > 0]
    if not tones:
        return None
    t = np.arange(n) * T
    out = np.zeros((n, 3))
    for v in tones:
        u = (R_w_task if v.frame == "task" else np.eye(3)) @ (np.asarray(v.axis, dtype=float) / np.linalg.norm(v.axis))
        out += math.radians(v.amplitude_deg) * np.sin(2 * np.pi * v.frequency_hz * t + math.radians(v.phase_deg))[:, None] * u[None, :]
    return out


def _home(spec: ArmSpec, arm: Arm, who: str) -> np.ndarray:
    """The home posture (rad; m for prismatic joints): the scenario's, or the model's documented default."""
    q = arm.posture_from_edge(spec.home_q_deg) if spec.home_q_deg is not None else arm.q_home
    if not arm.within_limits(q):
        bad = [j + 1 for j in range(arm.n) if not (arm.qlim[0, j] <= q[j] <= arm.qlim[1, j])]
        raise ConfigError(f"home posture is outside the joint limits (joint {', '.join(map(str, bad))})", f"{who}.home_q_deg")
    return q


def _place(sc: Scenario, master: Arm, q_master, start_w, path_w, T_w_mb, spin_free: bool = False):
    """Auto placement: master base <- slave base, the slave's start posture, the record, the torch spin (rad)."""
    from dualarm.sim.placement import place_slave, segment_points

    slave_local = _arm(sc.slave, np.eye(4), "slave")
    q_s_home = _home(sc.slave, slave_local, "slave")
    T_mb_w = inv(T_w_mb)
    m_local = _arm(sc.master, np.eye(4), "master")
    # the master's links at the start, middle and end of its path (its base column excluded)
    pts = [m_local.link_points(q_master[k]) for k in (0, len(q_master) // 2, len(q_master) - 1)]
    pl = place_slave(
        slave_local,
        q_s_home,
        T_mb_w @ start_w,
        T_mb_w @ path_w,
        np.concatenate([segment_points(p[1:]) for p in pts]),
        float(pts[0][1, 2]),
        spin_free=spin_free,
        period_s=sc.timing.period_s,
    )
    return pl.T_mb_sb, pl.q_start, pl.as_dict(), pl.spin_rad


def _reach_error(who: str, arm: Arm, T, q0, what: str, field: str, hint: str = "") -> ConfigError:
    return ConfigError(f"{who} cannot reach {what}: {arm.why_unreachable(T, q0)}{hint}", field)


def sensor_config(sc: Scenario) -> SensorConfig:
    """The laser's settings of a scenario in SI units (m, s, rad), as the cell carries them."""
    sn = sc.sensor
    return SensorConfig(
        rate_hz=sn.rate_hz,
        latency_s=sn.latency_ms * 1e-3,
        noise_std_m=sn.noise_std_mm * 1e-3,
        dropout_probability=sn.dropout_probability,
        max_range_m=sn.max_range_mm * 1e-3,
        mount=tuple(map(tuple, sn.mount.matrix())),
        orientation_noise_std_rad=math.radians(sn.orientation_noise_std_deg),
    )


def build_cell(sc: Scenario) -> Cell:
    """Build arms, frames and plans, and check that both arms can follow the whole path.

    With ``frames.placement`` ``"auto"`` the slave's base is placed first
    (:mod:`dualarm.sim.placement`); ``Cell.placement`` records where.
    Raises :class:`ConfigError` (field ``path``) naming the first sample that
    is out of reach or near a singularity, how far off it is and why.
    """
    T = sc.timing.period_s
    P = sc.dmc.P
    fr = sc.frames
    auto = fr.mode == "auto"
    T_w_mb = fr.world_to_master_base.matrix()
    T_me_st = fr.master_end_to_slave_tool.matrix()
    master = _arm(sc.master, T_w_mb, "master")
    q_m_home = _home(sc.master, master, "master")
    hint = ""
    if not auto:
        hint = '; frames.master_base_to_slave_base is placed by hand: frames.placement = "auto" places the slave for these arms'
        chain = FrameChain(T_w_mb, fr.master_base_to_slave_base.matrix(), T_me_st)
        slave = _arm(sc.slave, chain.T_w_sb, "slave")
        q_s_home = _home(sc.slave, slave, "slave")
        placement = {"mode": "manual"}
    pth = sc.path
    if pth.kind == "paper":
        K = sc.samples
        unit = pth.unit_m
        ks = np.arange(K + P + 1)
        ref_task = paper_reference(ks, pth.x_amplitude, pth.x_period_samples, pth.y, pth.z) * unit
        # the slave's tool at home: given by its posture (manual), or facing the master's end at home (auto)
        T_home = master.fk(q_m_home) @ T_me_st if auto else slave.fk(q_s_home)
        amp = np.radians(pth.torch_rpy_amplitude_deg)
        if np.any(amp != 0):
            phase = np.sin(2 * np.pi * ks / pth.torch_period_samples)
            R_st = np.array([T_home[:3, :3] @ transform(rpy_rad=amp * ph)[:3, :3] for ph in phase])
        else:
            R_st = np.repeat(T_home[None, :3, :3], len(ks), axis=0)
        T_w_task = np.eye(4)
        T_w_task[:3, 3] = T_home[:3, 3]
        _check_workspace(sc, ref_task, unit)
        poses_st = np.repeat(np.eye(4)[None], len(ks), axis=0)
        poses_st[:, :3, :3] = R_st
        poses_st[:, :3, 3] = ref_task @ T_w_task[:3, :3].T + T_w_task[:3, 3]
        T_me_st_path = np.repeat(T_me_st[None], len(ks), axis=0)
        master_plan = poses_st @ inv(T_me_st)
        # (by hand, the slave's home decides where the master must go)
        q_master_plan = _ik_path(master, master_plan, q_m_home, T, "master", K, hint=hint)
        if auto:
            T_mb_sb, q_s_home, placement, _ = _place(sc, master, q_master_plan[: K + 1], T_home, poses_st[: K + 1], T_w_mb)
            chain = FrameChain(T_w_mb, T_mb_sb, T_me_st)
            slave = _arm(sc.slave, chain.T_w_sb, "slave")
        transient = 0.3 if sc.run.transient_s is None else sc.run.transient_s
        R_w_wp = np.eye(3)
    else:
        from dualarm.task import seams

        unit = 1e-3  # seams report lengths in mm
        seam = _seam_geometry(sc)
        prof = seams.time_law_profile(seam.length_m, pth.speed_mm_s * 1e-3, pth.accel_mm_s2 * 1e-3, T)
        s_k = np.asarray(prof.s_m)
        n_motion = len(s_k)
        K = n_motion - 1 + int(round(sc.timing.dwell_s / T))
        if sc.timing.samples is not None:
            if sc.timing.samples < n_motion - 1:
                raise ConfigError(
                    f"{sc.timing.samples} samples are shorter than the seam's motion ({n_motion - 1} samples)", "timing.samples"
                )
            K = sc.timing.samples
        s_all = np.concatenate([s_k, np.full(K + P + 1 - n_motion, s_k[-1])]) if K + P + 1 > n_motion else s_k[: K + P + 1]
        T_w_wp = master.fk(q_m_home)  # workpiece frame: the master end at home
        R_w_wp = T_w_wp[:3, :3]
        frames_w = T_w_wp @ seams.seam_poses(seam, s_all)
        torch = seams.torch_poses(
            frames_w, seams.torch_offset(pth.stand_off_mm * 1e-3, math.radians(pth.work_angle_deg), math.radians(pth.travel_angle_deg))
        )
        torch[:, :3, :3] = _min_twist(torch[:, :3, :3])
        master_plan = np.repeat(np.eye(4)[None], len(s_all), axis=0)
        master_plan[:, :3, :3] = R_w_wp
        master_plan[:, :3, 3] = frames_w[:, :3, 3]
        q_master_plan = _ik_path(master, master_plan, q_m_home, T, "master", K)
        # the torch's spin about its own axis is free: the one the slave's wrist has at home
        from dualarm.sim.placement import spun, torch_spin

        if auto:
            T_mb_sb, q_start, placement, spin = _place(sc, master, q_master_plan[: K + 1], torch[0], torch[: K + 1], T_w_mb, spin_free=True)
            chain = FrameChain(T_w_mb, T_mb_sb, T_me_st)
            slave = _arm(sc.slave, chain.T_w_sb, "slave")
        else:
            spin = torch_spin(torch[0, :3, :3], slave.fk(q_s_home)[:3, :3])
        torch = spun(torch, spin)
        T_me_st_path = np.linalg.inv(master_plan) @ torch
        poses_st = torch
        R_st = torch[:, :3, :3].copy()
        q0 = q_start if auto else q_s_home
        try:
            q_s_home = slave.ik(torch[0], q0, explain=False)
        except UnreachableTarget:
            raise _reach_error("the slave", slave, torch[0], q0, "the torch pose at the seam's start", "path", hint) from None
        T_w_task = np.eye(4)
        T_w_task[:3, 3] = torch[0, :3, 3]
        ref_task = (torch[:, :3, 3] - T_w_task[:3, 3]) @ T_w_task[:3, :3]
        _check_workspace(sc, ref_task, unit)
        transient = prof.ramp_s if sc.run.transient_s is None else sc.run.transient_s
        if transient >= K * T:
            raise ConfigError("the start ramp is longer than the run", "run.transient_s")
    offset_plan = np.einsum("kij,kj->ki", master_plan[:, :3, :3], T_me_st_path[:, :3, 3])
    # the slave must be able to follow its desired path too (seeded from its start)
    _ik_path(slave, poses_st[: K + 1], q_s_home, T, "slave", K, hint=hint)
    start = np.zeros(3)
    if pth.kind == "paper":
        start = np.asarray(pth.start, dtype=float) * unit
        if np.linalg.norm(start) > 0:
            T_start = T_home.copy()
            T_start[:3, 3] = T_home[:3, 3] + T_w_task[:3, :3] @ start
            try:
                q_s_home = slave.ik(T_start, q_s_home, explain=False)
            except UnreachableTarget:
                raise _reach_error("the slave", slave, T_start, q_s_home, "its start", "path.start", hint) from None
    from dualarm.sim.faults import check_faults

    check_faults(sc, K, T)  # every fault inside the run
    sensor = sensor_config(sc)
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
        R_home=slave.fk(q_s_home)[:3, :3].copy() if pth.kind != "paper" else T_home[:3, :3].copy(),
        master_plan=master_plan,
        offset_plan=offset_plan,
        q_master_plan=q_master_plan,
        sensor=sensor,
        slave_start_task=start,
        T_me_st_path=T_me_st_path,
        transient_s=float(transient),
        disturbance_w=_disturbance(sc, K + 1, T, R_w_wp),
        seam_s_m=None if pth.kind == "paper" else s_all[: K + 1].copy(),
        placement=placement,
        disturbance_rotvec_w=_angular_disturbance(sc, K + 1, T, T_w_task[:3, :3]),
    )
