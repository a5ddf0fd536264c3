"""The laser between two controller samples: an acquisition at a plant instant of the multi-rate loop.

With ``[plant] period_s`` finer than the control period the laser acquires on
the plant's grid, every ``round(1 / (rate_hz * plant.period_s))`` plant
periods (Python's ``round``: an exact half goes to the even neighbour, as
the control grid's :attr:`~dualarm.coordination.sensor.LaserSensor.every`).  An acquisition that falls between samples k and k+1 (plant period
i of n) is taken there by :func:`laser_between`, called from
:func:`dualarm.sim.loop.actuate` while it steps the plants: the master's
actual end at that instant (its joints then: on the physics plant, whose
master run is kept by sample, interpolated between the samples; and the
unplanned displacement interpolated between the samples) seen from the sensor's pose then (the
slave's joints then).  The frame is the controller's at sample k+1, as a
sensor's frame waits for the controller's next cycle: stamped k+1 (its
latency counts from there), with its own sensor pose and the master's plan
at its instant kept for the latency compensation (``State.acq_Ts``;
``acq_plan``, the position interpolated between the samples; ``acq_R``, the
orientation interpolated along the geodesic, ``exp(f log(R_{k+1} R_k^T)) R_k``;
``acq_off``), so the deviation it gives, position and orientation, is that
of its instant.
"""

from __future__ import annotations

from numba import njit

from dualarm._jitcache import drop_stale
from dualarm.coordination.frames import exp_so3_into, log_so3_into, mul3_into, mul3t_into, mul4_into
from dualarm.coordination.sensor import ACQUIRED, laser_frame
from dualarm.robot._kin_kernels import fk_into


@njit(cache=True, nogil=True)
def turn_end(dist, k, f, T_me, R_a, R_b):  # pragma: no cover - compiled
    """T_me's orientation turned by the master end's unplanned rotation at sample k + f (0 <= f < 1): ``dist`` (n, 6) holds
    its world rotation vector (rad) in columns 3..5 (interpolated linearly between samples); (n, 3) has none."""
    if dist.shape[1] < 6:
        return
    if f == 0.0:
        exp_so3_into(dist[k, 3], dist[k, 4], dist[k, 5], R_a)
    else:
        exp_so3_into(dist[k, 3] + f * (dist[k + 1, 3] - dist[k, 3]), dist[k, 4] + f * (dist[k + 1, 4] - dist[k, 4]),
                     dist[k, 5] + f * (dist[k + 1, 5] - dist[k, 5]), R_a)
    for i in range(3):
        for j in range(3):
            R_b[i, j] = R_a[i, 0] * T_me[0, j] + R_a[i, 1] * T_me[1, j] + R_a[i, 2] * T_me[2, j]
    for i in range(3):
        for j in range(3):
            T_me[i, j] = R_b[i, j]


@njit(cache=True, nogil=True)
def laser_between(k, i, pl, st, q_s, q_m):  # pragma: no cover - compiled
    """The acquisition at plant period ``i`` (1..n-1) of ``n`` after sample ``k``, the arms at joints ``q_s``, ``q_m`` (rad): frame k+1."""
    n_p = pl.cfg_i[6]
    f = i / n_p
    T_me, T_st, dist, plan = st.T_me, st.T_st, pl.dist, pl.p_me_plan
    fk_into(pl.m_consts, pl.m_jtype, q_m, T_me)
    for c in range(3):
        T_me[c, 3] += dist[k, c] + f * (dist[k + 1, c] - dist[k, c])
    turn_end(dist, k, f, T_me, st.R_a, st.R_b)
    fk_into(pl.s_consts, pl.s_jtype, q_s, T_st)
    j = k + 1
    Ts = st.acq_Ts[j]
    mul4_into(T_st, pl.mount, Ts)
    ai = st.counts[ACQUIRED]
    st.m_valid[j] = laser_frame(
        Ts, T_me[:3, 3], T_me[:3, :3], True, pl.cfg_f[1], pl.cfg_f[2], pl.noise[ai], pl.rot_noise[ai], pl.drop[ai], pl.fault[j],
        pl.laser_mode[j], st.laser_last, st.counts, st.m_pos[j], st.m_rot[j], st.R_a,
    )
    for c in range(3):
        st.acq_plan[j, c] = plan[k, c] + f * (plan[k + 1, c] - plan[k, c])
    # the orientation plan at the frame's instant: the fraction f of the rotation from sample k to k+1 (R_a, R_b, v3: scratch here)
    Rp, R_a, R_b, v = pl.R_me_plan, st.R_a, st.R_b, st.v3
    mul3t_into(Rp[k + 1], Rp[k], R_a)
    log_so3_into(R_a, v)
    exp_so3_into(f * v[0], f * v[1], f * v[2], R_b)
    mul3_into(R_b, Rp[k], st.acq_R[j])
    st.acq_off[j] = True


def laser_grid(rate_hz: float, period_s: float, plant_periods: int, every: int) -> tuple[int, bool]:
    """(the laser's period in plant periods, True if some acquisitions fall between controller samples).

    One plant period a sample: the control grid's ``every`` (today's rounding), on it.
    """
    if plant_periods <= 1:
        return every, False
    e = max(1, round(1.0 / (rate_hz * period_s / plant_periods)))
    return e, e % plant_periods != 0


__all__ = ["laser_between", "laser_grid", "turn_end"]

drop_stale(laser_between, __file__, ["coordination/frames.py", "coordination/sensor.py", "robot/_kin_kernels.py", "robot/_kin_fk.py",
                                     "robot/_kin_ik.py"])
