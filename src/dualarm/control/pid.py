"""Traditional discrete PID: the baseline the paper compares DMC against.

Two layers, like :mod:`dualarm.control.dmc`:

* :func:`pid_step`, one sample of every axis as a compiled kernel on plain
  arrays (the one implementation: the class below and the fused closed loop
  of :mod:`dualarm.sim.loop` call it);
* the :class:`PID` class, one independent loop per Cartesian axis, with the
  same contract as :class:`~dualarm.control.dmc.DMC` (``reset`` /
  ``step(y_measured, reference) -> u``), a face that owns the kernel's
  constants and state arrays.

Tuning (:func:`tune_pid`, :func:`simulate_linear_loop`, ...) lives in
:mod:`dualarm.control.pid_tuning`; its names are re-exported here.

The control law, per axis, at sample k (period T)::

    e(k) = r - y(k)                       r: reference for sample k+1
    I(k) = I(k-1) + ki*T*e(k) + (T/Tt)*(u(k) - v(k))     back-calculation
    D(k) = a*D(k-1) - b*(y(k) - y(k-1))   a = Tf/(Tf+T), b = kd/(Tf+T)
    v(k) = kp*e(k) + I(k-1) + ki*T*e(k) + D(k)           unsaturated output
    u(k) = clip(clip(v(k), u(k-1) -+ du_max), u_min, u_max)

The derivative acts on the measurement (a reference step gives no derivative
kick) through a first-order filter ``Tf`` (backward Euler of
``Tf*D' + D = -kd*y'``).  The command is absolute and there is no reference
feedforward: with the position-servo plant of this package (unit DC gain) a
P-only loop leaves the offset ``1/(1+kp)`` of a unit step.

Anti-windup is by back-calculation with tracking time constant ``Tt``
(default ``Tt = T``): whenever the applied command ``u`` differs from the
unsaturated ``v`` (output or move-rate limit active) the integrator is pulled
back by ``(T/Tt)*(u - v)``.  With the default it is reset every sample to
exactly the value that reproduces the applied command, so it cannot wind up.
Axes without integral action (``ki == 0``) keep their bias ``I = u0``
untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from dualarm.errors import ConfigError, MeasurementError

__all__ = [
    "PID",
    "PIDGains",
    "pid_step",
    "sensitivity_peak",
    "simulate_linear_loop",
    "tune_pid",
    "tuning_trajectory",
    "ziegler_nichols_gains",
]

#: names of dualarm.control.pid_tuning, re-exported here (loaded on first use)
_TUNING = ("PIDGains", "sensitivity_peak", "simulate_linear_loop", "tune_pid", "tuning_trajectory", "ziegler_nichols_gains")


def __getattr__(name):
    if name in _TUNING:
        from dualarm.control import pid_tuning

        return getattr(pid_tuning, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ------------------------------------------------------------------ kernel
#: blocks of the constants array (ny values each), then the anti-windup switch:
#: kp | ki*T | a | b | du_max | u_min | u_max | T/Tt | [anti_windup]
KP, KIT, ALPHA, BETA, DU_MAX, U_MIN, U_MAX, AW = range(8)
#: blocks of the state array (ny values each), then the "y_prev is set" flag:
#: I | D | y_prev | u | e | du | [has_y_prev]
INTEGRAL, DERIV, Y_PREV, U, ERR, DU = range(6)


@njit(cache=True, nogil=True)
def pid_step(f, st, y, r, u_out):  # pragma: no cover - compiled
    """One sample of every axis (the control law of the module docstring), in place on ``st``.

    ``f`` the constants (8 ny + 1), ``st`` the state (6 ny + 1) (layouts
    above), ``y`` the measured y(k) (ny,), ``r`` the reference for k+1 (ny,);
    the command u(k) goes to ``u_out`` (ny,).  The inputs are finite (the
    callers check).
    """
    ny = y.shape[0]
    has_prev = st[6 * ny] != 0.0
    for c in range(ny):
        e = r[c] - y[c]
        yp = st[Y_PREV * ny + c] if has_prev else y[c]
        i_cand = st[INTEGRAL * ny + c] + f[KIT * ny + c] * e
        d = f[ALPHA * ny + c] * st[DERIV * ny + c] - f[BETA * ny + c] * (y[c] - yp)
        v = f[KP * ny + c] * e + i_cand + d
        u_prev = st[U * ny + c]
        uc = min(max(v, u_prev - f[DU_MAX * ny + c]), u_prev + f[DU_MAX * ny + c])
        uc = min(max(uc, f[U_MIN * ny + c]), f[U_MAX * ny + c])
        if f[8 * ny] != 0.0:
            i_cand = i_cand + f[AW * ny + c] * (uc - v)
        st[INTEGRAL * ny + c] = i_cand
        st[DERIV * ny + c] = d
        st[Y_PREV * ny + c] = y[c]
        st[U * ny + c] = uc
        st[ERR * ny + c] = e
        st[DU * ny + c] = uc - u_prev
        u_out[c] = uc
    st[6 * ny] = 1.0


# --------------------------------------------------------------- validation
def _per_axis(value, n: int, name: str, *, minimum: float | None = 0.0, strict: bool = False,
              allow_inf: bool = False) -> np.ndarray:
    """Scalar or (n,) value -> float (n,) array, checked finite and >= / > minimum."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"must be a number or {n} per-axis numbers, got {value!r}", name) from exc
    if v.ndim == 0:
        v = np.full(n, float(v))
    elif v.shape != (n,):
        raise ConfigError(f"must be a scalar or {n} per-axis values, got shape {v.shape}", name)
    if np.any(np.isnan(v)) or (not allow_inf and not np.all(np.isfinite(v))):
        raise ConfigError("must be finite" if not allow_inf else "must not be NaN", name)
    if minimum is not None:
        bad = v <= minimum if strict else v < minimum
        if np.any(bad):
            raise ConfigError(f"must be {'>' if strict else '>='} {minimum:g}, got {value!r}", name)
    return v.copy()


def _positive_float(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"must be a positive number, got {value!r}", name) from exc
    if not math.isfinite(v) or v <= 0.0:
        raise ConfigError(f"must be a finite number > 0, got {value!r}", name)
    return v


def _positive_int(value, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(f"must be an integer >= {minimum}, got {value!r}", name)
    return int(value)


# ---------------------------------------------------------------- controller
class PID:
    """Discrete multi-axis PID, one independent loop per axis.

    Parameters
    ----------
    kp:
        proportional gain, command units per output unit (m/m here); scalar
        or one value per axis, >= 0.
    ki:
        integral gain in 1/s (command units per output unit and second), >= 0.
    kd:
        derivative gain in s, >= 0.  Acts on the measurement, not the error.
    period_s:
        sample period T in s, > 0.
    n_axes:
        number of independent axes ny (3 for the slave's x, y, z).
    derivative_filter_s:
        time constant Tf of the first-order derivative filter in s, >= 0
        (0 = raw difference).  Default ``5 * period_s``.
    u_min, u_max:
        absolute command limits (m), scalar or per axis; None = unlimited.
    du_max:
        move-rate limit per sample, ``|u(k) - u(k-1)| <= du_max`` (m per
        sample), > 0, scalar or per axis; None = unlimited.
    tracking_s:
        back-calculation (anti-windup) tracking time constant Tt in s,
        ``>= period_s``.  Default ``period_s``: the integrator follows the
        applied command exactly while a limit is active.

    Contract (as :class:`~dualarm.control.dmc.DMC`): :meth:`reset` clears
    every piece of state; :meth:`step` takes y(k) and the reference for the
    next sample (a (P, ny) horizon is accepted, only its first row is used)
    and returns the absolute command u(k).  ``reset(); run`` twice gives
    identical outputs.  A NaN or inf anywhere in ``y_measured`` or
    ``reference`` (also in a horizon row it would not use) raises
    :class:`~dualarm.errors.MeasurementError` and leaves the integrator,
    the derivative filter and the last command as they were.
    """

    def __init__(self, kp, ki, kd, period_s, n_axes: int = 1, derivative_filter_s=None,
                 u_min=None, u_max=None, du_max=None, *, tracking_s=None):
        n = _positive_int(n_axes, "n_axes")
        self.ny = n
        self.period_s = T = _positive_float(period_s, "period_s")
        self.kp = _per_axis(kp, n, "kp")
        self.ki = _per_axis(ki, n, "ki")
        self.kd = _per_axis(kd, n, "kd")
        tf = 5.0 * T if derivative_filter_s is None else derivative_filter_s
        self.derivative_filter_s = _per_axis(tf, n, "derivative_filter_s")
        self.u_min = np.full(n, -np.inf) if u_min is None else _per_axis(u_min, n, "u_min", minimum=None,
                                                                          allow_inf=True)
        self.u_max = np.full(n, np.inf) if u_max is None else _per_axis(u_max, n, "u_max", minimum=None,
                                                                         allow_inf=True)
        if np.any(self.u_min > self.u_max):
            raise ConfigError(f"must be <= u_max, got u_min={u_min!r} > u_max={u_max!r}", "u_min")
        self.du_max = np.full(n, np.inf) if du_max is None else _per_axis(du_max, n, "du_max", strict=True,
                                                                           allow_inf=True)
        tt = T if tracking_s is None else tracking_s
        self.tracking_s = _per_axis(tt, n, "tracking_s", minimum=None)
        if np.any(self.tracking_s < T * (1.0 - 1e-12)):
            raise ConfigError(f"must be >= period_s={T:g}, got {tracking_s!r}", "tracking_s")
        # discrete coefficients, built once: the kernel's constants
        tfv = self.derivative_filter_s
        aw = np.where(self.ki > 0.0, T / self.tracking_s, 0.0)  # back-calculation gain T/Tt, only on axes with integral action
        self._f = np.concatenate([self.kp, self.ki * T, tfv / (tfv + T), self.kd / (tfv + T), self.du_max, self.u_min,
                                  self.u_max, aw, [1.0]])
        self.reset()

    @property
    def constants(self) -> np.ndarray:
        """The kernel's constants (a copy; layout KP ... AW, then the anti-windup switch)."""
        return self._f.copy()

    @property
    def state(self) -> np.ndarray:
        """The kernel's state (the array itself; layout INTEGRAL ... DU, then the has-previous-output flag)."""
        return self._st

    @property
    def _anti_windup(self) -> bool:
        """Private switch for tests: False = naive integrator (winds up)."""
        return self._f[8 * self.ny] != 0.0

    @_anti_windup.setter
    def _anti_windup(self, on: bool) -> None:
        self._f[8 * self.ny] = 1.0 if on else 0.0

    # ------------------------------------------------------------------ state
    def reset(self, y0=None, u0=None) -> None:
        """Clear all state: the plant is at rest at output ``y0`` with command ``u0``.

        The integrator is set to ``u0`` (default zeros), so the first command
        equals ``u0`` when the first error is zero (bumpless start).  ``y0``
        initialises the derivative's previous measurement; when None, the
        first measurement is used (no derivative kick at start).  For the
        slave's position servo pass ``u0 = y0``.
        """
        n = self.ny
        y0v = None if y0 is None else np.broadcast_to(np.asarray(y0, dtype=float), (n,)).copy()
        u0v = np.zeros(n) if u0 is None else np.broadcast_to(np.asarray(u0, dtype=float), (n,)).copy()
        if (y0v is not None and not np.all(np.isfinite(y0v))) or not np.all(np.isfinite(u0v)):
            raise ConfigError("initial output and command must be finite", "reset")
        st = np.zeros(6 * n + 1)
        st[INTEGRAL * n : (INTEGRAL + 1) * n] = u0v
        st[U * n : (U + 1) * n] = u0v
        if y0v is not None:
            st[Y_PREV * n : (Y_PREV + 1) * n] = y0v
            st[6 * n] = 1.0
        self._st = st
        self._scalar = n == 1
        self.k = 0

    def _block(self, b: int):
        n = self.ny
        return self._out(self._st[b * n : (b + 1) * n].copy())

    @property
    def u(self):
        """The last absolute command u(k) (copy)."""
        return self._block(U)

    @property
    def last_move(self):
        """The last applied move du(k) = u(k) - u(k-1)."""
        return self._block(DU)

    @property
    def last_error(self):
        """The error r - y(k) used at the last step."""
        return self._block(ERR)

    @property
    def integral(self):
        """The integrator state I(k) (command units; includes the bias u0)."""
        return self._block(INTEGRAL)

    def _out(self, v: np.ndarray):
        return float(v[0]) if self._scalar else v

    # ------------------------------------------------------------------- step
    def _reference(self, reference) -> np.ndarray:
        r = np.asarray(reference, dtype=float)
        n = self.ny
        if r.ndim == 0:
            rv = np.full(n, float(r))
        elif r.ndim == 1 and (r.shape == (n,) or n == 1):
            rv = r[:n] if r.shape == (n,) else r[:1]  # (ny,) set point, or (P,) horizon of 1 axis
        elif r.ndim == 2 and r.shape[1] == n and r.shape[0] >= 1:
            rv = r[0]
        else:
            raise ConfigError(f"must be a scalar, ({n},), (P,{n})" + (" or (P,)" if n == 1 else "")
                              + f", got shape {r.shape}", "reference")
        if r.size == 0:
            raise ConfigError("must not be empty", "reference")
        if not np.isfinite(r).all():
            MeasurementError.check("reference", r)
        return np.array(rv, dtype=float)

    def step(self, y_measured, reference):
        """One control sample: returns the absolute command u(k).

        ``y_measured`` is y(k), shape (ny,) or scalar.  ``reference`` is the
        reference for sample k+1: (ny,) or scalar, or a horizon (P, ny) /
        (P,) of which only the first row is used.  Returns (ny,), or a float
        when ``n_axes == 1`` and ``y_measured`` is a scalar.
        """
        ya = np.asarray(y_measured, dtype=float)
        scalar_in = ya.ndim == 0
        y = ya.reshape(-1)
        if y.shape != (self.ny,):
            raise ConfigError(f"must have {self.ny} elements, got {y.size}", "y_measured")
        if not np.isfinite(y).all():
            MeasurementError.check("y_measured", ya)
        r = self._reference(reference)
        u = np.empty(self.ny)
        pid_step(self._f, self._st, np.ascontiguousarray(y), r, u)
        self.k += 1
        self._scalar = self.ny == 1 and scalar_in
        return float(u[0]) if self._scalar else u


