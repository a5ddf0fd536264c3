"""Benchmarks of our controllers and of the closed loop (not tests; `make bench`).

Prints one table and writes bench/results.json and bench/RESULTS.md.  Every
figure comes from this one process run: medians and p99 of per-call times
(perf_counter_ns), and ratios between them.

Problem (as in the paper, 3 axes): second-order servo per axis (8 Hz, damping
0.7, 1 ms), P = M = 50, 2000 samples of the paper's reference.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from dualarm.control import DMC, PID, QDMC
from dualarm.robot import servo_discretisation

HERE = Path(__file__).resolve().parent


def servo_model(N: int = 300) -> np.ndarray:
    phi, gam = servo_discretisation(2 * np.pi * 8.0, 0.7, 1e-3)
    x = np.zeros(2)
    s = np.empty(N)
    for i in range(N):
        x = phi @ x + gam
        s[i] = x[0]
    a = np.zeros((N, 3, 3))
    for i in range(3):
        a[:, i, i] = s
    return a


def reference(n: int, P: int) -> np.ndarray:
    k = np.arange(1, n + P + 2)
    r = np.zeros((k.size, 3))
    r[:, 0] = 0.1 * np.sin(2 * np.pi * k / 2000)
    r[:, 1] = -0.08
    r[:, 2] = 0.08
    return r


def time_controller(ctrl, a: np.ndarray, n: int, P: int) -> dict:
    """Closed loop against the exact linear model; per-step controller times (us)."""
    N = a.shape[0]
    r = reference(n, P)
    ctrl.reset(np.zeros(3), np.zeros(3))
    moves = np.zeros((n + N, 3))
    times = np.empty(n)
    y = np.zeros(3)
    t_total = time.perf_counter()
    for k in range(n):
        t0 = time.perf_counter_ns()
        ctrl.step(y, r[k + 1 : k + 1 + P])
        times[k] = (time.perf_counter_ns() - t0) * 1e-3
        moves[k] = ctrl.last_move
        # exact plant output at k+1: sum_i a_i du(k-i), tail held
        lo = max(0, k + 1 - N)
        d = moves[lo : k + 1][::-1]
        y = np.einsum("ioj,ij->o", a[: d.shape[0]], d) + (a[-1] @ moves[:lo].sum(0) if lo else 0.0)
    total = time.perf_counter() - t_total
    return {
        "median_us": float(np.median(times)),
        "p99_us": float(np.percentile(times, 99)),
        "max_us": float(times.max()),
        "closed_loop_s": total,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2000, help="closed-loop samples per controller")
    ap.add_argument("--smoke", action="store_true", help="a few steps only (CI smoke check); writes nothing")
    args = ap.parse_args()
    n = 20 if args.smoke else args.samples
    P = M = 50
    a = servo_model()
    rows = {
        "DMC.step": time_controller(DMC(a, P, M, R=3.0), a, n, P),
        "QDMC.step (du_max 1 mm, box 0.2 m)": time_controller(
            QDMC(a, P, M, R=3.0, du_max=1e-3, u_min=-0.2, u_max=0.2), a, n, P
        ),
        "PID.step": time_controller(PID(6.2, 95.0, 0.043, 1e-3, n_axes=3), a, n, P),
    }
    if not args.smoke:
        from dualarm import load_scenario, simulate

        sc = load_scenario("paper")
        t0 = time.perf_counter()
        res = simulate(sc, controllers=["dmc"])
        wall = time.perf_counter() - t0
        sim_s = sc.timing.samples * sc.timing.period_s
        rows["paper scenario, DMC, both arms (incl. set-up)"] = {"wall_s": wall, "realtime_factor": sim_s / wall}
    base = rows["DMC.step"]["median_us"]
    print(f"{'case':48s} {'median us':>10s} {'p99 us':>9s} {'max us':>9s} {'x DMC':>7s}")
    for name, r in rows.items():
        if "median_us" in r:
            print(f"{name:48s} {r['median_us']:10.1f} {r['p99_us']:9.1f} {r['max_us']:9.1f} {r['median_us'] / base:7.2f}")
        else:
            print(f"{name:48s} wall {r['wall_s']:.2f} s, {r['realtime_factor']:.2f}x real time")
    if args.smoke:
        return
    meta = {"python": platform.python_version(), "machine": platform.machine(), "samples": n, "P": P, "M": M}
    (HERE / "results.json").write_text(json.dumps({"meta": meta, "results": rows}, indent=2) + "\n")
    lines = ["# Benchmark results", "", f"One run, {n} samples, P = M = {P}, Python {meta['python']}.", "",
             "| case | median (us) | p99 (us) | max (us) | x DMC |", "| --- | --- | --- | --- | --- |"]
    for name, r in rows.items():
        if "median_us" in r:
            lines.append(f"| {name} | {r['median_us']:.1f} | {r['p99_us']:.1f} | {r['max_us']:.1f} | {r['median_us'] / base:.2f} |")
        else:
            lines.append(f"| {name} | wall {r['wall_s']:.2f} s | {r['realtime_factor']:.2f}x real time | | |")
    (HERE / "RESULTS.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
