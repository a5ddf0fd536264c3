"""QDMC with the slave's joint-speed limits in the fused loop (`paper-orientation`), and the two constrained presets end to end.

The entries ``qdmc-pose`` and ``qdmc-position``: the 6D pose QDMC (the
preset's 50 moves in 15 blocks, ``dmc.qdmc_move_blocks``: 90 variables, 90
move-limit rows and 90 joint-speed rows |J(q)^-1 B du| <= g, one per block,
G changed every sample) and the position QDMC (45 variables) on the
``paper-orientation`` preset, run by the fused loop
(``engine="fused"``) several times.  Their step times are the fused loop's
own per-sample clock around the controller step (the Jacobian, G = J^-1 B and
the QP sample), pooled over the repeats.  The QP's answers are checked
against daqp on the same QPs: one stepwise run records every sample's input
(measurement, reference, G) and the planned moves, and a ``solver="daqp"``
QDMC replays them (sample by sample, the same QP each time).
"""

from __future__ import annotations

import math
import resource
import time

import numpy as np
from harness import stats

REPEATS = 5
PERIOD_S = 1e-3


def _model(cell, outputs: str) -> np.ndarray:
    from dualarm.sim.identify import identify_step_response

    d = cell.scenario.dmc
    return identify_step_response(cell.slave_plant(), cell.q_slave_home, d.model_length, d.identification_step_mm * 1e-3,
                                  cell.T_w_task[:3, :3], outputs=outputs, step_rad=math.radians(d.identification_step_deg))


def _vs_daqp(cell, name: str, a: np.ndarray) -> dict:
    """Largest |planned move (dual) - planned move (daqp)| over every sample of a closed loop, on the same QPs."""
    from dualarm.control import QDMC
    from dualarm.sim.closed_loop import make_controller, qdmc_limits, run_loop

    ctrl = make_controller(name, cell, a)
    rec: list = []
    step = ctrl.step

    def recording_step(y, r):
        G = None if ctrl._G is None else ctrl._G.copy()
        u = step(y, r)
        rec.append((np.array(y, dtype=float), np.array(r, dtype=float), G, ctrl.planned_moves.copy()))
        return u

    reset = ctrl.reset
    y0 = []

    def recording_reset(y, u):
        y0.append((np.array(y, dtype=float), np.array(u, dtype=float)))
        reset(y, u)

    ctrl.step, ctrl.reset = recording_step, recording_reset
    outputs = "pose" if name.endswith(":pose") else "position"
    run_loop(cell, ctrl, name, cell.scenario.seed, outputs, engine="stepwise")
    d = cell.scenario.dmc
    ref = QDMC(a, d.P, d.M, Q=d.Q, R=d.R, h=d.h, alpha=d.alpha, solver="daqp", **qdmc_limits(cell, a.shape[1]))
    ref.reset(*y0[-1])
    worst = first = 0.0
    for y, r, G, dU in rec:
        if G is not None:
            ref.update_move_matrix(G)
        ref.step(y, r)
        diff = np.abs(ref.planned_moves - dU)
        worst = max(worst, float(diff.max()))
        first = max(first, float(diff[0].max()))
    return {"samples": len(rec), "max_abs_diff_moves": worst, "max_abs_diff_first_move": first, "daqp_fallbacks": ref.fallbacks}


def joint_limit_entries(repeats: int = REPEATS, check_daqp: bool = True) -> dict:
    """The two QDMC entries with joint-speed limits on paper-orientation (fused loop)."""
    from dualarm import load_scenario
    from dualarm.sim.cell import build_cell
    from dualarm.sim.closed_loop import make_controller, run_loop

    sc = load_scenario("paper-orientation")
    cell = build_cell(sc)
    sim_s = cell.samples * cell.period_s
    out = {}
    for name in ("qdmc:pose", "qdmc:position"):
        outputs = "pose" if name.endswith(":pose") else "position"
        a = _model(cell, outputs)
        run_loop(cell, make_controller(name, cell, a), name, sc.seed, outputs, engine="fused")  # loads the kernels
        times, walls, cpus, iters, preempted = [], [], [], [], 0
        for _ in range(repeats):
            ctrl = make_controller(name, cell, a)
            cs0 = resource.getrusage(resource.RUSAGE_SELF).ru_nivcsw
            t0, c0 = time.perf_counter(), time.process_time()
            run = run_loop(cell, ctrl, name, sc.seed, outputs, engine="fused")
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            preempted += resource.getrusage(resource.RUSAGE_SELF).ru_nivcsw - cs0
            st = np.asarray(run.step_time_s) * 1e6
            times.append(st)
            iters.append(run.controller_stats["qp_iterations"])
        t = np.concatenate(times)
        loop = float(np.median(walls))
        e = {
            "preset": sc.name, "controller": name, "repeats": repeats, "samples": int(t.size), **stats(t),
            # the worst sample but the first of each run (its cold working set)
            "max_after_first_us": float(max(x[1:].max() for x in times)),
            "over_period_fraction": float(np.mean(t > PERIOD_S * 1e6)),
            "over_period_steps": int(np.sum(t > PERIOD_S * 1e6)),
            # how often the scheduler took the CPU away during the runs (involuntary context switches): a step that
            # holds one of them is the machine's load, not the controller's work
            "preemptions": int(preempted),
            "loop_wall_s": loop, "loop_realtime": sim_s / loop, "loop_cpu_s": float(np.median(cpus)),
            "qp_iterations": iters[-1],
            "qp_iterations_median_of_runs": float(np.median([i["median"] for i in iters])),
            "fallbacks": int(run.controller_stats["qp_fallbacks"]),
        }
        if check_daqp:
            e["vs_daqp"] = _vs_daqp(cell, name, a)
        out[name] = e
    return out


def presets_end_to_end(repeats: int = 5) -> dict:
    """paper-limited and paper-orientation: simulate() end to end as real-time factors, its controllers in threads and one after another.

    ``simulate(sc)`` with its default ``workers`` (the fused runs in threads, one a CPU) and
    ``simulate(sc, workers=1)`` (one after another), interleaved; each with its wall time (what the
    real-time factor is of) and its CPU time (of every thread of the process: what the runs cost).
    """
    from dualarm import load_scenario, simulate
    from dualarm.sim.runs import default_workers

    out = {}
    for preset in ("paper-limited", "paper-orientation"):
        sc = load_scenario(preset)
        sim_s = sc.samples * sc.timing.period_s
        simulate(sc)  # kernels, the PID tuning
        simulate(sc, workers=1)
        times: dict = {None: ([], []), 1: ([], [])}
        for _ in range(repeats):
            for w in (None, 1):
                t0, c0 = time.perf_counter(), time.process_time()
                r = simulate(sc, engine="fused", workers=w)
                times[w][0].append(time.perf_counter() - t0)
                times[w][1].append(time.process_time() - c0)
                if w is None:
                    res = r
        wall, wall1 = float(np.median(times[None][0])), float(np.median(times[1][0]))
        ctrl = {}
        for name, c in res.metrics["controllers"].items():
            lim = c.get("limits", {})
            ctrl[name] = {"step_median_us": c["step_time_us"]["median"], "step_p99_us": c["step_time_us"]["p99"],
                          "step_max_after_first_us": c["step_time_us"]["max_after_first"],
                          "over_period_fraction": c["step_time_us"]["over_period_fraction"],
                          "qp_iterations": lim.get("qp_iterations"),
                          "speed_violations": lim.get("speed_violations"), "joint_speed_violations": lim.get("joint_speed_violations")}
        out[preset] = {"controllers": list(res.runs), "repeats": repeats, "workers": default_workers(len(res.runs)),
                       "simulate_wall_s": wall, "simulate_realtime": sim_s / wall, "simulate_cpu_s": float(np.median(times[None][1])),
                       "simulate_serial_wall_s": wall1, "simulate_serial_realtime": sim_s / wall1,
                       "simulate_serial_cpu_s": float(np.median(times[1][1])), "per_controller": ctrl}
    return out


__all__ = ["joint_limit_entries", "presets_end_to_end"]
