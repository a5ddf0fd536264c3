"""The paper scenario end to end: both arms, IK every sample, both loop engines."""

from __future__ import annotations

import math
import time

import numpy as np

from harness import stats


# ------------------------------------------------------------ the paper scenario
def paper_scenario() -> dict:
    from dualarm import load_scenario, simulate
    from dualarm.report.metrics import without_timing
    from dualarm.sim.cell import build_cell
    from dualarm.sim.closed_loop import make_controller, run_loop
    from dualarm.sim.identify import identify_step_response

    sc = load_scenario("paper")
    sim_s = sc.samples * sc.timing.period_s
    from dualarm.control import tune_pid

    # the first run loads numba's cached kernels and tunes the PID (remembered per model after it)
    t0 = time.perf_counter()
    first = simulate(sc)
    wall_first = time.perf_counter() - t0
    a00 = np.ascontiguousarray(first.step_response[:, 0, 0])
    t0 = time.perf_counter()
    tune_pid(a00, sc.timing.period_s)
    tune_s = time.perf_counter() - t0
    # simulate() with its default workers (the controllers' fused runs in threads) and with workers=1, interleaved: wall and CPU
    ends: dict = {None: ([], []), 1: ([], [])}
    for _ in range(5):
        for w in (None, 1):
            t0, c0 = time.perf_counter(), time.process_time()
            r = simulate(sc, workers=w)
            ends[w][0].append(time.perf_counter() - t0)
            ends[w][1].append(time.process_time() - c0)
            if w is None:
                res_default = r
    wall = float(np.median(ends[None][0]))
    t0 = time.perf_counter()
    res_python = simulate(sc, engine="python")
    wall_py = time.perf_counter() - t0
    d = sc.dmc
    t0 = time.perf_counter()
    cell = build_cell(sc)
    t1 = time.perf_counter()
    a = identify_step_response(cell.slave_plant(), cell.q_slave_home, d.model_length, d.identification_step_mm * 1e-3, cell.T_w_task[:3, :3],
                               outputs="position", step_rad=math.radians(d.identification_step_deg))
    t2 = time.perf_counter()
    loops = {}
    for engine in ("python", "compiled"):
        walls, runs = [], []
        for _ in range(1 if engine == "python" else 5):
            ctrl = make_controller("dmc", cell, a)
            t3 = time.perf_counter()
            runs.append(run_loop(cell, ctrl, "dmc", sc.seed, "position", engine=engine))
            walls.append(time.perf_counter() - t3)
        st = np.asarray(runs[-1].step_time_s) * 1e6
        loop = float(np.median(walls))
        loops[engine] = {
            "repeats": len(walls),
            "loop_wall_s": loop,
            "loop_realtime": sim_s / loop,
            "loop_per_sample_us": loop / st.size * 1e6,
            "controller_in_loop": stats(st),
            "controller_share_of_loop": float(st.sum() * 1e-6 / loop),
            "run": runs[-1],
        }
    rp, rc = loops["python"].pop("run"), loops["compiled"].pop("run")
    fields = ("reference", "actual", "predicted", "command", "q_slave", "q_master", "deviation_estimate", "orientation_error_rad")
    max_diff = max(float(np.nanmax(np.abs(getattr(rp, f) - getattr(rc, f)))) for f in fields)

    def rel_diff(x, y):
        if isinstance(x, dict):
            return max([rel_diff(x[k], y[k]) for k in x] or [0.0])
        if isinstance(x, float):
            return abs(x - y) / max(abs(y), 1e-12)
        return 0.0

    metrics_diff = rel_diff(without_timing(res_default.metrics), without_timing(res_python.metrics))
    return {
        "simulated_s": sim_s,
        "controllers": list(sc.run.controllers),
        "end_to_end_first_wall_s": wall_first,
        "pid_tuning_s": tune_s,
        "end_to_end_wall_s": wall,
        "end_to_end_realtime": sim_s / wall,
        "end_to_end_cpu_s": float(np.median(ends[None][1])),
        "end_to_end_serial_wall_s": float(np.median(ends[1][0])),
        "end_to_end_serial_cpu_s": float(np.median(ends[1][1])),
        "end_to_end_python_wall_s": wall_py,
        "build_cell_s": t1 - t0,
        "identify_s": t2 - t1,
        "engines": loops,
        "speedup_compiled": loops["python"]["loop_wall_s"] / loops["compiled"]["loop_wall_s"],
        "max_abs_diff_runs": max_diff,
        "max_rel_diff_metrics": metrics_diff,
    }
