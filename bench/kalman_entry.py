"""The paper scenario with the Kalman bank as the estimator (``sensor.estimator = "kalman"``) against its own "hold".

What "the fused loop on paper" means here: one controller's closed-loop
run of ``paper`` in the fused engine (``run_loop``), the cell and the
identified step response built once beforehand (as the bench's other
"fused loop" figures), for each of the preset's controllers (DMC, PID);
beside it ``simulate()`` end to end (building the cell, identification, both
runs, metrics; ``workers=1``, so its CPU time is one thread's).  The two
estimators are measured interleaved, repeat by repeat, in CPU time
(``time.process_time``): the machine is shared, wall time says more about the
others' load than about the code.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

ESTIMATORS = ("hold", "kalman")


def kalman_paper(repeats: int = 7) -> dict:
    from dualarm import load_scenario, simulate
    from dualarm.sim.cell import build_cell
    from dualarm.sim.closed_loop import make_controller, run_loop
    from dualarm.sim.identify import identify_step_response

    scs = {e: load_scenario("paper").with_overrides({"sensor.estimator": e}) for e in ESTIMATORS}
    base = scs["hold"]
    sim_s = base.samples * base.timing.period_s
    d = base.dmc
    cells = {e: build_cell(scs[e]) for e in ESTIMATORS}
    c0 = cells["hold"]
    a = identify_step_response(c0.slave_plant(), c0.q_slave_home, d.model_length, d.identification_step_mm * 1e-3, c0.T_w_task[:3, :3],
                               outputs="position", step_rad=math.radians(d.identification_step_deg))
    names = list(base.run.controllers)
    for e in ESTIMATORS:  # warm: numba's cached kernels loaded, the PID tuned (remembered per model)
        simulate(scs[e], workers=1)
    loop = {e: {n: [] for n in names} for e in ESTIMATORS}
    e2e = {e: [] for e in ESTIMATORS}
    load0 = os.getloadavg()
    for _ in range(repeats):
        for e in ESTIMATORS:
            for n in names:
                ctrl = make_controller(n, cells[e], a)
                t0 = time.process_time()
                run_loop(cells[e], ctrl, n, scs[e].seed, "position", engine="fused")
                loop[e][n].append(time.process_time() - t0)
            t0 = time.process_time()
            simulate(scs[e], workers=1)
            e2e[e].append(time.process_time() - t0)
    load1 = os.getloadavg()
    out = {"simulated_s": sim_s, "repeats": repeats, "controllers": names, "load_average": [load0[0], load1[0]], "estimators": {}}
    for e in ESTIMATORS:
        lp = {n: float(np.median(v)) for n, v in loop[e].items()}
        m = float(np.median(e2e[e]))
        out["estimators"][e] = {"loop_cpu_s": lp, "loop_realtime": {n: sim_s / v for n, v in lp.items()},
                                "end_to_end_cpu_s": m, "end_to_end_realtime": sim_s / m,
                                "loop_cpu_s_all": loop[e], "end_to_end_cpu_s_all": e2e[e]}
    k, h = out["estimators"]["kalman"], out["estimators"]["hold"]
    out["bank_us_per_sample"] = {n: (k["loop_cpu_s"][n] - h["loop_cpu_s"][n]) / base.samples * 1e6 for n in names}
    return out


def kalman_lines(p) -> list[str]:
    n = p["controllers"]
    out = [(f"paper, estimator kalman against hold: CPU time, median of {p['repeats']} interleaved repeats, load average "
            f"{p['load_average'][0]:.1f} -> {p['load_average'][1]:.1f} ({os.cpu_count()} cores); {p['simulated_s']:.1f} s simulated")]
    for e, r in p["estimators"].items():
        loops = ", ".join(f"{c} {1e3 * r['loop_cpu_s'][c]:.1f} ms = {r['loop_realtime'][c]:.1f}x" for c in n)
        out.append(f"  {e:6s}  fused loop per controller (cell cached): {loops}; simulate() end to end (workers=1): "
                   f"{1e3 * r['end_to_end_cpu_s']:.1f} ms = {r['end_to_end_realtime']:.1f}x real time")
    out.append("  the bank's cost in the fused loop (kalman - hold): " + ", ".join(f"{c} {v:.1f} us a sample" for c, v in p["bank_us_per_sample"].items()))
    return out


if __name__ == "__main__":
    print("\n".join(kalman_lines(kalman_paper())))
