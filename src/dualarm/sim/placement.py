"""Automatic placement of the slave's base (``frames.placement = "auto"``).

The slave stands upright on the master's floor plane (or raised on a pedestal
so that its home tool height matches a higher target's; never below the floor), facing the master across the path's
start: with its home posture, its tool sits at the start pose's position,
the base behind the torch (opposite the direction the torch points).  Around
that nominal placement a small deterministic grid varies the bearing of the
base about the start point, its distance and its yaw; each candidate is
scored by the smallest manipulability of the slave along the path (IK at
evenly spread samples, seeded from its home posture), among candidates
whose joints stay clear of their limits and whose links stay out of the
master's base (and the master's out of the slave's).  The best one wins;
ties go to the earlier candidate in the grid, the nominal one first.

All in the master base frame; SI units (m, rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dualarm.coordination.frames import inv, rpy, transform
from dualarm.errors import ConfigError, UnreachableTarget

#: radius (m) of the keep-out cylinder about each base's vertical axis, up to its shoulder
BASE_CLEARANCE_M = 0.15
#: smallest horizontal distance (m) between the two bases
MIN_BASE_DISTANCE_M = 0.45
#: smallest joint-limit margin along the path (rad); a prismatic joint keeps a tenth of it in m (8.7 mm)
MIN_LIMIT_MARGIN_RAD = math.radians(5.0)
#: the grid about the nominal placement
BEARINGS_DEG = (0.0, -20.0, 20.0, -40.0, 40.0)
DISTANCE_SCALES = (1.0, 0.85, 1.15)
YAW_OFFSETS_DEG = (0.0, -20.0, 20.0)
#: path samples checked per candidate
PATH_SAMPLES = 41


@dataclass(frozen=True)
class Placement:
    """Where the slave's base went, and how well it does there."""

    T_mb_sb: np.ndarray            # master base <- slave base (4x4, m)
    q_start: np.ndarray            # slave posture at the path's start (rad)
    min_manipulability: float      # smallest slave manipulability along the checked path samples
    min_limit_margin_rad: float    # smallest joint-limit margin along them
    base_distance_m: float         # horizontal distance between the bases
    candidates: int                # grid points evaluated
    feasible: int                  # of which feasible
    spin_rad: float = 0.0          # turn of the torch about its own axis (seams: see torch_spin)

    def as_dict(self) -> dict:
        """The record for the cell and metrics.json (m, deg)."""
        return {
            "mode": "auto",
            "master_base_to_slave_base": {
                "xyz_m": [round(float(v), 6) for v in self.T_mb_sb[:3, 3]],
                "rpy_deg": [round(math.degrees(float(v)), 4) for v in rpy(self.T_mb_sb)],
            },
            "base_distance_m": round(self.base_distance_m, 6),
            "min_manipulability": float(self.min_manipulability),
            "min_joint_limit_margin_deg": round(math.degrees(self.min_limit_margin_rad), 3),
            "candidates": self.candidates,
            "feasible": self.feasible,
        }


def torch_spin(R_target, R_tool) -> float:
    """Angle (rad) about the target's z axis that turns its x axis closest to ``R_tool``'s x axis.

    A welding torch is symmetric about its axis: on a seam its spin is free,
    and is chosen so that the slave's wrist starts as it is at home.
    """
    R_target, x = np.asarray(R_target), np.asarray(R_tool)[:, 0]
    return math.atan2(float(x @ R_target[:, 1]), float(x @ R_target[:, 0]))


def spun(poses: np.ndarray, angle_rad: float) -> np.ndarray:
    """Poses (n, 4, 4) turned about their own z axes by ``angle_rad``."""
    out = np.array(poses, dtype=float, copy=True)
    out[..., :3, :3] = out[..., :3, :3] @ transform(rpy_rad=[0.0, 0.0, angle_rad])[:3, :3]
    return out


def _horizontal(v) -> np.ndarray:
    return np.array([v[0], v[1], 0.0])


def _unit(v, fallback) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return np.asarray(v, dtype=float) / n if n > 1e-6 else np.asarray(fallback, dtype=float)


def segment_points(pts: np.ndarray, per_segment: int = 8) -> np.ndarray:
    """Points along the polyline through ``pts`` (n, 3): ``per_segment`` per segment, ends included."""
    t = np.linspace(0.0, 1.0, per_segment)[:, None]
    return np.concatenate([pts[i] + t * (pts[i + 1] - pts[i]) for i in range(len(pts) - 1)])


def _enters(points: np.ndarray, base_xyz: np.ndarray, top_z: float) -> bool:
    """Do any of ``points`` (m, master base frame) enter the keep-out cylinder of a base at ``base_xyz``?"""
    d = np.linalg.norm(points[:, :2] - base_xyz[None, :2], axis=1)
    inside = (d < BASE_CLEARANCE_M) & (points[:, 2] > base_xyz[2] - 0.1) & (points[:, 2] < top_z)
    return bool(np.any(inside))


def _candidates(start_mb: np.ndarray, home_tool: np.ndarray):
    """Grid of (T_mb_sb, label) about the nominal placement, nominal first."""
    p0 = start_mb[:3, 3]
    # the base stands behind the torch: opposite the torch axis; a vertical torch: beyond the start, away from the master
    u = _unit(-_horizontal(start_mb[:3, 2]), _unit(_horizontal(p0), [1.0, 0.0, 0.0]))
    if float(np.linalg.norm(_horizontal(start_mb[:3, 2]))) < 0.2:
        u = _unit(_horizontal(p0), [1.0, 0.0, 0.0])
    rho = float(np.linalg.norm(home_tool[:2, 3]))
    th_home = math.atan2(home_tool[1, 3], home_tool[0, 3])
    # the base on the master's floor, and (if the start is higher than the home tool) raised on a pedestal to the
    # height that puts the home tool at the start's; never sunk below the floor
    dz = float(p0[2] - home_tool[2, 3])
    heights = [dz, 0.0] if dz > 0.05 else [0.0]
    for dz in heights:
        for beta in BEARINGS_DEG:
            c, s = math.cos(math.radians(beta)), math.sin(math.radians(beta))
            d = np.array([c * u[0] - s * u[1], s * u[0] + c * u[1], 0.0])
            for scale in DISTANCE_SCALES:
                b = p0 + scale * rho * d
                b[2] = dz
                for dyaw in YAW_OFFSETS_DEG:
                    # the home tool's direction from the base points back at the start, turned by dyaw
                    yaw = math.atan2(-d[1], -d[0]) - th_home + math.radians(dyaw)
                    yield transform(b, [0.0, 0.0, yaw])


def place_slave(
    slave_local, q_home, start_mb: np.ndarray, path_mb: np.ndarray, master_points_mb: np.ndarray, master_shoulder_z: float,
    spin_free: bool = False, period_s: float | None = None,
) -> Placement:
    """Choose the slave's base (see the module docstring).

    ``slave_local``: the slave :class:`~dualarm.robot.Arm` with its base at
    the identity; ``start_mb``: the slave tool's pose at the start, and
    ``path_mb`` (n, 4, 4) its desired poses along the path, in the master base
    frame; ``master_points_mb``: points (m) on the master's links at its
    postures along the path.  ``spin_free``: the torch may turn about its
    own axis (seams): each candidate turns the whole path by
    :func:`torch_spin` of its home tool orientation.  Raises :class:`ConfigError` (field
    ``frames.placement``) when no candidate lets the slave follow the path,
    saying why the nominal one fails.
    """
    q_home = np.asarray(q_home, dtype=float)
    home_tool = slave_local.fk(q_home)
    idx = np.unique(np.linspace(0, len(path_mb) - 1, PATH_SAMPLES).round().astype(int))
    targets = np.concatenate([start_mb[None], path_mb[idx]])
    margin_tol = np.where(slave_local.prismatic, MIN_LIMIT_MARGIN_RAD / 10.0, MIN_LIMIT_MARGIN_RAD)
    scored = []
    first_failure = None
    n = 0
    for T_mb_sb in _candidates(start_mb, home_tool):
        n += 1
        if float(np.linalg.norm(T_mb_sb[:2, 3])) < MIN_BASE_DISTANCE_M:
            continue
        T_sb_mb = inv(T_mb_sb)
        spin = torch_spin(start_mb[:3, :3], T_mb_sb[:3, :3] @ home_tool[:3, :3]) if spin_free else 0.0
        cand_targets = spun(targets, spin) if spin else targets
        q = q_home
        qs = []
        w_min, m_min = math.inf, math.inf
        ok = True
        for j, T in enumerate(cand_targets):
            T_local = T_sb_mb @ T
            try:
                q = slave_local.ik(T_local, q, explain=False)
            except UnreachableTarget:
                if first_failure is None:
                    first_failure = (T_local, q, j)
                ok = False
                break
            margin = slave_local.limit_margin(q)
            if np.any(margin < margin_tol):
                ok = False
                break
            w_min = min(w_min, slave_local.manipulability(q))
            m_min = min(m_min, float(np.min(margin)))
            qs.append(q)
        if ok:
            scored.append((w_min, -n, T_mb_sb, qs, m_min, spin))
    scored.sort(key=lambda c: (c[0], c[1]), reverse=True)
    sh_top = float(home_tool[2, 3])  # a generous top of the slave's keep-out: its home tool height
    for w_min, _neg_n, T_mb_sb, qs, m_min, spin in scored:
        if _clear(slave_local, T_mb_sb, qs, master_points_mb, master_shoulder_z, sh_top):
            return Placement(
                T_mb_sb=T_mb_sb,
                q_start=qs[0],
                min_manipulability=float(w_min),
                min_limit_margin_rad=float(m_min),
                base_distance_m=float(np.linalg.norm(T_mb_sb[:2, 3])),
                candidates=n,
                feasible=len(scored),
                spin_rad=float(spin),
            )
    if first_failure is not None:
        T_local, q, j = first_failure
        k = int(idx[j - 1]) if j > 0 else 0
        when = f", t={k * period_s:.3f} s" if period_s else ""
        where = "the path's start" if j == 0 else f"path sample {k}{when}"
        why = slave_local.why_unreachable(T_local, q)
        raise ConfigError(f"no slave base placement lets the slave follow the path: at {where}, {why}", "frames.placement")
    raise ConfigError(
        "no slave base placement keeps the joints clear of their limits and the links out of the other arm's base",
        "frames.placement",
    )


def _clear(slave_local, T_mb_sb, qs, master_points_mb, master_shoulder_z, slave_top_local_z) -> bool:
    """No slave link in the master's base, no master link in the slave's (start, middle and end of the path)."""
    b_s = T_mb_sb[:3, 3]
    top_s = b_s[2] + max(slave_top_local_z, float(slave_local.link_points(qs[0])[1, 2]))
    if _enters(master_points_mb, b_s, top_s):
        return False
    for q in (qs[0], qs[len(qs) // 2], qs[-1]):
        pts = slave_local.link_points(q)[1:]  # from the shoulder on: the base column itself stands there
        pts_mb = pts @ T_mb_sb[:3, :3].T + T_mb_sb[:3, 3]
        if _enters(segment_points(pts_mb), np.zeros(3), master_shoulder_z):
            return False
    return True


__all__ = ["Placement", "place_slave", "segment_points", "spun", "torch_spin"]
