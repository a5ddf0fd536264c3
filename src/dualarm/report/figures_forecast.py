"""Figure 13: the Kalman bank's prediction of the master's deviation against the truth.

Drawn for a run whose estimator is the Kalman bank (``sensor.estimator =
"kalman"``).  The truth is the master's actual deviation from its plan (task
frame, recorded), the estimate the run's own (``ControllerRun.deviation_estimate``:
what the reference was built from, now).  The forecasts over the latency and
the horizon, with their uncertainty, are not recorded by the loop: they come
from a replay of the same estimator (its kernel, :func:`forecast_replay`) on
the run's recorded deviation with the scenario's laser (rate, latency, noise
drawn anew from the scenario's seed), so they show what the estimator
predicts from such data, not the run's exact noise.

Top: the first 2 s (or the run) on the axis the master deviates most along:
truth and estimate.  Bottom: 0.4 s late in the run, the forecast from every
50 ms over the DMC's horizon (the shrunk forecast the reference is given)
with the mixture's +-2 standard deviations, and the truth.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from dualarm.coordination.estimator import MasterEndEstimator, estimator_step
from dualarm.coordination.sensor import frames_every
from dualarm.report.plotting import _new_figure, _save

FILE = "fig13_forecast.png"
#: forecasts drawn this often in the bottom panel (s), over a window this long (s)
FORECAST_EVERY_S, WINDOW_S = 0.05, 0.4


def forecast_runs(result) -> dict:
    """The runs of ``result`` whose estimator is the Kalman bank (all or none: the scenario's one sensor)."""
    if getattr(getattr(result.scenario, "sensor", None), "estimator", None) != "kalman":
        return {}
    return {n: r for n, r in result.runs.items() if len(r.t_s) > 2}


def forecast_replay(result, name: str | None = None, at_samples=()) -> dict:
    """Replay the scenario's estimator on run ``name``'s recorded master deviation (task frame).

    The laser is the scenario's (one frame per ``1 / rate_hz``, delivered
    ``latency_ms`` late, noise ``noise_std_mm`` from a generator seeded with
    the scenario's seed; no dropouts or faults).  Returns ``{"truth" (K+1, 3),
    "estimate" (K+1, 3): the replay's deviation now, "horizon_s" (H,),
    "forecast" {k: (H, 3)}, "std" {k: (H, 3)}}`` (m, s), the forecasts over
    ``0 .. dmc.P`` samples from the samples ``at_samples``.
    """
    sc = result.scenario
    run = result.runs[name] if name is not None else next(iter(result.runs.values()))
    T = float(result.period_s)
    P = int(sc.dmc.P)
    est = MasterEndEstimator.from_spec(sc.sensor, T, P)
    truth = np.asarray(run.master_actual, dtype=float) - np.asarray(run.master_planned, dtype=float)
    lat = round(sc.sensor.latency_ms * 1e-3 / T)
    every = frames_every(sc.sensor.rate_hz, T)
    noise = sc.sensor.noise_std_mm * 1e-3
    rng = np.random.default_rng(sc.seed)
    z3, I3, I4 = np.zeros(3), np.eye(3), np.eye(4)
    scratch = np.empty((3, 3))
    hs = np.arange(P + 1) * T
    want = {int(k) for k in at_samples}
    out = {"truth": truth, "estimate": np.zeros_like(truth), "horizon_s": hs, "forecast": {}, "std": {}}
    for k in range(len(truth)):
        j = k - lat
        if j >= 0 and j % every == 0:
            zj = truth[j] + noise * rng.standard_normal(3)
            estimator_step(est.state, est.settings, k, True, j, zj, I3, False, I4, z3, I3, False, scratch)
        else:
            estimator_step(est.state, est.settings, k, False, 0, z3, I3, False, I4, z3, I3, False, scratch)
        out["estimate"][k] = est.deviation_m
        if k in want and est.updates > 0:
            out["forecast"][k] = est.deviation_at(hs)
            out["std"][k] = est.prediction_std(hs)
    return out


def draw_fig13_forecast(result) -> Figure:
    """Fig. 13 (see the module docstring)."""
    runs = forecast_runs(result)
    if not runs:
        raise ValueError('fig. 13 needs the Kalman estimator (sensor.estimator = "kalman")')
    name, run = next(iter(runs.items()))
    sc = result.scenario
    T = float(result.period_s)
    t = np.asarray(run.t_s, dtype=float)
    K = len(t) - 1
    w0 = max(0, round(0.75 * K) - round(WINDOW_S / T))
    w1 = min(K, w0 + round(WINDOW_S / T))
    ats = list(range(w0, w1, max(1, round(FORECAST_EVERY_S / T))))
    rep = forecast_replay(result, name, ats)
    truth = rep["truth"] * 1e3
    ax_i = int(np.argmax(np.sqrt(np.mean(truth**2, axis=0))))
    axis = "xyz"[ax_i]
    est = np.asarray(run.deviation_estimate, dtype=float)[:, ax_i] * 1e3
    fig = _new_figure(11.0, 7.0, left=0.08, right=0.98, bottom=0.08, top=0.91)
    top = fig.add_subplot(2, 1, 1)
    n2 = min(K + 1, round(2.0 / T) + 1)
    top.plot(t[:n2], truth[:n2, ax_i], color="k", lw=1.2, label="master's actual deviation (truth)")
    top.plot(t[:n2], est[:n2], color="#d06020", lw=1.0, label=f"estimate, now ({name})")
    top.set_ylabel(f"deviation {axis} (mm)")
    top.legend(fontsize=8, loc="upper right")
    top.grid(True, alpha=0.25)
    bot = fig.add_subplot(2, 1, 2)
    seg = slice(w0, min(K + 1, w1 + len(rep["horizon_s"])))
    bot.plot(t[seg], truth[seg, ax_i], color="k", lw=1.4, label="truth")
    bot.plot(t[seg], est[seg], color="#d06020", lw=1.0, label="estimate, now")
    for i, k in enumerate(sorted(rep["forecast"])):
        tt = t[k] + rep["horizon_s"]
        f = rep["forecast"][k][:, ax_i] * 1e3
        s = rep["std"][k][:, ax_i] * 1e3
        bot.fill_between(tt, f - 2 * s, f + 2 * s, color="#3070c0", alpha=0.15, lw=0,
                         label="forecast +-2 sd" if i == 0 else None)
        bot.plot(tt, f, color="#3070c0", lw=1.0, label=f"forecast over the horizon ({sc.dmc.P} samples)" if i == 0 else None)
        bot.plot([t[k]], [f[0]], "o", color="#3070c0", ms=3)
    bot.set_xlabel("t (s)")
    bot.set_ylabel(f"deviation {axis} (mm)")
    bot.legend(fontsize=8, loc="upper right")
    bot.grid(True, alpha=0.25)
    s = sc.sensor
    fig.suptitle(f"Fig. 13: {sc.name}: the master's deviation, its estimate and the forecast "
                 f"(laser {s.rate_hz:g} Hz, {s.latency_ms:g} ms, noise {s.noise_std_mm:g} mm; forecasts replayed)", y=0.985)
    return fig


def fig13_forecast(result, path) -> object:
    """Write fig. 13 as a PNG; returns the path."""
    return _save(draw_fig13_forecast(result), path)


__all__ = ["FILE", "draw_fig13_forecast", "fig13_forecast", "forecast_replay", "forecast_runs"]
