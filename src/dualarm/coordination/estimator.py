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

With ``kind = "kalman"`` (the scenarios' default) a bank of Kalman filters
(drift plus vibration, its frequency found by multiple-model adaptive
estimation, :mod:`dualarm.coordination.kalman`) replaces the polynomial: each
measurement is used at the sample it was acquired, the mixture is predicted to
now and over the horizon once per measurement, shrunk toward the plan where it
is too uncertain, and :func:`deviation_at_into` reads that trajectory;
:meth:`MasterEndEstimator.prediction_std` gives its uncertainty.  ``"hold"``
keeps the last deviation, ``"polynomial"`` is the tracker above.

One implementation: :func:`estimator_step` and :func:`deviation_at_into`,
compiled kernels on a flat state array (layout below), are what
:class:`MasterEndEstimator` calls and what the closed loop
(:mod:`dualarm.sim.loop`) calls.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dualarm._jitcache import drop_stale
from dualarm.coordination import kalman as kb
from dualarm.coordination.frames import log_so3_of, mul3_into
from dualarm.coordination.kalman_orientation import (
    _rot_now,
    _rot_offsets,
    orientation_rows_into,
)
from dualarm.coordination.sensor import Measurement, frames_every

#: the state array (float64): deviation (m), its rate (m/s) and acceleration
#: (m/s^2) now; the tracker's deviation, rate, acceleration at its last
#: acquisition; whether it has one and that acquisition's sample; updates,
#: age (samples), refused measurements; the orientation deviation (3x3, row-major);
#: then whether a Kalman bank follows (kalman.KB; the bank's block after it, see kalman.block_offsets)
DEV, RATE, ACC, F_D, F_V, F_A = 0, 3, 6, 9, 12, 15
HAS_FILT, F_J, UPDATES, AGE, REJECTED, DEV_R = 18, 19, 20, 21, 22, 23
STATE_SIZE = 33
#: the settings array (float64): compensate latency (0/1), filter on (0/1), order (1/2), filter_hz, period_s;
#: with a Kalman bank its settings follow (kalman.bank_settings)
SETTINGS_SIZE = 5
#: the estimators a scenario can choose (``sensor.estimator``)
KINDS = ("kalman", "polynomial", "hold")


def estimator_state() -> np.ndarray:
    """A fresh state: no deviation, identity orientation deviation, no tracker."""
    st = np.zeros(STATE_SIZE)
    st[DEV_R : DEV_R + 9] = np.eye(3).reshape(9)
    return st


@njit(cache=True, nogil=True)
def _carry(st, T, k):  # pragma: no cover - compiled
    """Deviation, rate and acceleration at sample k from the tracker's state."""
    tau = (k - st[F_J]) * T
    for c in range(3):
        st[DEV + c] = st[F_D + c] + st[F_V + c] * tau + 0.5 * st[F_A + c] * tau * tau
        st[RATE + c] = st[F_V + c] + st[F_A + c] * tau
        st[ACC + c] = st[F_A + c]


@njit(cache=True, nogil=True)
def _track(st, cfg, j, d):  # pragma: no cover - compiled
    """Fading-memory polynomial tracker update with the deviation d (3-tuple, m) of a measurement acquired at sample j."""
    if st[HAS_FILT] == 0.0:
        st[HAS_FILT] = 1.0
        st[F_J] = j
        for c in range(3):
            st[F_D + c] = d[c]
            st[F_V + c] = 0.0
            st[F_A + c] = 0.0
        return
    T = cfg[4]
    dt = max(j - st[F_J], 1.0) * T
    # discount per update so that the tracker's bandwidth is about filter_hz
    th = math.exp(-2.0 * math.pi * cfg[3] * dt)
    order = int(cfg[2])
    for c in range(3):
        d_pred = st[F_D + c] + st[F_V + c] * dt + 0.5 * st[F_A + c] * dt * dt
        v_pred = st[F_V + c] + st[F_A + c] * dt
        r = d[c] - d_pred
        if order == 1:
            alpha, beta = 1.0 - th**2, (1.0 - th) ** 2
            st[F_D + c] = d_pred + alpha * r
            st[F_V + c] = v_pred + (beta / dt) * r
            st[F_A + c] = 0.0
        else:
            alpha = 1.0 - th**3
            beta = 1.5 * (1.0 - th) ** 2 * (1.0 + th)
            gamma = 0.5 * (1.0 - th) ** 3
            st[F_D + c] = d_pred + alpha * r
            st[F_V + c] = v_pred + (beta / dt) * r
            st[F_A + c] = st[F_A + c] + (2.0 * gamma / dt**2) * r
    st[F_J] = j


@njit(cache=True, nogil=True)
def _bank_now(st):  # pragma: no cover - compiled
    """Deviation and rate now from the bank's trajectory (no acceleration)."""
    T = st[kb.KB + kb.K_T]
    kb.traj_at(st, 0.0, st, DEV)
    kb.traj_at(st, T, st, RATE)
    for c in range(3):
        st[RATE + c] = (st[RATE + c] - st[DEV + c]) / T
        st[ACC + c] = 0.0


@njit(cache=True, nogil=True)
def estimator_step(st, cfg, k, delivered, j_acq, pos, rot, has_rot, Ts, p_plan, R_plan, has_R_plan, R_tmp):  # pragma: no cover - compiled
    """Sample ``k``: fold in a delivered measurement (if ``delivered``) and carry the estimate to now.

    ``st`` the state, ``cfg`` the settings (see STATE_SIZE, SETTINGS_SIZE).
    The measurement was acquired at ``j_acq``: master end ``pos`` (3,) m in
    the sensor frame and, with ``has_rot``, its orientation ``rot`` (3x3)
    there.  ``Ts`` (4x4) is the sensor pose and ``p_plan`` (3,) (and, with
    ``has_R_plan``, ``R_plan`` (3x3)) the master end's plan, all in the world
    at the sample the measurement is combined with (``j_acq`` when
    compensating latency, else ``k``).  ``R_tmp``: 3x3 scratch.  A
    measurement with a NaN or inf is refused (``REJECTED``) and the sample
    goes on as one without.  Returns True when the measurement was used.
    """
    if delivered:
        for c in range(3):
            delivered = delivered and math.isfinite(pos[c])
            if has_rot:
                for i in range(3):
                    delivered = delivered and math.isfinite(rot[c, i])
        if not delivered:
            st[REJECTED] += 1.0
    bank = st[kb.KB] != 0.0
    so, sc = _rot_offsets(st, cfg)
    if bank:
        st[kb.KB + kb.K_NOW] = k
    sr, cr = st[so:], cfg[sc:]  # (the whole arrays when there is no orientation bank: then unused)
    if so > 0:
        sr[kb.KB + kb.K_NOW] = k
    if not delivered:
        st[AGE] += 1.0
        if bank:
            if st[kb.KB + kb.K_HAS] != 0.0:
                # past the trajectory's end before the next measurement (dropouts): predict again from now
                if k + cfg[kb.C0 + kb.C_H] > st[kb.KB + kb.K_BASE] + cfg[kb.C0 + kb.C_L] - 1:
                    kb.bank_fill(st, cfg, k)
                _bank_now(st)
            if so > 0 and sr[kb.KB + kb.K_HAS] != 0.0:  # the orientation's bank likewise
                if k + cr[kb.C0 + kb.C_H] > sr[kb.KB + kb.K_BASE] + cr[kb.C0 + kb.C_L] - 1:
                    kb.bank_fill(sr, cr, k)
                _rot_now(st, sr, R_tmp)
        elif st[HAS_FILT] != 0.0:
            _carry(st, cfg[4], k)
        return False
    d = (
        Ts[0, 0] * pos[0] + Ts[0, 1] * pos[1] + Ts[0, 2] * pos[2] + Ts[0, 3] - p_plan[0],
        Ts[1, 0] * pos[0] + Ts[1, 1] * pos[1] + Ts[1, 2] * pos[2] + Ts[1, 3] - p_plan[1],
        Ts[2, 0] * pos[0] + Ts[2, 1] * pos[1] + Ts[2, 2] * pos[2] + Ts[2, 3] - p_plan[2],
    )
    if bank:
        jt = j_acq if cfg[0] != 0.0 else k
        kb.bank_update(st, cfg, jt, d)
        # from the acquisition (the supervisor's gate asks for the forecast there) if the horizon still fits, else from now
        kb.bank_fill(st, cfg, jt if k - jt + cfg[kb.C0 + kb.C_H] <= cfg[kb.C0 + kb.C_L] - 1 else k)
        _bank_now(st)
    elif cfg[1] == 0.0:
        for c in range(3):
            st[DEV + c] = d[c]
    else:
        _track(st, cfg, j_acq, d)
        _carry(st, cfg[4], k)
    if has_rot and has_R_plan:
        # orientation deviation: (R_s(j) R_rel) R_me_plan(j)^T
        mul3_into(Ts[:3, :3], rot, R_tmp)
        for i in range(3):  # st's DEV_R block = R_tmp @ R_plan^T, row-major
            for j in range(3):
                acc = 0.0
                for m in range(3):
                    acc += R_tmp[i, m] * R_plan[j, m]
                st[DEV_R + 3 * i + j] = acc
        if so > 0:  # the orientation's bank: its rotation vector measured at the acquisition, the forecast to now
            rv = log_so3_of(st[DEV_R], st[DEV_R + 1], st[DEV_R + 2], st[DEV_R + 3], st[DEV_R + 4], st[DEV_R + 5],
                            st[DEV_R + 6], st[DEV_R + 7], st[DEV_R + 8])
            jt = j_acq if cfg[0] != 0.0 else k
            kb.bank_update(sr, cr, jt, rv)
            kb.bank_fill(sr, cr, jt if k - jt + cr[kb.C0 + kb.C_H] <= cr[kb.C0 + kb.C_L] - 1 else k)
            _rot_now(st, sr, R_tmp)
    st[AGE] = k - j_acq
    st[UPDATES] += 1.0
    return True


@njit(cache=True, nogil=True)
def deviation_at_into(st, h, out, o):  # pragma: no cover - compiled
    """out[o:o+3] = the deviation (m) ``h`` seconds after the current sample: the bank's trajectory, or the tracker's polynomial."""
    if st[kb.KB] != 0.0:
        kb.traj_at(st, h, out, o)
        return
    for c in range(3):
        out[o + c] = st[DEV + c] + st[RATE + c] * h + 0.5 * st[ACC + c] * h * h


@njit(cache=True, nogil=True)
def _deviation_at_many(st, hs, out):  # pragma: no cover - compiled
    for i in range(hs.shape[0]):
        deviation_at_into(st, hs[i], out[i], 0)


class MasterEndEstimator:
    """Estimate of the master end's deviation from its plan (world frame).

    ``deviation_m`` (3,) is the position deviation (m); ``deviation_R`` (3x3)
    the orientation deviation, a rotation applied on the left of the planned
    orientation (identity when the sensor reports no orientation).  The
    state lives in one array (see ``DEV`` ...), the kernels do the work.

    ``kind``: "hold" (the last deviation), "polynomial" (the fading-memory
    tracker of bandwidth ``filter_hz``) or "kalman" (the bank of
    :mod:`dualarm.coordination.kalman`); None: "polynomial" if ``filter_hz``
    else "hold".  The bank's measurement model is ``noise_std_m`` (m) at one
    measurement per ``measure_every`` samples; ``drift_psd`` (m^2/s^3) and
    ``vibration_psd`` (m^2/s) its process noise, ``models`` frequencies
    log-spaced over ``band_hz``; it predicts from each acquisition over
    ``latency_samples`` and ``horizon_samples``.  With ``orientation`` a second
    bank of the same models runs on the orientation deviation's rotation
    vector (measurement noise ``rot_noise_std_rad``, the process noise and
    start-up sizes above read in degrees for millimetres;
    :mod:`dualarm.coordination.kalman_orientation`): :attr:`deviation_R` is
    then its forecast to now, :meth:`orientation_forecast` over the horizon;
    without it (and for "hold" and "polynomial") the orientation is held.
    """

    def __init__(self, compensate_latency: bool = True, filter_hz: float | None = None, period_s: float = 1e-3, order: int = 1,
                 *, kind: str | None = None, noise_std_m: float = 0.0, horizon_samples: int = 50, measure_every: int = 1,
                 drift_psd: float = 1e-9, vibration_psd: float = 2e-9, band_hz=(0.5, 12.0), models: int = 32,
                 shrink: bool = True, latency_samples: int = 0, orientation: bool = False, rot_noise_std_rad: float = 0.0):
        if order not in (1, 2):
            raise ValueError("order must be 1 or 2")
        kind = kind if kind is not None else ("polynomial" if filter_hz else "hold")
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        if kind == "polynomial" and not filter_hz:
            raise ValueError("kind 'polynomial' needs filter_hz > 0")
        if kind != "polynomial" and filter_hz:
            raise ValueError(f"filter_hz is for kind 'polynomial' only, not {kind!r}")
        if kind == "kalman" and not (0 < band_hz[0] < band_hz[1] and models >= 1 and horizon_samples >= 1):
            raise ValueError("the bank needs 0 < band_hz[0] < band_hz[1], models >= 1 and horizon_samples >= 1")
        self.kind = kind
        self.compensate_latency = compensate_latency
        self.filter_hz = filter_hz
        self.order = order
        self.period_s = period_s
        self.freqs_hz = np.geomspace(band_hz[0], band_hz[1], models) if models > 1 else np.array([float(band_hz[0])])
        self._bank = kb.bank_settings(self.freqs_hz, noise_std_m, drift_psd, vibration_psd, horizon_samples,
                                      max(int(measure_every), 1), shrink, latency=latency_samples) if kind == "kalman" else None
        # the orientation's bank: the same models on the rotation vector (rad), its process noise and start-up sizes the
        # position's read in degrees for millimetres (u = (pi / 180) / 1e-3 rad per m)
        u = math.radians(1.0) / 1e-3
        self._bank_r = kb.bank_settings(self.freqs_hz, rot_noise_std_rad, drift_psd * u * u, vibration_psd * u * u, horizon_samples,
                                        max(int(measure_every), 1), shrink, p0=(1e-6 * u * u,) * 3, latency=latency_samples,
                                        amp_skip_m=kb.AMP_SKIP * u) if kind == "kalman" and orientation else None
        self.orientation = self._bank_r is not None
        self.reset()

    @classmethod
    def from_spec(cls, sensor, period_s: float, horizon_samples: int) -> "MasterEndEstimator":
        """The estimator a scenario's ``[sensor]`` (:class:`~dualarm.task.scenario.SensorSpec`) asks for."""
        kind = sensor.estimator
        every = frames_every(sensor.rate_hz, period_s)
        return cls(sensor.compensate_latency, sensor.deviation_filter_hz if kind == "polynomial" else None, period_s,
                   sensor.deviation_filter_order, kind=kind, noise_std_m=sensor.noise_std_mm * 1e-3,
                   horizon_samples=horizon_samples, measure_every=every, drift_psd=sensor.kalman_drift_psd_mm2_s3 * 1e-6,
                   vibration_psd=sensor.kalman_vibration_psd_mm2_s * 1e-6, band_hz=tuple(sensor.kalman_band_hz),
                   models=sensor.kalman_models, shrink=sensor.kalman_shrink,
                   latency_samples=int(round(sensor.latency_ms * 1e-3 / period_s)), orientation=sensor.kalman_orientation,
                   rot_noise_std_rad=math.radians(sensor.orientation_noise_std_deg))

    @property
    def settings(self) -> np.ndarray:
        """The kernels' settings array: [compensate, filter on, order, filter_hz, period_s] (+ the bank's, see kalman.bank_settings)."""
        fh = self.filter_hz
        head = np.array([1.0 if self.compensate_latency else 0.0, 0.0 if fh is None else 1.0, float(self.order),
                         0.0 if fh is None else float(fh), float(self.period_s)])
        if self._bank is None:
            return head
        return np.concatenate([head, self._bank] + ([head, self._bank_r] if self._bank_r is not None else []))

    def reset(self, deviation_m=None) -> None:
        st = estimator_state()
        if self._bank is not None:
            st = kb.bank_state(st, len(self.freqs_hz), int(self._bank[kb.C_L]), self.period_s)
            if self._bank_r is not None:  # the orientation's bank after it (its own head unused but for the block's flag)
                st = np.concatenate([st, kb.bank_state(np.zeros(0), len(self.freqs_hz), int(self._bank[kb.C_L]), self.period_s)])
        self._st = st
        if deviation_m is not None:
            self._st[DEV : DEV + 3] = np.asarray(deviation_m, dtype=float).reshape(3)
        self._cfg = self.settings

    @property
    def state(self) -> np.ndarray:
        """The state array itself (layout DEV ... DEV_R), as :func:`estimator_step` updates it."""
        return self._st

    @property
    def deviation_m(self) -> np.ndarray:
        """The position deviation (m) at the current sample, (3,)."""
        return self._st[DEV : DEV + 3].copy()

    @property
    def rate_m_s(self) -> np.ndarray:
        """Estimated rate of the position deviation (m/s) at the current sample, (3,)."""
        return self._st[RATE : RATE + 3].copy()

    @property
    def accel_m_s2(self) -> np.ndarray:
        """Estimated acceleration of the position deviation (m/s^2) at the current sample, (3,)."""
        return self._st[ACC : ACC + 3].copy()

    @property
    def deviation_R(self) -> np.ndarray:
        """The orientation deviation (3x3), applied on the left of the planned orientation."""
        return self._st[DEV_R : DEV_R + 9].reshape(3, 3).copy()

    @property
    def age_samples(self) -> int:
        """Samples since the acquisition of the last measurement used."""
        return int(self._st[AGE])

    @property
    def updates(self) -> int:
        """Measurements folded in."""
        return int(self._st[UPDATES])

    @property
    def rejected(self) -> int:
        """Measurements refused because they were not finite (NaN or inf): treated as no measurement."""
        return int(self._st[REJECTED])

    def deviation_at(self, horizon_s: np.ndarray) -> np.ndarray:
        """Deviation (m) at the current sample plus ``horizon_s`` (n,) seconds: (n, 3), along the tracker's polynomial."""
        h = np.ascontiguousarray(horizon_s, dtype=float).reshape(-1)
        out = np.empty((h.size, 3))
        _deviation_at_many(self._st, h, out)
        return out

    def prediction_std(self, horizon_s) -> np.ndarray:
        """Standard deviation (m) of the bank's predicted deviation at the current sample plus ``horizon_s`` (n,) s: (n, 3).

        The mixture's (before shrinking toward the plan): each model's
        predicted variance plus the spread of the models' means.  Infinite
        before the first measurement; zeros for "hold" and "polynomial",
        which carry no uncertainty.
        """
        h = np.asarray(horizon_s, dtype=float).reshape(-1)
        out = np.zeros((h.size, 3))
        if self._bank is None:
            return out
        st = self._st
        if st[kb.KB + kb.K_HAS] == 0.0:
            out[:] = np.inf
            return out
        T = self.period_s
        tau0 = (st[kb.KB + kb.K_NOW] - st[kb.KB + kb.K_J]) * T
        for i, hi in enumerate(h):
            for c in range(3):
                out[i, c] = math.sqrt(kb.mixture_at(st, self._cfg, tau0 + hi, c)[1])
        return out

    def forecast(self, horizon_s) -> np.ndarray:
        """The bank's mixture mean (m), not shrunk, at the current sample plus ``horizon_s`` (n,) s: (n, 3); else :meth:`deviation_at`."""
        h = np.asarray(horizon_s, dtype=float).reshape(-1)
        if self._bank is None or self._st[kb.KB + kb.K_HAS] == 0.0:
            return self.deviation_at(h)
        st = self._st
        tau0 = (st[kb.KB + kb.K_NOW] - st[kb.KB + kb.K_J]) * self.period_s
        return np.array([[kb.mixture_at(st, self._cfg, tau0 + hi, c)[0] for c in range(3)] for hi in h]).reshape(h.size, 3)

    def _rot_block(self):
        so = int(self._st[kb.KB + kb.K_TB]) + 3 * int(self._bank[kb.C_L])
        return self._st[so:], self._cfg[kb.C0 + kb.C_OMEGA + len(self.freqs_hz):]

    def orientation_forecast(self, horizon_s) -> np.ndarray:
        """The orientation's bank: the deviation's rotation vector (rad, world) at the current sample plus ``horizon_s`` (n,) s,
        (n, 3): its trajectory (shrunk toward the plan), of which the loop uses the first row; None without that bank."""
        if not self.orientation:
            return None
        sr, _ = self._rot_block()
        h = np.asarray(horizon_s, dtype=float).reshape(-1)
        out = np.empty((h.size, 3))
        _deviation_at_many(sr, h, out)
        return out

    def orientation_prediction_std(self, horizon_s) -> np.ndarray:
        """The orientation's bank: standard deviation (rad) of its forecast (before shrinking), as :meth:`prediction_std`."""
        if not self.orientation:
            return None
        sr, cr = self._rot_block()
        h = np.asarray(horizon_s, dtype=float).reshape(-1)
        if sr[kb.KB + kb.K_HAS] == 0.0:
            return np.full((h.size, 3), np.inf)
        tau0 = (sr[kb.KB + kb.K_NOW] - sr[kb.KB + kb.K_J]) * self.period_s
        return np.array([[math.sqrt(kb.mixture_at(sr, cr, tau0 + hi, c)[1]) for c in range(3)] for hi in h]).reshape(h.size, 3)

    @property
    def model_weights(self) -> np.ndarray:
        """The bank's model weights per axis (3, models + kalman.NP), each row summing to 1.

        Columns 0 .. models - 1: the one-oscillator models (frequencies
        :attr:`freqs_hz`); then the two-oscillator models (:attr:`pair_hz`),
        zero while they are not in the set.
        """
        if self._bank is None:
            raise AttributeError("model_weights: only the 'kalman' estimator has a bank")
        M = len(self.freqs_hz)
        pb, _, wb, _, _, _ = kb.block_offsets(M, int(self._bank[kb.C_L]))
        MT = M + kb.NP
        act = self._st[pb + kb.MACT : pb + kb.MSZ * MT : kb.MSZ] != 0.0
        w = np.exp(self._st[wb : wb + 3 * MT].reshape(3, MT)) * act
        return w / w.sum(axis=1, keepdims=True)

    @property
    def pair_hz(self) -> np.ndarray | None:
        """The two-oscillator models' frequencies (Hz), (NP, 2); None while they are not in the set."""
        if self._bank is None or self._st[kb.KB + kb.K_ON] == 0.0:
            return None
        M = len(self.freqs_hz)
        pb = kb.block_offsets(M, int(self._bank[kb.C_L]))[0]
        o = pb + kb.MSZ * (M + np.arange(kb.NP))
        return np.c_[self._st[o + kb.MW], self._st[o + kb.MW + 1]] / (2 * math.pi)

    def update(self, k: int, meas: Measurement | None, T_w_sensor_at, p_w_me_plan_at, R_w_me_plan_at=None) -> np.ndarray:
        """Fold in a delivered measurement (if any) and return the current position deviation estimate (m).

        ``T_w_sensor_at(j)`` gives the sensor pose in the world at sample j
        from the slave's recorded joint states; ``p_w_me_plan_at(j)`` (and
        ``R_w_me_plan_at(j)``) the master end's planned position (and
        orientation) at sample j.  A measurement with a NaN or inf is refused
        (counted in :attr:`rejected`) and the sample goes on as one without a
        measurement: the estimate never turns non-finite.
        """
        c = np.ascontiguousarray
        if meas is None:
            z3, z33 = np.zeros(3), np.zeros((3, 3))
            estimator_step(self._st, self._cfg, k, False, 0, z3, z33, False, np.eye(4), z3, z33, False, np.empty((3, 3)))
            return self.deviation_m
        j = meas.acquired_k if self.compensate_latency else k
        has_rot = meas.rotation is not None
        has_R = has_rot and R_w_me_plan_at is not None
        estimator_step(
            self._st, self._cfg, k, True, meas.acquired_k, c(meas.position_m, dtype=float),
            c(meas.rotation, dtype=float) if has_rot else np.zeros((3, 3)), has_rot,
            c(T_w_sensor_at(j), dtype=float), c(p_w_me_plan_at(j), dtype=float),
            c(R_w_me_plan_at(j), dtype=float) if has_R else np.eye(3), has_R, np.empty((3, 3)),
        )
        return self.deviation_m


__all__ = ["MasterEndEstimator", "deviation_at_into", "estimator_state", "estimator_step", "orientation_rows_into"]

# the kernels above call frames' kernels: a change there must recompile them
drop_stale(estimator_step, __file__, ["coordination/frames.py", "coordination/kalman.py", "coordination/kalman_model.py", "coordination/kalman_orientation.py",
                                      "coordination/sensor.py"])
