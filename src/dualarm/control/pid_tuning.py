"""PID tuning: the linear closed loop, a starting guess, the sensitivity peak and IAE-optimal gains.

Plain functions on arrays: :func:`simulate_linear_loop` (closed loop against
a linear step-response model), :func:`ziegler_nichols_gains` (starting guess
from a step response), :func:`sensitivity_peak`, :func:`tuning_trajectory`
and :func:`tune_pid` (IAE-optimal gains on a step-plus-ramp under a
sensitivity-peak bound) for the :class:`~dualarm.control.pid.PID` baseline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, signal

from dualarm.control.dmc import as_step_model
from dualarm.control.pid import PID, _positive_float, _positive_int
from dualarm.errors import ConfigError

__all__ = ["PIDGains", "sensitivity_peak", "simulate_linear_loop", "tune_pid", "tuning_trajectory", "ziegler_nichols_gains"]


# ------------------------------------------------------- linear plant model
def _impulse_from_step(a: np.ndarray) -> np.ndarray:
    """Step coefficients (N, ...) -> FIR g with g_0 = a_0, g_i = a_i - a_{i-1} (tail held)."""
    g = np.empty_like(a)
    g[0] = a[0]
    g[1:] = a[1:] - a[:-1]
    return g


def simulate_linear_loop(step_response, controller, reference, y0=0.0, *, u0=None) -> np.ndarray:
    """Closed loop of ``controller`` with a linear step-response plant; returns y.

    The plant is ``y(k) = y0 + sum_i a_i * du(k-1-i)`` with the increments
    ``du(j) = u(j) - u(j-1)`` (``u(-1) = u0``) and the tail ``a_N`` held, i.e.
    a convolution of the command deviations with the FIR ``g_i = a_i - a_{i-1}``.
    ``step_response`` is (N,) (the same SISO model on every axis) or
    (N, ny, nu).

    ``reference`` is (K,) or (K, ny): ``reference[k]`` is the desired output
    at sample k.  The controller is reset with ``reset(y0=y0, u0=u0)``
    (``u0`` defaults to ``y0``: the plant rests at ``y0`` with command
    ``u0``, the position-servo convention); at sample k it gets y(k) and the
    reference from sample k+1 on (a (P, ny) window if it has a ``P``
    attribute, like DMC, else the single next value; the last value is
    held).  Returns y(0..K-1) with the shape of ``reference``; y(0) = y0.
    """
    a, siso = as_step_model(step_response)
    r = np.asarray(reference, dtype=float)
    if r.ndim not in (1, 2) or r.shape[0] < 1 or not np.all(np.isfinite(r)):
        raise ConfigError(f"must be a finite (K,) or (K, ny) array, got shape {r.shape}", "reference")
    one_axis = r.ndim == 1
    r2 = r[:, None] if one_axis else r
    K, ny = r2.shape
    N = a.shape[0]
    if siso:
        g = _impulse_from_step(a[:, 0, 0])
        nu = ny
    else:
        if a.shape[1] != ny:
            raise ConfigError(f"has {a.shape[1]} outputs but the reference has {ny} axes", "step_response")
        g = _impulse_from_step(a)
        nu = a.shape[2]
    y0v = np.broadcast_to(np.asarray(y0, dtype=float), (ny,)).copy()
    if u0 is None:
        if nu != ny:
            raise ConfigError("must be given when the plant has ny != nu", "u0")
        u0v = y0v.copy()
    else:
        u0v = np.broadcast_to(np.asarray(u0, dtype=float), (nu,)).copy()
    controller.reset(y0=y0v[0] if one_axis else y0v, u0=u0v[0] if (one_axis and nu == 1) else u0v)
    grev = g[::-1].copy()
    # ubuf[N + j] = u(j) - u0; rows 0..N-1 are the rest (j < 0)
    ubuf = np.zeros((K + N, nu))
    horizon = getattr(controller, "P", None)
    r_pad = np.concatenate([r2, np.repeat(r2[-1:], (horizon or 1) + 1, axis=0)])
    y = np.empty((K, ny))
    yk = y0v.copy()
    for k in range(K):
        y[k] = yk
        if horizon:
            ref = r_pad[k + 1 : k + 1 + horizon]
            ref = ref[:, 0] if one_axis else ref
        else:
            ref = r_pad[k + 1, 0] if one_axis else r_pad[k + 1]
        u = controller.step(yk[0] if one_axis else yk, ref)
        ubuf[N + k] = np.asarray(u, dtype=float).reshape(nu) - u0v
        window = ubuf[k + 1 : k + 1 + N]
        if siso:
            yk = y0v + grev @ window
        else:
            yk = y0v + np.einsum("iol,il->o", grev, window)
    return y[:, 0] if one_axis else y


# ------------------------------------------------------------------- tuning
@dataclass(frozen=True)
class PIDGains:
    """Result of :func:`tune_pid` (one axis; use the same gains on every axis).

    ``kp`` (m/m), ``ki`` (1/s), ``kd`` (s), ``derivative_filter_s`` (s),
    ``iae`` the integrated absolute error (output unit * s) of the tuned loop
    on the tuning trajectory, ``n_evaluations`` the number of closed-loop
    simulations the tuner ran.
    """

    kp: float
    ki: float
    kd: float
    derivative_filter_s: float
    iae: float
    n_evaluations: int

    def controller(self, period_s, n_axes: int = 1, **limits) -> PID:
        """A :class:`PID` with these gains (``limits``: u_min, u_max, du_max, tracking_s)."""
        return PID(self.kp, self.ki, self.kd, period_s, n_axes=n_axes,
                   derivative_filter_s=self.derivative_filter_s, **limits)


def tuning_trajectory(n_samples: int, period_s: float, *, step: float = 1.0, ramp_slope: float = 0.5,
                      ramp_start: float = 0.4) -> np.ndarray:
    """The default tuning reference: a step then a ramp (step-plus-ramp), (n_samples,).

    ``r(k) = step`` from sample 0 (the plant starts at rest at 0), and from
    ``ramp_start * n_samples`` on it rises with ``ramp_slope`` units/s.
    """
    n = _positive_int(n_samples, "n_samples", 2)
    T = _positive_float(period_s, "period_s")
    t = np.arange(n) * T
    t_ramp = int(round(ramp_start * n)) * T
    return step + ramp_slope * np.maximum(0.0, t - t_ramp)


def ziegler_nichols_gains(step_response, period_s) -> tuple[float, float, float]:
    """Ziegler-Nichols open-loop (tangent) PID gains from a unit step response.

    The tangent at the steepest point (slope R per s, sample time of a[i] is
    (i+1)T) meets zero at the apparent dead time L; then ``kp = 1.2/(R L)``,
    ``Ti = 2 L``, ``Td = L / 2``.  Returns ``(kp, ki, kd)``.
    """
    a, siso = as_step_model(step_response)
    if not siso and a.shape[1:] != (1, 1):
        raise ConfigError("must be a SISO step response (N,)", "step_response")
    a = a[:, 0, 0]
    T = _positive_float(period_s, "period_s")
    ya = np.concatenate([[0.0], a])  # output at samples 0..N
    slope = np.diff(ya) / T  # slope over (i*T, (i+1)*T)
    i = int(np.argmax(slope))
    R = slope[i]
    if not (R > 0.0) or not (a[-1] > 0.0):
        raise ConfigError("must rise to a positive steady state for the starting guess", "step_response")
    t_mid = (i + 0.5) * T
    y_mid = 0.5 * (ya[i] + ya[i + 1])
    L = max(t_mid - y_mid / R, T)
    kp = 1.2 / (R * L)
    return kp, kp / (2.0 * L), kp * 0.5 * L


def _loop_polynomials(g, kp, ki, kd, tf, T):
    """Closed-loop transfer polynomials (in z^-1) of PID + FIR plant, linear case.

    With Dc = (1 - z^-1)(1 - a z^-1), Ne = kp(1-z^-1)(1-a z^-1) + ki T (1-a z^-1)
    and Ny = b (1-z^-1)^2 the controller is ``Dc U = Ne E - Ny Y`` and the
    plant ``Y = z^-1 G U``; hence ``Y = z^-1 G Ne / (Dc + z^-1 G (Ne + Ny)) R'``.
    Returns (b_y, a_cl, Ne, Ny, Dc).
    """
    al = tf / (tf + T)
    be = kd / (tf + T)
    dc = np.array([1.0, -(1.0 + al), al])
    ne = kp * dc + ki * T * np.array([1.0, -al, 0.0])
    nyp = be * np.array([1.0, -2.0, 1.0])
    zg = np.concatenate([[0.0], g])
    b_y = np.convolve(zg, ne)
    a_cl = np.convolve(zg, ne + nyp)
    a_cl[:3] += dc
    return b_y, a_cl, ne, nyp, dc


def _simulate_fir_pid(g, r_next, kp, ki, kd, tf, T, u_lo, u_hi) -> np.ndarray:
    """Scalar loop of exactly :class:`PID` (y0 = u0 = 0) with the FIR plant and output limits."""
    N = len(g)
    K = len(r_next)
    grev = g[::-1].copy()
    ubuf = np.zeros(K + N)
    y = np.empty(K)
    al = tf / (tf + T)
    be = kd / (tf + T)
    kiT = ki * T
    aw = 1.0 if ki > 0.0 else 0.0  # back-calculation with Tt = T (the PID default)
    yk = y_prev = integ = d = 0.0
    dot = np.dot
    for k in range(K):
        y[k] = yk
        e = r_next[k] - yk
        ic = integ + kiT * e
        d = al * d - be * (yk - y_prev)
        y_prev = yk
        v = kp * e + ic + d
        u = u_hi if v > u_hi else (u_lo if v < u_lo else v)
        integ = ic + aw * (u - v)
        ubuf[N + k] = u
        yk = float(dot(grev, ubuf[k + 1 : k + 1 + N]))
    return y


def sensitivity_peak(step_response, period_s, kp, ki, kd, derivative_filter_s=None) -> float:
    """Peak of the sensitivity |S| = |1 / (1 + L)| of the linear loop of :func:`tune_pid`.

    ``Ms = max_w |S(e^{jwT})|`` for :class:`PID` gains on the FIR plant of
    ``step_response`` (SISO), loop transfer ``L = z^-1 G (Ne + Ny) / Dc``;
    ``1 / Ms`` is the distance of the Nyquist curve to -1 (Ms <= 2 gives a
    gain margin >= 2 and a phase margin >= 29 deg).  Only meaningful for a
    stable closed loop.
    """
    a, siso = as_step_model(step_response)
    if not siso and a.shape[1:] != (1, 1):
        raise ConfigError("must be a SISO step response (N,)", "step_response")
    T = _positive_float(period_s, "period_s")
    tf = 5.0 * T if derivative_filter_s is None else derivative_filter_s
    _, a_cl, _, _, dc = _loop_polynomials(_impulse_from_step(a[:, 0, 0]), kp, ki, kd, tf, T)
    return _sensitivity_peak(a_cl, dc)


def _sensitivity_peak(a_cl: np.ndarray, dc: np.ndarray) -> float:
    n = max(8192, 1 << int(np.ceil(np.log2(4 * a_cl.size))))
    with np.errstate(all="ignore"):
        s = np.abs(np.fft.rfft(dc, n)) / np.abs(np.fft.rfft(a_cl, n))
    return float(np.max(s))


def tune_pid(step_response, period_s, *, trajectory=None, n_samples: int = 1500, u_limit=None,
             seed: int = 0, max_sensitivity: float = 1.8) -> PIDGains:
    """IAE-optimal, robust PID gains for one axis of a linear step-response model.

    Procedure: the closed loop of :class:`PID` (derivative filter
    ``Tf = 5 * period_s``, the PID default; anti-windup as in :class:`PID`)
    and the FIR plant of ``step_response`` (see :func:`simulate_linear_loop`;
    plant at rest at 0 with command 0) is simulated on the tuning trajectory
    (default :func:`tuning_trajectory`: unit step at t = 0, then a ramp of
    0.5 units/s from 40 % of the run, ``n_samples`` samples).  The cost
    ``IAE = sum_k |r(k) - y(k)| * T`` (normalised by the IAE of the start)
    plus ``10 * max(0, Ms - max_sensitivity)``, where Ms is the peak of the
    sensitivity function (:func:`sensitivity_peak`), is minimised with
    Nelder-Mead over ``log(kp, ki, kd)``, starting from the Ziegler-Nichols
    tangent guess (:func:`ziegler_nichols_gains`, halved until the loop is
    stable), then once more from the best point with a fresh simplex whose
    orientation is drawn from ``seed`` (deterministic given ``seed``).  The Ms
    term makes oscillating gains lose (pure IAE favours a lightly damped loop,
    Ms ~ 3); gains whose loop diverges, or whose closed-loop impulse response
    still grows after 2 * n_samples, cost 1e6; the returned gains are the
    cheapest evaluated ones whose closed-loop poles are strictly inside the
    unit circle.

    Without ``u_limit`` the loop is linear and one evaluation is one
    ``scipy.signal.lfilter`` call (about 0.3 ms for N = 150 and 1500
    samples); with ``u_limit`` the absolute command is clipped to
    ``[-u_limit, u_limit]`` and a per-sample loop (a few ms) runs whenever
    the linear solution would exceed it.

    Returns :class:`PIDGains`; ``iae`` is the plain IAE (output unit * s) of
    the returned gains on the tuning trajectory.
    """
    a, siso = as_step_model(step_response)
    if not siso and a.shape[1:] != (1, 1):
        raise ConfigError("must be a SISO step response (N,)", "step_response")
    a = a[:, 0, 0]
    T = _positive_float(period_s, "period_s")
    if trajectory is None:
        r = tuning_trajectory(_positive_int(n_samples, "n_samples", 2), T)
    else:
        r = np.asarray(trajectory, dtype=float)
        if r.ndim != 1 or r.size < 2 or not np.all(np.isfinite(r)):
            raise ConfigError(f"must be a finite 1-D array of >= 2 samples, got shape {r.shape}", "trajectory")
    u_lim = None if u_limit is None else _positive_float(u_limit, "u_limit")
    ms_max = _positive_float(max_sensitivity, "max_sensitivity")
    if ms_max < 1.0:
        raise ConfigError(f"must be >= 1 (|S| -> 1 at high frequency), got {max_sensitivity!r}",
                          "max_sensitivity")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ConfigError(f"must be an integer, got {seed!r}", "seed")
    g = _impulse_from_step(a)
    tf = 5.0 * T
    K = r.size
    r_next = np.concatenate([r[1:], r[-1:]])  # the controller sees r(k+1) at sample k
    scale = 1.0 + float(np.max(np.abs(r)))
    q = max(K // 10, 1)
    impulse = np.zeros(2 * K)
    impulse[0] = 1.0
    big = 1e6
    n_eval = 0

    def simulate(kp, ki, kd, polys):
        b_y, a_cl, ne, nyp, dc = polys
        with np.errstate(all="ignore"):
            y = signal.lfilter(b_y, a_cl, r_next)
            if u_lim is not None and np.all(np.isfinite(y)):
                u = signal.lfilter(ne, dc, r_next - y) - signal.lfilter(nyp, dc, y)
                if np.max(np.abs(u)) > u_lim:
                    y = _simulate_fir_pid(g, r_next, kp, ki, kd, tf, T, -u_lim, u_lim)
        return y

    def evaluate(kp, ki, kd) -> tuple[float, float]:
        """(IAE, Ms), IAE = inf when the loop diverges or its impulse response grows."""
        nonlocal n_eval
        n_eval += 1
        polys = _loop_polynomials(g, kp, ki, kd, tf, T)
        e = np.abs(r - simulate(kp, ki, kd, polys))
        if not np.all(np.isfinite(e)) or np.max(e) > 1e3 * scale:
            return math.inf, math.inf
        with np.errstate(all="ignore"):
            h = np.abs(signal.lfilter([1.0], polys[1], impulse))
        h_last = np.max(h[-q:])
        if not np.isfinite(h_last) or (h_last > np.max(h[-2 * q : -q]) and h_last > 1e-9):
            return math.inf, math.inf
        return float(np.sum(e) * T), _sensitivity_peak(polys[1], polys[4])

    def stable_poles(kp, ki, kd) -> bool:
        a_cl = np.trim_zeros(_loop_polynomials(g, kp, ki, kd, tf, T)[1], "b")
        return bool(np.max(np.abs(np.roots(a_cl))) < 1.0)

    # starting guess: Ziegler-Nichols, halved until the loop is stable
    kp0, ki0, kd0 = ziegler_nichols_gains(a, T)
    for _ in range(30):
        iae0, _ms0 = evaluate(kp0, ki0, kd0)
        if math.isfinite(iae0) and iae0 > 0.0 and stable_poles(kp0, ki0, kd0):
            break
        kp0, ki0, kd0 = kp0 / 2, ki0 / 2, kd0 / 2
    else:
        raise ConfigError("no stable starting gains found for this step response", "step_response")
    x0 = np.log([kp0, ki0, kd0])
    tried: list[tuple[float, np.ndarray]] = []

    def f(x) -> float:
        kp, ki, kd = np.exp(np.clip(x, -30.0, 30.0))
        iae, ms = evaluate(kp, ki, kd)
        c = big if not math.isfinite(iae) else iae / iae0 + 10.0 * max(0.0, ms - ms_max)
        tried.append((c, np.array(x, dtype=float)))
        return c

    opts = dict(xatol=1e-3, fatol=1e-6, maxfev=600)
    simplex = x0 + np.vstack([np.zeros(3), 0.5 * np.eye(3)])
    res = optimize.minimize(f, x0, method="Nelder-Mead", options=dict(opts, initial_simplex=simplex))
    signs = np.random.default_rng(seed).choice([-1.0, 1.0], size=3)
    simplex = res.x + np.vstack([np.zeros(3), 0.25 * np.diag(signs)])
    optimize.minimize(f, res.x, method="Nelder-Mead", options=dict(opts, initial_simplex=simplex))

    # the cheapest evaluated gains whose closed-loop poles are inside the unit circle
    kp, ki, kd = kp0, ki0, kd0
    for c, x in sorted(tried, key=lambda t: t[0]):
        if c >= big:
            break
        cand = tuple(float(v) for v in np.exp(np.clip(x, -30.0, 30.0)))
        if stable_poles(*cand):
            kp, ki, kd = cand
            break
    iae, _ = evaluate(kp, ki, kd)
    return PIDGains(kp=kp, ki=ki, kd=kd, derivative_filter_s=tf, iae=iae, n_evaluations=n_eval)
