"""Running an entry: the closed loop against the plant, step-time statistics, library checks."""

from __future__ import annotations

import importlib
import sys
import time
import warnings

import numpy as np
from dualarm.control import DMC

from problem import NAX, P, Plant


# ------------------------------------------------------------ the runner
def close_loop(ctrl, n: int, r: np.ndarray) -> dict:
    """Closed loop on the exact plant; returns per-step controller times (us) and the trajectories."""
    plant = Plant()
    if isinstance(ctrl, DMC):
        ctrl.reset(np.zeros(NAX), np.zeros(NAX))  # ours: at rest at y0 = 0 with u0 = 0
    else:
        ctrl.reset()
    needs_state = getattr(ctrl, "needs_state", False)
    times = np.empty(n)
    iters = np.full(n, np.nan)  # the solver's iterations a step, where it reports them (last_iterations)
    du = np.empty((n, NAX))
    u_hist = np.empty((n, NAX))
    y_hist = np.empty((n + 1, NAX))
    t_total = time.perf_counter()
    for k in range(n):
        y = plant.y
        y_hist[k] = y
        arg = plant.state if needs_state else y
        ref = r[k + 1 : k + 1 + P]
        t0 = time.perf_counter_ns()
        u = ctrl.step(arg, ref)
        times[k] = (time.perf_counter_ns() - t0) * 1e-3
        it = getattr(ctrl, "last_iterations", None)
        if it is not None:
            iters[k] = it
        du[k] = ctrl.last_move
        u_hist[k] = u
        plant.step(u)
    y_hist[n] = plant.y
    total = time.perf_counter() - t_total
    err = y_hist[1:] - r[1 : n + 1]
    return {
        "times": times,
        "iterations": iters,
        "du": du,
        "u": u_hist,
        "y": y_hist,
        "closed_loop_s": total,
        "rms": float(np.sqrt(np.mean(err**2))),
        "rms_axes": np.sqrt(np.mean(err**2, axis=0)).tolist(),
    }


#: the control period of every entry (s): a step longer than this misses its deadline
PERIOD_S = 1e-3


def stats(times: np.ndarray) -> dict:
    """Step-time statistics of ``times`` (us), with the deadline monitor: the fraction of steps longer than the period."""
    return {
        "median_us": float(np.median(times)),
        "p99_us": float(np.percentile(times, 99)),
        "max_us": float(times.max()),
        "max_after_first_us": float(times[1:].max()) if times.size > 1 else float("nan"),
        "worst_sample": int(np.argmax(times)),
        "over_period_fraction": float(np.mean(times > PERIOD_S * 1e6)),
    }


def iteration_stats(iters) -> dict | None:
    """The QP iterations a step: median, p99, max, max after the first sample (None: the entry reports none)."""
    it = np.asarray(iters, dtype=float)
    if it.size == 0 or np.all(np.isnan(it)):
        return None
    ok = it[~np.isnan(it)]
    rest = it[1:][~np.isnan(it[1:])]
    return {"median": float(np.median(ok)), "p99": float(np.percentile(ok, 99)), "max": int(ok.max()),
            "max_after_first": int(rest.max()) if rest.size else None}


def iteration_text(st) -> str:
    """``median / p99 / max k>0`` of :func:`iteration_stats` ("-" for none)."""
    if not st:
        return "-"
    mk = "-" if st.get("max_after_first") is None else f"{st['max_after_first']}"
    return f"{st['median']:.0f} / {st['p99']:.0f} / {mk}"


def have(mod: str) -> bool:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # do-mpc warns about its optional features on import
            importlib.import_module(mod)
        return True
    except Exception:
        return False


def version(mod: str) -> str | None:
    try:
        from importlib.metadata import version as v

        return v(mod)
    except Exception:
        return None


# ------------------------------------------------------------ equivalence
class quiet_stdout:
    """Silence C-level prints on fd 1 (OSQP's polishing message ignores verbose=False)."""

    def __enter__(self):
        import os

        sys.stdout.flush()
        self._os = os
        self._saved = os.dup(1)
        self._null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self._null, 1)

    def __exit__(self, *exc):
        os = self._os
        os.dup2(self._saved, 1)
        os.close(self._saved)
        os.close(self._null)
        return False


#: the table's name of every entry
LABEL = {
    "dmc": "ours DMC.step",
    "textbook": "textbook numpy DMC",
    "qdmc": "ours QDMC.step",
    "daqp": "daqp.solve from scratch",
    "daqp-model": "daqp.Model persistent",
    "osqp": "OSQP direct (update, warm)",
    "osqp-loose": "OSQP direct, cvxpy's default eps",
    "cvxpy": "cvxpy + OSQP (DPP, warm)",
    "do-mpc": "do-mpc (CasADi + IPOPT)",
    "python-control": "python-control optimal (SLSQP)",
}
