"""Where is the master's end?  Reconstruction from the laser, with latency compensation.

A measurement acquired at sample j and delivered at sample k > j is combined
with the slave's own joint states *of sample j* (through forward kinematics,
i.e. the sensor pose at j) to give the master's end position at j.  Its
deviation from the master's plan at j is carried forward to now with the
plan: ``p_me(k) ~= p_me_plan(k) + (p_me(j) - p_me_plan(j))``.

Latency therefore only ages the deviation estimate; the slave's own motion is
never mixed with an old measurement, so latency costs accuracy but not
stability.  The naive alternative (``compensate_latency=False``) combines the
late measurement with the *current* sensor pose; it closes the slave's loop
through the delay; measured here it degrades to 3.6 mm RMS at 50 ms.

With ``filter_hz`` set, the deviation's rate (``order = 1``) or rate and
acceleration (``order = 2``) are estimated too, by a fading-memory
polynomial tracker over the measurements (alpha-beta or alpha-beta-gamma,
discount ``theta = exp(-2 pi filter_hz dt)``), and the deviation is carried
forward along that polynomial: to now (over the latency) and over the
controller's horizon (:meth:`MasterEndEstimator.deviation_at`).  A master
that vibrates or drifts is then followed without the lag of a held estimate.
"""

from __future__ import annotations

import numpy as np

from dualarm.coordination.sensor import Measurement


class MasterEndEstimator:
    """Estimate of the master end's deviation from its plan (world frame).

    ``deviation_m`` (3,) is the position deviation (m); ``deviation_R`` (3x3)
    the orientation deviation, a rotation applied on the left of the planned
    orientation (identity when the sensor reports no orientation).
    """

    def __init__(self, compensate_latency: bool = True, filter_hz: float | None = None, period_s: float = 1e-3, order: int = 1):
        if order not in (1, 2):
            raise ValueError("order must be 1 or 2")
        self.compensate_latency = compensate_latency
        self.filter_hz = filter_hz
        self.order = order
        self.period_s = period_s
        self.reset()

    def reset(self, deviation_m=None) -> None:
        self.deviation_m = np.zeros(3) if deviation_m is None else np.array(deviation_m, dtype=float)
        self.deviation_R = np.eye(3)
        #: estimated rate (m/s) and acceleration (m/s^2) of the position deviation, at the current sample
        self.rate_m_s = np.zeros(3)
        self.accel_m_s2 = np.zeros(3)
        self._filt = None  # (acquired_k, deviation, rate, acceleration) at acquisition
        self.age_samples = 0
        self.updates = 0
        #: measurements refused because they were not finite (NaN or inf): treated as no measurement
        self.rejected = 0

    def _track(self, j: int, d_meas: np.ndarray) -> None:
        """Fading-memory polynomial tracker update with a measurement acquired at sample j."""
        T = self.period_s
        if self._filt is None:
            self._filt = (j, d_meas.copy(), np.zeros(3), np.zeros(3))
            return
        j0, d0, v0, a0 = self._filt
        dt = max(j - j0, 1) * T
        # discount per update so that the tracker's bandwidth is about filter_hz
        th = np.exp(-2.0 * np.pi * self.filter_hz * dt)
        d_pred = d0 + v0 * dt + 0.5 * a0 * dt * dt
        v_pred = v0 + a0 * dt
        r = d_meas - d_pred
        if self.order == 1:
            alpha, beta = 1.0 - th**2, (1.0 - th) ** 2
            self._filt = (j, d_pred + alpha * r, v_pred + (beta / dt) * r, np.zeros(3))
        else:
            alpha = 1.0 - th**3
            beta = 1.5 * (1.0 - th) ** 2 * (1.0 + th)
            gamma = 0.5 * (1.0 - th) ** 3
            self._filt = (j, d_pred + alpha * r, v_pred + (beta / dt) * r, a0 + (2.0 * gamma / dt**2) * r)

    def _carry(self, k: int) -> None:
        """Deviation, rate and acceleration at sample k from the tracker's state."""
        j0, d0, v0, a0 = self._filt
        tau = (k - j0) * self.period_s
        self.deviation_m = d0 + v0 * tau + 0.5 * a0 * tau * tau
        self.rate_m_s = v0 + a0 * tau
        self.accel_m_s2 = a0

    def deviation_at(self, horizon_s: np.ndarray) -> np.ndarray:
        """Deviation (m) at the current sample plus ``horizon_s`` (n,) seconds: (n, 3), along the tracker's polynomial."""
        h = np.asarray(horizon_s, dtype=float)[:, None]
        return self.deviation_m + self.rate_m_s * h + 0.5 * self.accel_m_s2 * h * h

    def update(self, k: int, meas: Measurement | None, T_w_sensor_at, p_w_me_plan_at, R_w_me_plan_at=None) -> np.ndarray:
        """Fold in a delivered measurement (if any) and return the current position deviation estimate (m).

        ``T_w_sensor_at(j)`` gives the sensor pose in the world at sample j
        from the slave's recorded joint states; ``p_w_me_plan_at(j)`` (and
        ``R_w_me_plan_at(j)``) the master end's planned position (and
        orientation) at sample j.  A measurement with a NaN or inf is refused
        (counted in :attr:`rejected`) and the sample goes on as one without a
        measurement: the estimate never turns non-finite.
        """
        if meas is not None and not (
            np.isfinite(meas.position_m).all() and (meas.rotation is None or np.isfinite(meas.rotation).all())
        ):
            self.rejected += 1
            meas = None
        if meas is None:
            self.age_samples += 1
            if self._filt is not None:
                self._carry(k)
            return self.deviation_m
        j = meas.acquired_k if self.compensate_latency else k
        T = T_w_sensor_at(j)
        p_me = T[:3, :3] @ meas.position_m + T[:3, 3]
        d = p_me - p_w_me_plan_at(j)
        if self.filter_hz is None:
            self.deviation_m = d
        else:
            self._track(meas.acquired_k, d)
            self._carry(k)
        if meas.rotation is not None and R_w_me_plan_at is not None:
            self.deviation_R = (T[:3, :3] @ meas.rotation) @ np.asarray(R_w_me_plan_at(j)).T
        self.age_samples = k - meas.acquired_k
        self.updates += 1
        return self.deviation_m


__all__ = ["MasterEndEstimator"]
