"""The 3D laser distance sensor on the slave's end (paper section 1.1).

It measures the position of the master's end relative to the sensor, in the
sensor frame, at its own update rate, with latency, Gaussian noise, random
dropouts and a maximum range.  Randomness comes from one seeded generator, so
the same seed gives the same measurements.

A frame that is not finite (a NaN or inf in its position or orientation) is
never delivered: it counts as dropped (``dropped``, and ``non_finite``), so
it never reaches the estimator or the controller.  Chosen frames can be
corrupted on purpose with :meth:`LaserSensor.set_frame_faults` (fault
injection; the closed loop takes the same faults).

One implementation of a frame: :func:`laser_frame`, a compiled kernel on
plain arrays, is what :meth:`LaserSensor.acquire` calls and what the closed
loop (:mod:`dualarm.sim.loop`) calls.  Around it the class keeps what is
Python's business: the seeded generator (its draws, in order, are the same
numbers the loop takes from :meth:`LaserSensor.draws`) and the delivery
queue.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numba import njit

from dualarm._jitcache import drop_stale
from dualarm.coordination.frames import exp_so3_into
from dualarm.errors import ConfigError

#: slots of a sensor's count array (int64): acquisitions, dropped (random and
#: non-finite), out of range, non-finite (of dropped); injected faults: frames
#: lost to a blackout, frames a frozen laser repeated
ACQUIRED, DROPPED, OUT_OF_RANGE, NON_FINITE, BLACKED_OUT, FROZEN = 0, 1, 2, 3, 4, 5
N_COUNTS = 6
#: a frame's fault mode (fault injection, by sample): none, blackout (nothing
#: delivered), freeze (the last delivered frame again, with a fresh timestamp)
MODE_NONE, MODE_BLACKOUT, MODE_FREEZE = 0, 1, 2
#: the last delivered frame, for a frozen laser: position (3), rotation (9, row-major), one if there is one
LAST_SIZE = 13


def frames_every(rate_hz: float, period_s: float) -> int:
    """The laser's frame period in control periods: ``1 / (rate_hz * period_s)`` rounded (Python's ``round``: an
    exact half to the even neighbour), at least 1.  ``rate_hz`` in Hz, ``period_s`` in s."""
    return max(1, round(1.0 / (rate_hz * period_s)))


@njit(cache=True, nogil=True)
def sensor_draws(rng, n, noise_std_m, rot_std_rad, p_drop, noise, rot, drop):  # pragma: no cover - compiled
    """The random numbers of ``n`` acquisitions from ``rng`` (a ``numpy.random.Generator``, advanced in place).

    Per acquisition, in this order: three standard normals times
    ``noise_std_m`` into ``noise[i]`` (m), three times ``rot_std_rad`` into
    ``rot[i]`` (rad), one uniform below ``p_drop`` into ``drop[i]``.  All
    are drawn every time, so the noise sequence does not depend on which
    samples drop out.  numba's Generator draws NumPy's streams: the same
    numbers as ``rng.normal(0, 1, 3)``, ``rng.normal(0, 1, 3)``,
    ``rng.random()`` called from Python, bit for bit (tested), a hundred
    times faster (2000 acquisitions: 0.5 ms instead of 30-60 ms).
    """
    for i in range(n):
        a = rng.normal(0.0, 1.0, 3)
        b = rng.normal(0.0, 1.0, 3)
        u = rng.random()
        for j in range(3):
            noise[i, j] = a[j] * noise_std_m
            rot[i, j] = b[j] * rot_std_rad
        drop[i] = u < p_drop


@njit(cache=True, nogil=True)
def laser_frame(Ts, p_w, R_w, with_rotation, max_range_m, rot_std_rad, noise, rot_noise, drop, fault, mode, last, counts,
                pos_out, rot_out, R_tmp):  # pragma: no cover - compiled
    """One acquisition: the target at ``p_w`` (orientation ``R_w``) seen from the sensor pose ``Ts`` (4x4), world, m.

    ``noise`` (3,) m and ``rot_noise`` (3,) rad are this acquisition's
    draws, ``drop`` its dropout, ``fault`` (3,) m an offset added after the
    noise (fault injection), ``mode`` the injected fault mode (MODE_NONE,
    MODE_BLACKOUT: nothing, MODE_FREEZE: the last delivered frame, kept in
    ``last`` (LAST_SIZE,), again).  Writes the measured position in the sensor
    frame to ``pos_out`` and, with ``with_rotation``, the relative
    orientation to ``rot_out`` (``R_tmp``: 3x3 scratch); counts into
    ``counts`` (see ACQUIRED ...).  Returns True when the frame is
    delivered: in range, not dropped, finite (a NaN or inf drops it).
    """
    counts[ACQUIRED] += 1
    if mode == MODE_BLACKOUT:
        counts[BLACKED_OUT] += 1
        return False
    if mode == MODE_FREEZE and last[12] != 0.0:
        counts[FROZEN] += 1
        for c in range(3):
            pos_out[c] = last[c]
        for i in range(3):
            for j in range(3):
                rot_out[i, j] = last[3 + 3 * i + j]
        return True
    v0, v1, v2 = p_w[0] - Ts[0, 3], p_w[1] - Ts[1, 3], p_w[2] - Ts[2, 3]
    r0 = Ts[0, 0] * v0 + Ts[1, 0] * v1 + Ts[2, 0] * v2
    r1 = Ts[0, 1] * v0 + Ts[1, 1] * v1 + Ts[2, 1] * v2
    r2 = Ts[0, 2] * v0 + Ts[1, 2] * v1 + Ts[2, 2] * v2
    if math.sqrt(r0 * r0 + r1 * r1 + r2 * r2) > max_range_m:
        counts[OUT_OF_RANGE] += 1
        return False
    if drop:
        counts[DROPPED] += 1
        return False
    pos_out[0] = r0 + noise[0] + fault[0]
    pos_out[1] = r1 + noise[1] + fault[1]
    pos_out[2] = r2 + noise[2] + fault[2]
    ok = math.isfinite(pos_out[0]) and math.isfinite(pos_out[1]) and math.isfinite(pos_out[2])
    if with_rotation:
        # R_rel = R_s^T R_target, then the orientation noise on the left
        for i in range(3):
            for j in range(3):
                rot_out[i, j] = Ts[0, i] * R_w[0, j] + Ts[1, i] * R_w[1, j] + Ts[2, i] * R_w[2, j]
        if rot_std_rad > 0.0:
            exp_so3_into(rot_noise[0], rot_noise[1], rot_noise[2], R_tmp)
            for j in range(3):  # rot_out = R_tmp @ rot_out, column by column (in place)
                a0, a1, a2 = rot_out[0, j], rot_out[1, j], rot_out[2, j]
                for i in range(3):
                    rot_out[i, j] = R_tmp[i, 0] * a0 + R_tmp[i, 1] * a1 + R_tmp[i, 2] * a2
        for i in range(3):
            for j in range(3):
                ok = ok and math.isfinite(rot_out[i, j])
    if not ok:  # never delivered
        counts[NON_FINITE] += 1
        counts[DROPPED] += 1
        return False
    for c in range(3):
        last[c] = pos_out[c]
    if with_rotation:
        for i in range(3):
            for j in range(3):
                last[3 + 3 * i + j] = rot_out[i, j]
    last[12] = 1.0
    return True


@dataclass(frozen=True)
class SensorConfig:
    """Laser sensor settings (SI units).

    rate_hz: update rate (Hz), at most the control rate.
    latency_s: time from acquisition to delivery (s), rounded to whole samples.
    noise_std_m: standard deviation of the position noise per axis (m).
    dropout_probability: chance that an acquisition delivers nothing.
    max_range_m: targets farther than this are not seen (m).
    mount: 4x4 pose of the sensor frame in the slave tool frame (m).
    orientation_noise_std_rad: standard deviation of the relative orientation
        noise, a random rotation vector per measurement (rad per axis).
    """

    rate_hz: float = 1000.0
    latency_s: float = 0.0
    noise_std_m: float = 0.0
    dropout_probability: float = 0.0
    max_range_m: float = 1.0
    mount: tuple = tuple(map(tuple, np.eye(4)))
    orientation_noise_std_rad: float = 0.0

    @property
    def ideal(self) -> bool:
        return (
            self.latency_s == 0
            and self.noise_std_m == 0
            and self.dropout_probability == 0
            and self.orientation_noise_std_rad == 0
        )


@dataclass(frozen=True)
class Measurement:
    """One delivered measurement: acquired at sample ``acquired_k``."""

    acquired_k: int
    position_m: np.ndarray  # master end in the sensor frame (m)
    rotation: np.ndarray | None = None  # master end orientation in the sensor frame (3x3)


class LaserSensor:
    """Simulated laser distance sensor; see :class:`SensorConfig`."""

    def __init__(self, config: SensorConfig, period_s: float, seed: int = 0):
        if config.rate_hz <= 0 or config.rate_hz > 1.0 / period_s * (1 + 1e-9):
            raise ConfigError(f"must be in (0, {1.0 / period_s:g}] Hz (the control rate), got {config.rate_hz}", "sensor.rate_hz")
        if config.latency_s < 0:
            raise ConfigError(f"must be >= 0, got {config.latency_s}", "sensor.latency_s")
        if config.noise_std_m < 0:
            raise ConfigError(f"must be >= 0, got {config.noise_std_m}", "sensor.noise_std_m")
        if not 0 <= config.dropout_probability < 1:
            raise ConfigError(f"must be in [0, 1), got {config.dropout_probability}", "sensor.dropout_probability")
        if config.orientation_noise_std_rad < 0:
            raise ConfigError(f"must be >= 0, got {config.orientation_noise_std_rad}", "sensor.orientation_noise_std_rad")
        if config.max_range_m <= 0:
            raise ConfigError(f"must be > 0, got {config.max_range_m}", "sensor.max_range_m")
        self.config = config
        self.period_s = period_s
        self.every = frames_every(config.rate_hz, period_s)
        self.latency_samples = int(round(config.latency_s / period_s))
        self.mount = np.asarray(config.mount, dtype=float)
        self.seed = seed
        self._faults: dict[int, np.ndarray] = {}  # sample -> position offset (m), see set_frame_faults
        self._modes: dict[int, int] = {}  # sample -> MODE_BLACKOUT or MODE_FREEZE, see set_frame_modes
        self.reset()

    def reset(self) -> None:
        """Back to the first acquisition: the generator re-seeded, queue and counts cleared (the frame faults stay)."""
        self._rng = np.random.default_rng(self.seed)
        self._queue: deque[tuple[int, Measurement]] = deque()
        self._counts = np.zeros(N_COUNTS, dtype=np.int64)
        self._last = np.zeros(LAST_SIZE)

    @property
    def counts(self) -> np.ndarray:
        """The count array itself (int64: ACQUIRED, DROPPED, OUT_OF_RANGE, NON_FINITE), as :func:`laser_frame` updates it."""
        return self._counts

    @property
    def acquired(self) -> int:
        """Acquisitions so far."""
        return int(self._counts[ACQUIRED])

    @property
    def dropped(self) -> int:
        """Acquisitions that delivered nothing: random dropouts and non-finite frames."""
        return int(self._counts[DROPPED])

    @property
    def out_of_range(self) -> int:
        """Acquisitions that did not see the target (farther than ``max_range_m``)."""
        return int(self._counts[OUT_OF_RANGE])

    @property
    def non_finite(self) -> int:
        """Of :attr:`dropped`: frames with a NaN or inf."""
        return int(self._counts[NON_FINITE])

    @property
    def blacked_out(self) -> int:
        """Acquisitions lost to an injected blackout."""
        return int(self._counts[BLACKED_OUT])

    @property
    def frozen(self) -> int:
        """Acquisitions an injected freeze answered with the last frame again."""
        return int(self._counts[FROZEN])

    @property
    def last_frame(self) -> np.ndarray:
        """The last delivered frame as :func:`laser_frame` keeps it (LAST_SIZE,): position, rotation, flag."""
        return self._last

    def set_frame_modes(self, modes) -> None:
        """Blackouts and freezes by sample, for fault injection: ``{k: "blackout" | "freeze"}``; ``None`` removes them."""
        names = {"blackout": MODE_BLACKOUT, "freeze": MODE_FREEZE}
        out = {}
        for k, v in dict(modes or {}).items():
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
                raise ConfigError(f"sample must be an integer >= 0, got {k!r}", "frame_modes")
            if v not in names:
                raise ConfigError(f"sample {k}: mode must be 'blackout' or 'freeze', got {v!r}", "frame_modes")
            out[int(k)] = names[v]
        self._modes = out

    def frame_modes(self, n: int) -> np.ndarray:
        """The frame modes as an (n,) int64 array by sample (MODE_NONE where none), for the closed loop."""
        m = np.zeros(n, dtype=np.int64)
        for k, v in self._modes.items():
            if k < n:
                m[k] = v
        return m

    def set_frame_faults(self, faults) -> None:
        """Corrupt chosen frames, for fault injection: ``{k: (dx, dy, dz)}`` in m.

        The offset is added to the position acquired at sample ``k`` (after
        the noise); a NaN or inf in it makes a non-finite frame, which the
        sensor drops.  ``None`` or ``{}`` removes all faults.  Frames that
        are not acquired (off the sensor's rate, out of range, randomly
        dropped) are not affected.  Kept across :meth:`reset`.
        """
        out = {}
        for k, v in dict(faults or {}).items():
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
                raise ConfigError(f"sample must be an integer >= 0, got {k!r}", "frame_faults")
            off = np.asarray(v, dtype=float)
            if off.shape != (3,):
                raise ConfigError(f"sample {k}: offset must have 3 values (m), got shape {off.shape}", "frame_faults")
            out[int(k)] = off.copy()
        self._faults = out

    def frame_fault_offsets(self, n: int) -> np.ndarray:
        """The frame faults as an (n, 3) array of offsets (m) by sample, zeros where none (for the closed loop)."""
        off = np.zeros((n, 3))
        for k, v in self._faults.items():
            if k < n:
                off[k] = v
        return off

    def _draw(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """The random numbers of one acquisition: position noise (m), orientation noise (rad), dropout (see :func:`sensor_draws`)."""
        cfg = self.config
        noise, rot, drop = np.empty((1, 3)), np.empty((1, 3)), np.empty(1, dtype=np.bool_)
        sensor_draws(self._rng, 1, float(cfg.noise_std_m), float(cfg.orientation_noise_std_rad), float(cfg.dropout_probability),
                     noise, rot, drop)
        return noise[0], rot[0], bool(drop[0])

    def draws(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The random numbers of the next ``n`` acquisitions, as :meth:`acquire` would draw them.

        Returns position noise (n, 3) m, orientation noise (n, 3) rad and
        dropouts (n,) bool; for a sensor without noise or dropouts, zeros
        and False without touching the generator (its draws would not
        matter).  The closed loop takes its randomness from here.
        """
        cfg = self.config
        if cfg.noise_std_m == 0 and cfg.orientation_noise_std_rad == 0 and cfg.dropout_probability == 0:
            return np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, dtype=bool)
        noise, rot, drop = np.empty((n, 3)), np.empty((n, 3)), np.empty(n, dtype=np.bool_)
        sensor_draws(self._rng, n, float(cfg.noise_std_m), float(cfg.orientation_noise_std_rad), float(cfg.dropout_probability),
                     noise, rot, drop)
        return noise, rot, drop

    def acquire(self, k: int, T_w_sensor, p_w_target, R_w_target=None) -> None:
        """At sample ``k``, look at the target (master end) from the sensor pose, both in the world.

        ``R_w_target`` (3x3), when given, is the target's orientation: the
        measurement then also carries the relative orientation (with noise).
        """
        if k % self.every:
            return
        cfg = self.config
        noise, rot_noise, drop = self._draw()
        with_rot = R_w_target is not None
        R_w = np.ascontiguousarray(R_w_target, dtype=float) if with_rot else np.eye(3)
        fault = self._faults.get(k)
        pos, rot = np.empty(3), np.empty((3, 3))
        ok = laser_frame(
            np.ascontiguousarray(T_w_sensor, dtype=float), np.ascontiguousarray(p_w_target, dtype=float), R_w, with_rot,
            float(cfg.max_range_m), float(cfg.orientation_noise_std_rad), noise, rot_noise, bool(drop),
            np.zeros(3) if fault is None else fault, self._modes.get(k, MODE_NONE), self._last, self._counts, pos, rot,
            np.empty((3, 3)),
        )
        if ok:
            self._queue.append((k + self.latency_samples, Measurement(k, pos, rot if with_rot else None)))

    def poll(self, k: int) -> Measurement | None:
        """The newest measurement delivered by sample ``k`` (older ones are discarded), or None."""
        newest = None
        q = self._queue
        while q and q[0][0] <= k:
            newest = q.popleft()[1]
        return newest


__all__ = ["LaserSensor", "MODE_BLACKOUT", "MODE_FREEZE", "MODE_NONE", "Measurement", "SensorConfig", "frames_every", "laser_frame",
           "sensor_draws"]

# the kernels above call frames' kernels: a change there must recompile them
drop_stale(laser_frame, __file__, ["coordination/frames.py"])
