"""Joint position servo: a second-order loop per joint, exactly discretised.

Each joint obeys ``q'' = wn^2 (q_cmd - q) - 2 zeta wn q'`` with the command
held over a sample (zero-order hold).  The discretisation is exact (matrix
exponential).  Joint velocity and acceleration limits are applied on top:
when the exact step would exceed them, the sample's acceleration is clipped
and the joint integrates with the clipped value (trapezoidal position update).

One implementation: :func:`servo_period`, a compiled kernel on plain
arrays, several plant periods per command period with the command held (the
multi-rate plant, ``[plant] period_s`` finer than the control period), is
what :class:`JointServo` and the closed loop (:mod:`dualarm.sim.loop`, both
arms) call; :func:`servo_step` is one plant period of it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit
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


@njit(cache=True, nogil=True)
def servo_period(q, qd, u, phi, gam, vmax, amax, T_plant, substeps, limited):  # pragma: no cover - compiled
    """One command period of every joint as ``substeps`` plant periods ``T_plant`` (s), the command ``u`` (rad) held.

    The servo's one kernel (:func:`servo_step` is one plant period of it):
    ``phi``, ``gam`` are the discretisation at the plant period; each plant
    period takes the exact step, or, where that would exceed a joint's
    acceleration or velocity limit, the clipped acceleration integrated
    (velocity clipped, trapezoidal position); ``limited[i]`` is True when
    joint i hit a limit in any of them.
    """
    for i in range(q.shape[0]):
        qi, vi = q[i], qd[i]
        hit = False
        for _ in range(substeps):
            qn = phi[i, 0, 0] * qi + phi[i, 0, 1] * vi + gam[i, 0] * u[i]
            vn = phi[i, 1, 0] * qi + phi[i, 1, 1] * vi + gam[i, 1] * u[i]
            acc = (vn - vi) / T_plant
            if abs(acc) > amax[i] or abs(vn) > vmax[i]:
                a = min(max(acc, -amax[i]), amax[i])
                v = min(max(vi + a * T_plant, -vmax[i]), vmax[i])
                qn = qi + 0.5 * (vi + v) * T_plant
                vn = v
                hit = True
            qi, vi = qn, vn
        limited[i] = hit
        q[i] = qi
        qd[i] = vi


@njit(cache=True, nogil=True)
def servo_step(q, qd, u, phi, gam, vmax, amax, T, limited):  # pragma: no cover - compiled
    """One period of every joint, in place on ``q`` (rad) and ``qd`` (rad/s), command ``u`` (rad).

    ``phi`` (n, 2, 2) and ``gam`` (n, 2) from :func:`servo_discretisation`,
    limits ``vmax`` (rad/s) and ``amax`` (rad/s^2) per joint, period ``T``
    (s); ``limited`` (n,) bool receives which joints hit a limit.  The
    limits act joint by joint (a limited joint takes the clipped
    acceleration, the others the exact step), so one pass without
    temporaries does it.  It is :func:`servo_period` of one plant period.
    """
    servo_period(q, qd, u, phi, gam, vmax, amax, T, 1, limited)


class JointServo:
    """Position servos of an n-joint arm (a face over :func:`servo_period` that owns the joint state).

    Parameters
    ----------
    n: number of joints.
    natural_frequency_hz: loop natural frequency (Hz), scalar or per joint.
    damping: damping ratio, scalar or per joint.
    period_s: command period (s): the controller's, one :meth:`step` each.
    max_velocity_rad_s, max_acceleration_rad_s2: limits (scalar or per joint;
        ``inf`` disables).
    substeps: plant periods per command period (``[plant] period_s``): the
        joints advance at ``period_s / substeps`` (:attr:`plant_period_s`),
        the command held over the command period (zero-order hold, as a
        robot's servo interface holds it); 1 = the servo at ``period_s``.

    ``q`` (rad), ``qd`` (rad/s) and ``limited`` (which joints hit a limit in
    the last step) are copies of the state.
    """

    def __init__(
        self,
        n: int,
        natural_frequency_hz,
        damping,
        period_s: float,
        max_velocity_rad_s=np.inf,
        max_acceleration_rad_s2=np.inf,
        substeps: int = 1,
    ):
        if not (np.isfinite(period_s) and period_s > 0):
            raise ConfigError(f"must be > 0, got {period_s}", "period_s")
        if int(substeps) != substeps or substeps < 1:
            raise ConfigError(f"must be a whole number >= 1, got {substeps}", "substeps")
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
        self.substeps = int(substeps)
        #: the joints' own period (s): ``period_s / substeps``
        self.plant_period_s = self.period_s / self.substeps if self.substeps > 1 else self.period_s
        self.natural_frequency_hz = fn
        self.damping = z
        self.max_velocity = vmax
        self.max_acceleration = amax
        phis, gams = zip(*(servo_discretisation(2 * np.pi * f, zz, self.plant_period_s) for f, zz in zip(fn, z)))
        #: the kernel's constants: Phi (n, 2, 2) and Gamma (n, 2)
        self.phi = np.ascontiguousarray(phis, dtype=float)
        self.gamma = np.ascontiguousarray(gams, dtype=float)
        self._q = np.zeros(n)
        self._qd = np.zeros(n)
        self._limited = np.zeros(n, dtype=bool)

    @property
    def q(self) -> np.ndarray:
        """Joint angles (rad), a copy."""
        return self._q.copy()

    @property
    def qd(self) -> np.ndarray:
        """Joint velocities (rad/s), a copy."""
        return self._qd.copy()

    @property
    def limited(self) -> np.ndarray:
        """Which joints hit the velocity or acceleration limit in the last step (bool, a copy)."""
        return self._limited.copy()

    def reset(self, q, qd=None) -> None:
        """Put the joints at rest (or at velocity ``qd``) at ``q`` (rad)."""
        self._q = np.array(q, dtype=float).reshape(self.n)
        self._qd = np.zeros(self.n) if qd is None else np.array(qd, dtype=float).reshape(self.n)
        self._limited = np.zeros(self.n, dtype=bool)

    def step(self, q_cmd) -> np.ndarray:
        """Advance one command period with command ``q_cmd`` (rad) held (``substeps`` plant periods); returns the new joint angles."""
        u = np.ascontiguousarray(q_cmd, dtype=float).reshape(self.n)
        if self.substeps == 1:
            servo_step(self._q, self._qd, u, self.phi, self.gamma, self.max_velocity, self.max_acceleration, self.period_s, self._limited)
        else:
            servo_period(self._q, self._qd, u, self.phi, self.gamma, self.max_velocity, self.max_acceleration, self.plant_period_s,
                         self.substeps, self._limited)
        return self._q.copy()


__all__ = ["JointServo", "servo_discretisation", "servo_period", "servo_step"]
