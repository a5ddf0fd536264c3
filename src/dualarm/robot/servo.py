"""Joint position servo: a second-order loop per joint, exactly discretised.

Each joint obeys ``q'' = wn^2 (q_cmd - q) - 2 zeta wn q'`` with the command
held over a sample (zero-order hold).  The discretisation is exact (matrix
exponential).  Joint velocity and acceleration limits are applied on top:
when the exact step would exceed them, the sample's acceleration is clipped
and the joint integrates with the clipped value (trapezoidal position update).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.linalg import expm

from dualarm.errors import ConfigError


def servo_discretisation(wn_rad_s: float, zeta: float, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of one joint: returns Phi (2x2) and Gamma (2,).

    State [q (rad), q' (rad/s)]; x(k+1) = Phi x(k) + Gamma q_cmd(k).
    """
    phi, gam = _discretisation(float(wn_rad_s), float(zeta), float(period_s))
    return phi.copy(), gam.copy()


@lru_cache(maxsize=64)
def _discretisation(wn_rad_s: float, zeta: float, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    # cached: every cell builds servos for both arms, six joints each, with the same
    # numbers, and expm's LAPACK call can take milliseconds on a loaded machine
    # with threaded BLAS
    A = np.array([[0.0, 1.0], [-(wn_rad_s**2), -2.0 * zeta * wn_rad_s]])
    B = np.array([0.0, wn_rad_s**2])
    aug = np.zeros((3, 3))
    aug[:2, :2] = A
    aug[:2, 2] = B
    E = expm(aug * period_s)
    return E[:2, :2], E[:2, 2]


class JointServo:
    """Position servos of an n-joint arm.

    Parameters
    ----------
    n: number of joints.
    natural_frequency_hz: loop natural frequency (Hz), scalar or per joint.
    damping: damping ratio, scalar or per joint.
    period_s: control period (s).
    max_velocity_rad_s, max_acceleration_rad_s2: limits (scalar or per joint;
        ``inf`` disables).
    """

    def __init__(
        self,
        n: int,
        natural_frequency_hz,
        damping,
        period_s: float,
        max_velocity_rad_s=np.inf,
        max_acceleration_rad_s2=np.inf,
    ):
        if not (np.isfinite(period_s) and period_s > 0):
            raise ConfigError(f"must be > 0, got {period_s}", "period_s")
        fn = np.broadcast_to(np.asarray(natural_frequency_hz, dtype=float), (n,)).copy()
        z = np.broadcast_to(np.asarray(damping, dtype=float), (n,)).copy()
        vmax = np.broadcast_to(np.asarray(max_velocity_rad_s, dtype=float), (n,)).copy()
        amax = np.broadcast_to(np.asarray(max_acceleration_rad_s2, dtype=float), (n,)).copy()
        for name, v in (("natural_frequency_hz", fn), ("damping", z), ("max_velocity_rad_s", vmax), ("max_acceleration_rad_s2", amax)):
            if np.any(np.isnan(v)) or np.any(v <= 0):
                raise ConfigError(f"must be > 0, got {v.tolist()}", name)
        if np.any(~np.isfinite(fn)) or np.any(~np.isfinite(z)):
            raise ConfigError("must be finite", "natural_frequency_hz")
        self.n = n
        self.period_s = float(period_s)
        self.natural_frequency_hz = fn
        self.damping = z
        self.max_velocity = vmax
        self.max_acceleration = amax
        phis, gams = zip(*(servo_discretisation(2 * np.pi * f, zz, period_s) for f, zz in zip(fn, z)))
        self._phi = np.array(phis)  # (n, 2, 2)
        self._gam = np.array(gams)  # (n, 2)
        self.q = np.zeros(n)
        self.qd = np.zeros(n)
        self.limited = np.zeros(n, dtype=bool)

    def reset(self, q, qd=None) -> None:
        """Put the joints at rest (or at velocity ``qd``) at ``q`` (rad)."""
        self.q = np.array(q, dtype=float).reshape(self.n)
        self.qd = np.zeros(self.n) if qd is None else np.array(qd, dtype=float).reshape(self.n)

    def step(self, q_cmd) -> np.ndarray:
        """Advance one period with command ``q_cmd`` (rad); returns the new joint angles."""
        u = np.asarray(q_cmd, dtype=float)
        q, qd, ph, g = self.q, self.qd, self._phi, self._gam
        q_new = ph[:, 0, 0] * q + ph[:, 0, 1] * qd + g[:, 0] * u
        qd_new = ph[:, 1, 0] * q + ph[:, 1, 1] * qd + g[:, 1] * u
        T = self.period_s
        acc = (qd_new - qd) / T
        lim = (np.abs(acc) > self.max_acceleration) | (np.abs(qd_new) > self.max_velocity)
        self.limited = lim
        if np.any(lim):
            a = np.clip(acc, -self.max_acceleration, self.max_acceleration)
            v = np.clip(qd + a * T, -self.max_velocity, self.max_velocity)
            p = q + 0.5 * (qd + v) * T
            q_new = np.where(lim, p, q_new)
            qd_new = np.where(lim, v, qd_new)
        self.q, self.qd = q_new, qd_new
        return q_new.copy()


__all__ = ["JointServo", "servo_discretisation"]
