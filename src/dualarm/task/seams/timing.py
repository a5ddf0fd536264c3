"""The time law along a seam: a rest-to-rest move with cosine-blended ramps."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dualarm.errors import ConfigError
from dualarm.task.seams._common import _MAX_SAMPLES, _finite_float, _frozen


@dataclass(frozen=True, eq=False)
class SeamTiming:
    """A sampled rest-to-rest move along a seam (see :func:`time_law_profile`).

    Arrays have one entry per sample ``k = 0 .. K-1`` at ``t_s[k] = k * period_s``.
    """

    t_s: np.ndarray
    #: arc length (m); ``s_m[0] == 0``, ``s_m[-1] == length_m`` exactly
    s_m: np.ndarray
    #: speed along the seam (m/s), exact profile value at each sample
    v_m_s: np.ndarray
    #: acceleration along the seam (m/s^2), exact profile value at each sample
    a_m_s2: np.ndarray
    period_s: float
    length_m: float
    #: speed reached after the start ramp (m/s); <= the requested speed
    cruise_speed_m_s: float
    #: duration of the start ramp, equal to that of the stop ramp (s)
    ramp_s: float
    #: total duration (s) = (K - 1) * period_s
    duration_s: float

    @property
    def ramp_end_index(self) -> int:
        """First sample index at or after the end of the start ramp."""
        return int(math.ceil(self.ramp_s / self.period_s - 1e-9))

    @property
    def stop_ramp_start_index(self) -> int:
        """Last sample index at or before the start of the stop ramp."""
        return int(math.floor((self.duration_s - self.ramp_s) / self.period_s + 1e-9))

    @property
    def cruise(self) -> slice:
        """Samples between the ramps (constant speed ``cruise_speed_m_s``); empty if the seam is too short to cruise."""
        a, b = self.ramp_end_index, self.stop_ramp_start_index
        return slice(a, max(a, b + 1))


def time_law_profile(length_m: float, speed_m_s: float, accel_m_s2: float, period_s: float) -> SeamTiming:
    """Rest-to-rest arc-length profile over a seam of ``length_m`` (m), sampled every ``period_s`` (s).

    Profile: cosine-blended ramps.  During the start ramp of duration
    ``T_r = pi V / (2 A)`` the speed is ``v(t) = V/2 (1 - cos(pi t / T_r))``,
    so the acceleration ``A sin(pi t / T_r)`` starts and ends at zero (it is
    continuous; the jerk is bounded by ``2 A^2 / V``); then constant speed
    ``V``; the stop ramp mirrors the start.  ``V = speed_m_s`` and
    ``A = accel_m_s2`` are the peak speed and acceleration.  When the seam is
    too short to reach ``V`` (``L < pi V^2 / (2 A)``) the peak speed is lowered
    to ``sqrt(2 A L / pi)`` and there is no cruise.

    Sampling: the profile duration ``T`` is stretched to the next whole number
    of periods ``N * period_s`` (speeds scale by ``T / (N period_s) <= 1``,
    accelerations by its square), so the last of the ``N + 1`` samples is
    exactly at rest at ``length_m``.  Speed and acceleration therefore never
    exceed the limits, neither as profile values nor as finite differences of
    the samples.  ``cruise_speed_m_s`` and ``ramp_s`` are the stretched values.

    ConfigError (naming the field): non-finite values, ``length_m``,
    ``speed_m_s``, ``accel_m_s2`` or ``period_s`` <= 0, or more than 5e7 samples.
    """
    L = _finite_float(length_m, "length_m")
    V = _finite_float(speed_m_s, "speed_m_s")
    A = _finite_float(accel_m_s2, "accel_m_s2")
    p = _finite_float(period_s, "period_s")
    for name, x, unit in (("length_m", L, "m"), ("speed_m_s", V, "m/s"), ("accel_m_s2", A, "m/s^2"), ("period_s", p, "s")):
        if x <= 0.0:
            raise ConfigError(f"must be > 0 {unit}, got {x!r}", name)

    V = min(V, math.sqrt(2.0 * A * L / math.pi))  # short seam: no cruise
    Tr = math.pi * V / (2.0 * A)
    d_r = 0.5 * V * Tr  # distance of one ramp
    Tc = max(0.0, (L - 2.0 * d_r) / V)
    T = 2.0 * Tr + Tc
    n_float = T / p
    if n_float > _MAX_SAMPLES:
        raise ConfigError(f"{p!r} s gives {n_float:.3g} samples for a {T:.6g} s move (limit {_MAX_SAMPLES:.0e})", "period_s")
    N = max(1, math.ceil(n_float))
    f = T / (N * p)  # time stretch factor <= 1

    tau = np.arange(N + 1) * (T / N)  # profile time of each sample
    w = math.pi / Tr

    def ramp(t):  # distance, speed, acceleration of the start ramp at 0 <= t <= Tr
        return 0.5 * V * (t - np.sin(w * t) / w), 0.5 * V * (1.0 - np.cos(w * t)), 0.5 * V * w * np.sin(w * t)

    s = np.empty(N + 1)
    v = np.empty(N + 1)
    a = np.zeros(N + 1)
    up = tau <= Tr
    down = tau >= Tr + Tc
    mid = ~(up | down)
    s[up], v[up], a[up] = ramp(tau[up])
    s[mid], v[mid] = d_r + V * (tau[mid] - Tr), V
    sd, vd, ad = ramp(T - tau[down])
    s[down], v[down], a[down] = L - sd, vd, -ad
    s = np.clip(s, 0.0, L)
    s[0], s[-1], v[0], v[-1], a[0], a[-1] = 0.0, L, 0.0, 0.0, 0.0, 0.0
    return SeamTiming(
        t_s=_frozen(np.arange(N + 1) * p),
        s_m=_frozen(s),
        v_m_s=_frozen(v * f),
        a_m_s2=_frozen(a * f * f),
        period_s=p,
        length_m=L,
        cruise_speed_m_s=V * f,
        ramp_s=Tr / f,
        duration_s=N * p,
    )


def time_law(length_m: float, speed_m_s: float, accel_m_s2: float, period_s: float) -> np.ndarray:
    """Arc length (m) at each sample ``k * period_s`` (s) of a rest-to-rest move, shape (K,).

    The samples of :func:`time_law_profile` (cosine-blended ramps, peak speed
    ``speed_m_s`` m/s, peak acceleration ``accel_m_s2`` m/s^2), from 0 to
    exactly ``length_m``; use :func:`time_law_profile` for the speed, the
    acceleration and the ramp duration (``ramp_s``, ``ramp_end_index``).
    """
    return time_law_profile(length_m, speed_m_s, accel_m_s2, period_s).s_m
