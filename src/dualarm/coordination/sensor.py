"""The 3D laser distance sensor on the slave's end (paper section 1.1).

It measures the position of the master's end relative to the sensor, in the
sensor frame, at its own update rate, with latency, Gaussian noise, random
dropouts and a maximum range.  Randomness comes from one seeded generator, so
the same seed gives the same measurements.

A frame that is not finite (a NaN or inf in its position or orientation) is
never delivered: it counts as dropped (``dropped``, and ``non_finite``), so
it never reaches the estimator or the controller.  Chosen frames can be
corrupted on purpose with :meth:`LaserSensor.set_frame_faults` (fault
injection; the compiled closed loop takes the same faults).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from dualarm.coordination.frames import exp_so3
from dualarm.errors import ConfigError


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
        self.every = max(1, int(round(1.0 / (config.rate_hz * period_s))))
        self.latency_samples = int(round(config.latency_s / period_s))
        self.mount = np.asarray(config.mount, dtype=float)
        self.seed = seed
        self._faults: dict[int, np.ndarray] = {}  # sample -> position offset (m), see set_frame_faults
        self.reset()

    def reset(self) -> None:
        """Back to the first acquisition: the generator re-seeded, queue and counts cleared (the frame faults stay)."""
        self._rng = np.random.default_rng(self.seed)
        self._queue: deque[tuple[int, Measurement]] = deque()
        self.acquired = 0
        #: acquisitions that delivered nothing: random dropouts and non-finite frames
        self.dropped = 0
        self.out_of_range = 0
        #: of ``dropped``: frames with a NaN or inf
        self.non_finite = 0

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
        """The frame faults as an (n, 3) array of offsets (m) by sample, zeros where none (for the compiled loop)."""
        off = np.zeros((n, 3))
        for k, v in self._faults.items():
            if k < n:
                off[k] = v
        return off

    def _draw(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """The random numbers of one acquisition: position noise (m), orientation noise (rad), dropout.

        All three are drawn every time, so the noise sequence does not depend
        on which samples drop out.
        """
        cfg = self.config
        noise = self._rng.normal(0.0, 1.0, 3) * cfg.noise_std_m
        rot_noise = self._rng.normal(0.0, 1.0, 3) * cfg.orientation_noise_std_rad
        drop = self._rng.random() < cfg.dropout_probability
        return noise, rot_noise, drop

    def draws(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The random numbers of the next ``n`` acquisitions, as :meth:`acquire` would draw them.

        Returns position noise (n, 3) m, orientation noise (n, 3) rad and
        dropouts (n,) bool; for a sensor without noise or dropouts, zeros
        and False without touching the generator (its draws would not
        matter).  The compiled closed loop takes its randomness from here.
        """
        cfg = self.config
        if cfg.noise_std_m == 0 and cfg.orientation_noise_std_rad == 0 and cfg.dropout_probability == 0:
            return np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, dtype=bool)
        noise, rot, drop = np.empty((n, 3)), np.empty((n, 3)), np.empty(n, dtype=bool)
        for i in range(n):
            noise[i], rot[i], drop[i] = self._draw()
        return noise, rot, drop

    def acquire(self, k: int, T_w_sensor, p_w_target, R_w_target=None) -> None:
        """At sample ``k``, look at the target (master end) from the sensor pose, both in the world.

        ``R_w_target`` (3x3), when given, is the target's orientation: the
        measurement then also carries the relative orientation (with noise).
        """
        if k % self.every:
            return
        T = np.asarray(T_w_sensor)
        rel = T[:3, :3].T @ (np.asarray(p_w_target) - T[:3, 3])
        self.acquired += 1
        cfg = self.config
        noise, rot_noise, drop = self._draw()
        if np.linalg.norm(rel) > cfg.max_range_m:
            self.out_of_range += 1
            return
        if drop:
            self.dropped += 1
            return
        R_rel = None
        if R_w_target is not None:
            R_rel = T[:3, :3].T @ np.asarray(R_w_target)
            if cfg.orientation_noise_std_rad > 0:
                R_rel = exp_so3(rot_noise) @ R_rel
        pos = rel + noise
        fault = self._faults.get(k)
        if fault is not None:
            pos = pos + fault
        if not (np.isfinite(pos).all() and (R_rel is None or np.isfinite(R_rel).all())):
            self.non_finite += 1
            self.dropped += 1
            return
        self._queue.append((k + self.latency_samples, Measurement(k, pos, R_rel)))

    def poll(self, k: int) -> Measurement | None:
        """The newest measurement delivered by sample ``k`` (older ones are discarded), or None."""
        newest = None
        q = self._queue
        while q and q[0][0] <= k:
            newest = q.popleft()[1]
        return newest


__all__ = ["LaserSensor", "Measurement", "SensorConfig"]
