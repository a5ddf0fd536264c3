"""paper-dynamics end to end: the paper's experiment on the physics plant (both Puma 560 in MuJoCo), as a real-time factor.

``simulate(load_scenario("paper-dynamics"))`` as shipped (DMC and PID):
the first call in the process (numba's cached kernels loaded, the cell
built, the step response identified on the physics plant, the PID tuned on
it, the arms' MuJoCo models compiled, the master's run computed), then
repeated calls with the process's caches (cell, model, arms, master run:
what a study of one cell pays a run) interleaved with calls that keep
nothing (``dualarm.sim.cell_cache.uncached``; the PID tuning and the
controllers' gains stay remembered per model, as in any process); CPU time
(``time.process_time``) and wall time, medians.  Also each controller alone
(cached) and the loop's share.  Run alone: ``python bench/physics_entry.py``.
"""

from __future__ import annotations

import os
import statistics
import time


def _timed(fn) -> tuple[float, float]:
    c, w = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - c, time.perf_counter() - w


def physics_plant(repeats: int = 7) -> dict:
    from dualarm import load_scenario, simulate
    from dualarm.sim.cell_cache import uncached

    preset = "paper-dynamics"
    load_start = os.getloadavg()
    sc = load_scenario(preset)
    sim_s = sc.samples * sc.timing.period_s
    first = _timed(lambda: simulate(load_scenario(preset)))

    def cold():
        with uncached():
            simulate(load_scenario(preset))

    cached, fresh = [], []
    for _ in range(repeats):  # interleaved: both see the same load
        cached.append(_timed(lambda: simulate(load_scenario(preset))))
        fresh.append(_timed(cold))
    alone = {}
    for name in sc.run.controllers:
        alone[name] = statistics.median(_timed(lambda n=name: simulate(sc, controllers=[n]))[0] for _ in range(repeats))
    res = simulate(sc)
    loop = {n: float(sum(r.step_time_s)) for n, r in res.runs.items()}  # the controllers' own steps inside the loop

    def med(xs, i):
        return float(statistics.median(x[i] for x in xs))

    out = {
        "preset": preset, "simulated_s": sim_s, "controllers": list(sc.run.controllers), "repeats": repeats,
        "first_cpu_s": first[0], "first_wall_s": first[1],
        "cached_cpu_s": med(cached, 0), "cached_wall_s": med(cached, 1),
        "uncached_cpu_s": med(fresh, 0), "uncached_wall_s": med(fresh, 1),
        "per_controller_cached_cpu_s": alone, "controller_steps_s": loop,
        "load_average": {"start": list(load_start), "end": list(os.getloadavg())},
    }
    out["cached_realtime_cpu"] = sim_s / out["cached_cpu_s"]
    out["uncached_realtime_cpu"] = sim_s / out["uncached_cpu_s"]
    return out


def physics_lines(p) -> list[str]:
    """The entry's lines for the table printout and RESULTS.md."""
    s = p["simulated_s"]
    la = p["load_average"]
    alone = ", ".join(f"{n} alone {1e3 * t:.0f} ms = {s / t:.1f}x" for n, t in p["per_controller_cached_cpu_s"].items())
    return [
        (f"{p['preset']}: simulate(load_scenario(\"{p['preset']}\")) end to end ({' + '.join(p['controllers'])}, {s:.1f} s simulated), "
         f"CPU time, median of {p['repeats']} interleaved:"),
        (f"  cached (cell, model, arms, master run kept)  {1e3 * p['cached_cpu_s']:6.0f} ms = {p['cached_realtime_cpu']:5.1f}x real time "
         f"(wall {1e3 * p['cached_wall_s']:.0f} ms); {alone}"),
        (f"  nothing kept (uncached)                     {1e3 * p['uncached_cpu_s']:6.0f} ms = {p['uncached_realtime_cpu']:5.1f}x real time "
         f"(wall {1e3 * p['uncached_wall_s']:.0f} ms)"),
        (f"  first call in the process                   {1e3 * p['first_cpu_s']:6.0f} ms (wall {1e3 * p['first_wall_s']:.0f} ms: "
         "numba's cached kernels loaded, the PID tuned on the physics plant's step response)"),
        f"  load average (1 min) {la['start'][0]:.1f} at its start, {la['end'][0]:.1f} at its end",
    ]


if __name__ == "__main__":
    print("\n".join(physics_lines(physics_plant())))
