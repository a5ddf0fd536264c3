"""Postures of one arm: a well-conditioned home for custom arms, the arm's reach, and why a pose is out of reach.

All deterministic (seeded starts, bounded local optimisation with scipy).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares, minimize

from dualarm.coordination.frames import log_so3

#: below this Yoshikawa manipulability a configuration counts as near-singular
MIN_MANIPULABILITY = 1e-3
#: orientation weight of the closest-pose search (m per rad: 1 rad counts as 100 mm)
_ROT_WEIGHT_M = 0.1


def _ranges(arm) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = arm.qlim
    return lo, np.minimum(hi - lo, 2 * np.pi)


def well_conditioned_posture(arm, inner: float = 0.6, starts: int = 8) -> np.ndarray:
    """A posture (rad; m for prismatic joints) of high manipulability inside the middle ``inner`` of every joint range.

    Maximises ``log(sqrt(det(J J^T)))`` with L-BFGS-B from the centre of the
    ranges and ``starts - 1`` seeded random postures; the best one wins.
    """
    lo, span = _ranges(arm)
    mid = lo + 0.5 * span
    b_lo, b_hi = mid - 0.5 * inner * span, mid + 0.5 * inner * span

    def cost(q):
        return -math.log(arm.manipulability(q) + 1e-12)

    rng = np.random.default_rng(0)
    seeds = [mid] + [rng.uniform(b_lo, b_hi) for _ in range(starts - 1)]
    best_q, best_c = mid, cost(mid)
    for q0 in seeds:
        r = minimize(cost, q0, method="L-BFGS-B", bounds=list(zip(b_lo, b_hi)), options={"maxiter": 200})
        if r.fun < best_c:
            best_q, best_c = np.asarray(r.x, dtype=float), float(r.fun)
    return best_q


def reach(arm, samples: int = 512) -> float:
    """Largest shoulder-to-tool distance (m) within the joint limits: seeded samples, the best refined."""
    lo, hi = arm.qlim
    rng = np.random.default_rng(0)
    qs = rng.uniform(lo, hi, (samples, arm.n))

    def dist(q):
        return float(np.linalg.norm(arm.fk(q)[:3, 3] - arm.shoulder(q)))

    d = np.array([dist(q) for q in qs])
    best = float(d.max())
    for i in np.argsort(d)[-3:]:
        r = minimize(lambda q: -dist(q), qs[i], method="L-BFGS-B", bounds=list(zip(lo, hi)), options={"maxiter": 100})
        best = max(best, -float(r.fun))
    return best


def closest_posture(arm, T_world, q0) -> np.ndarray:
    """The posture within the joint limits whose tool is nearest ``T_world`` (position, and orientation at 0.1 m/rad), from ``q0``."""
    T = np.asarray(T_world, dtype=float)
    lo, hi = arm.qlim
    eps = 1e-9

    def resid(q):
        A = arm.fk(q)
        return np.concatenate([A[:3, 3] - T[:3, 3], _ROT_WEIGHT_M * log_so3(A[:3, :3] @ T[:3, :3].T)])

    def jac(q):  # geometric Jacobian; the rotation part to first order in the error
        J = arm.jacobian(q)
        return np.vstack([J[:3], _ROT_WEIGHT_M * J[3:]])

    x0 = np.clip(np.asarray(q0, dtype=float), lo + eps, hi - eps)
    r = least_squares(resid, x0, jac=jac, bounds=(lo, hi), method="trf", xtol=1e-12, ftol=1e-12, max_nfev=200)
    return np.asarray(r.x, dtype=float)


def _joint_limit_text(arm, j: int, q: float) -> str:
    lo, hi = arm.qlim[:, j]
    lim = lo if abs(q - lo) < abs(q - hi) else hi
    if arm.prismatic[j]:
        return f"joint {j + 1} at its limit {lim * 1e3:.1f} mm"
    return f"joint {j + 1} at its limit {math.degrees(lim):.1f} deg"


def reach_diagnosis(arm, T_world, q0) -> str:
    """One phrase: how far off (mm) the closest pose found from ``q0`` is, and what stopped it.

    The cause is the first that applies: the target is beyond the arm's reach
    from its shoulder; joints sit at their limits; the arm is near a
    singularity (manipulability below 1e-3); otherwise the orientation cannot
    be held, or (when the closest pose is on the target) the solver's seed
    lies on another branch of the arm.
    """
    T = np.asarray(T_world, dtype=float)
    q = closest_posture(arm, T, q0)
    A = arm.fk(q)
    off_mm = float(np.linalg.norm(A[:3, 3] - T[:3, 3])) * 1e3
    ang = math.degrees(float(np.linalg.norm(log_so3(A[:3, :3] @ T[:3, :3].T))))
    head = f"the closest pose is {off_mm:.1f} mm and {ang:.1f} deg off"
    d_sh = float(np.linalg.norm(T[:3, 3] - arm.shoulder(q)))
    if d_sh > arm.reach_m:
        return f"{head}: beyond the arm's reach: {d_sh:.2f} m from the shoulder, reach {arm.reach_m:.2f} m"
    margin = arm.limit_margin(q)
    tol = np.where(arm.prismatic, 1e-4, math.radians(0.5))
    stuck = [j for j in np.argsort(margin) if margin[j] < tol[j]]
    if stuck and (off_mm > 0.1 or ang > 0.05):
        return f"{head}: " + ", ".join(_joint_limit_text(arm, j, q[j]) for j in stuck[:2])
    w = arm.manipulability(q)
    if w < MIN_MANIPULABILITY:
        return f"{head}: near a singularity (manipulability {w:.1e})"
    if off_mm > 0.1 or ang > 0.05:
        return f"{head}: the orientation cannot be held there (manipulability {w:.1e})"
    return f"{head}: a solution exists on another branch of the arm than the seed's"


__all__ = ["MIN_MANIPULABILITY", "closest_posture", "reach", "reach_diagnosis", "well_conditioned_posture"]
