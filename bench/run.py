"""Benchmark our DMC / QDMC against the tools a user would otherwise pick (`make bench`).

One process run measures every entry on the same problem, prints one table and
writes bench/results.json and bench/RESULTS.md (``--smoke``: a few steps of
every entry whose library is importable, nothing written).

The problem (identical for every entry)
    3 independent axes, each a second-order servo (8 Hz, damping 0.7, exact
    ZOH discretisation at 1 ms) followed by a 2-sample measurement delay.
    Reference (paper preset, paper units): x = sin(2 pi k / 2000), y = -0.8,
    z = 0.8; the controller at sample k gets r(k+1..k+P).  P = M = 50,
    Q = 1, R = 0.01, plant and controller start at rest at 0.  DMC model:
    N = 300 samples of the unit step response of servo + delay, diagonal.
    Constrained variant: |du| <= 0.01 per sample and axis, -1.2 <= u <= 1.2,
    over the whole control horizon.

Timing: time.perf_counter_ns around the controller call only (for the peers
the call includes their own prediction update, as ours does).  The closed-loop
wall time also includes the plant simulation and the bookkeeping.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings

import numpy as np
from dualarm.control import DMC, QDMC
from threadpoolctl import threadpool_limits

from equivalence import unconstrained_first_moves
from harness import LABEL, close_loop, have, iteration_stats, quiet_stdout, stats
from kalman_entry import kalman_lines, kalman_paper
from limits_entry import joint_limit_entries, presets_end_to_end
from paper_entry import paper_scenario
from physics_entry import physics_lines, physics_plant
from peers_mpc import DoMPC, PyControlMPC
from peers_qp import CvxpyOSQP, DaqpModel, DaqpSolve, OSQPDirect
from peers_textbook import TextbookDMC
from problem import (
    DOMPC_SAMPLES,
    DU_MAX,
    HERE,
    MID,
    N_MODEL,
    NAX,
    OSQP_CVXPY_DEFAULTS,
    OSQP_SETTINGS,
    PYCONTROL_SAMPLES,
    Q_W,
    R_W,
    SAMPLES,
    U_MAX,
    U_MIN,
    M,
    P,
    reference,
    step_model,
)
from report import equivalence_lines, limits_lines, paper_lines, results_md, table, versions

# ------------------------------------------------------------------ main
ENTRIES = ["dmc", "textbook", "qdmc", "daqp", "daqp-model", "osqp", "osqp-loose", "cvxpy", "do-mpc", "python-control", "paper", "kalman", "limits", "physics"]
LIB = {"osqp": ["osqp"], "osqp-loose": ["osqp"], "cvxpy": ["cvxpy", "osqp"], "do-mpc": ["do_mpc", "casadi"], "python-control": ["control"], "daqp": ["daqp"], "daqp-model": ["daqp"]}
CONSTRAINED = {"qdmc", "daqp", "daqp-model", "osqp", "osqp-loose", "cvxpy", "do-mpc", "python-control"}


def build(name: str, a: np.ndarray, r: np.ndarray):
    lim = (DU_MAX, U_MIN, U_MAX)
    if name == "dmc":
        return DMC(a, P, M, Q=Q_W, R=R_W)
    if name == "qdmc":
        return QDMC(a, P, M, Q=Q_W, R=R_W, du_max=DU_MAX, u_min=U_MIN, u_max=U_MAX)
    if name == "textbook":
        return TextbookDMC(a, P, M, Q_W, R_W)
    if name == "daqp":
        return DaqpSolve(a, P, M, Q_W, R_W, *lim)
    if name == "daqp-model":
        return DaqpModel(a, P, M, Q_W, R_W, *lim)
    if name == "osqp":
        return OSQPDirect(a, P, M, Q_W, R_W, *lim)
    if name == "osqp-loose":
        return OSQPDirect(a, P, M, Q_W, R_W, *lim, settings=OSQP_CVXPY_DEFAULTS)
    if name == "cvxpy":
        return CvxpyOSQP(a, P, M, Q_W, R_W, *lim)
    if name == "do-mpc":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return DoMPC(r, constrained=True)
    if name == "python-control":
        return PyControlMPC(r, constrained=True)
    raise ValueError(name)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=SAMPLES, help="closed-loop samples per entry (default 2000)")
    ap.add_argument("--smoke", action="store_true", help="a few steps of every importable entry; writes nothing")
    ap.add_argument("--only", nargs="+", choices=ENTRIES, metavar="NAME", help=f"run only these entries: {', '.join(ENTRIES)}")
    args = ap.parse_args(argv)
    # every matrix here is small: BLAS threads only add latency (threaded OpenBLAS
    # took milliseconds for a 3x3 LAPACK call on this busy 2-core machine); the
    # same single thread for every entry
    with threadpool_limits(limits=1, user_api="blas"):
        return _main(args)


def _main(args) -> int:
    smoke = args.smoke
    names = list(args.only) if args.only else list(ENTRIES)
    if smoke and not args.only:
        names.remove("paper")
        names.remove("kalman")  # paper with the Kalman bank, repeated: a benchmark, not a smoke test
        names.remove("limits")  # the joint-speed-limited QDMC on paper-orientation: minutes, not a smoke test
        names.remove("physics")  # paper-dynamics end to end, repeated: a benchmark, not a smoke test
        names.remove("python-control")  # 35 s a step
    n = 5 if smoke else args.samples
    missing = {}
    for nm in list(names):
        libs = [m for m in LIB.get(nm, []) if not have(m)]
        if libs:
            names.remove(nm)
            missing[nm] = ", ".join(libs)
    if smoke:
        missing = {}  # smoke: skip silently
    a = step_model()
    assert a[0, 0, 0] == 0.0 and a[1, 0, 0] == 0.0 and a[2, 0, 0] > 0.0
    r = reference(max(n, MID + 1) + P + 2)
    entry_samples = {nm: n for nm in names}
    if "do-mpc" in entry_samples:
        entry_samples["do-mpc"] = min(n, 3 if smoke else DOMPC_SAMPLES)
    if "python-control" in entry_samples:
        entry_samples["python-control"] = min(n, 2 if smoke else PYCONTROL_SAMPLES)

    runs: dict = {}
    setup_s: dict = {}
    DMC(a, P, M, Q=Q_W, R=R_W).step(np.zeros(NAX), r[1 : 1 + P])  # warm-up (first LAPACK calls), so set-up times compare
    load_start = os.getloadavg()
    for nm in [x for x in names if x not in ("paper", "kalman", "limits", "physics")]:
        t0 = time.perf_counter()
        ctrl = build(nm, a, r)
        setup_s[nm] = time.perf_counter() - t0
        with quiet_stdout():  # OSQP prints "Polishing not needed" whatever verbose says
            runs[nm] = close_loop(ctrl, entry_samples[nm], r)
        runs[nm]["fails"] = int(getattr(ctrl, "fails", 0) or getattr(ctrl, "fallbacks", 0))
        if nm == "qdmc":
            runs[nm]["fallbacks"] = ctrl.fallbacks
        if getattr(ctrl, "solver_times", None):
            runs[nm]["inner_solver_median_us"] = float(np.median(ctrl.solver_times) * 1e6)

    eq = unconstrained_first_moves(a, r, names, min(MID, max(n - 1, 1)) if not smoke else 3)

    # constrained closed loops against ours
    if "qdmc" in runs:
        base = runs["qdmc"]
        for nm in [x for x in ENTRIES if x in CONSTRAINED and x != "qdmc"]:
            if nm in runs:
                k = entry_samples[nm]
                d = float(np.max(np.abs(runs[nm]["du"][:k] - base["du"][:k])))
                e_b = runs["qdmc"]["y"][1 : k + 1] - r[1 : k + 1]
                rms_b = float(np.sqrt(np.mean(e_b**2)))
                runs[nm]["vs_ours"] = {"max_du_diff": d, "rms": runs[nm]["rms"], "rms_ours_same_samples": rms_b, "rms_diff": abs(runs[nm]["rms"] - rms_b)}
    paper = paper_scenario() if "paper" in names else None
    kalman = kalman_paper() if "kalman" in names else None
    lim = presets = None
    if "limits" in names:
        lim = joint_limit_entries(repeats=2 if smoke else 5, check_daqp=not smoke)
        presets = None if smoke else presets_end_to_end()
    physics = physics_plant(repeats=3 if smoke else 7) if "physics" in names else None
    load_end = os.getloadavg()

    # -------------------------------------------------------------- report
    rows = []
    for nm in runs:
        ours = "qdmc" if nm in CONSTRAINED else "dmc"
        st = stats(runs[nm]["times"])
        ratio = st["median_us"] / stats(runs[ours]["times"])["median_us"] if ours in runs else None
        rows.append({"entry": nm, "label": LABEL[nm], "constrained": nm in CONSTRAINED, "samples": entry_samples[nm], **st,
                     "closed_loop_s": runs[nm]["closed_loop_s"], "setup_s": setup_s[nm], "x_ours": ratio, "ours": ours,
                     "rms": runs[nm]["rms"], "solver_failures": runs[nm]["fails"], "qp_iterations": iteration_stats(runs[nm]["iterations"]),
                     **({"inner_solver_median_us": runs[nm]["inner_solver_median_us"]} if "inner_solver_median_us" in runs[nm] else {}), **({"vs_ours": runs[nm]["vs_ours"]} if "vs_ours" in runs[nm] else {})})
    lines = table(rows)
    print("\n".join(lines))
    print()
    eq_lines = equivalence_lines(eq, runs)
    print("\n".join(eq_lines))
    if paper:
        print()
        print("\n".join(paper_lines(paper)))
    kal_lines = kalman_lines(kalman) if kalman else []
    if kal_lines:
        print()
        print("\n".join(kal_lines))
    lim_lines = limits_lines(lim, presets) if lim else []
    if lim_lines:
        print()
        print("\n".join(lim_lines))
    phys_lines = physics_lines(physics) if physics else []
    if phys_lines:
        print()
        print("\n".join(phys_lines))
    print(f"\nload average (1, 5, 15 min): {' '.join(f'{v:.1f}' for v in load_start)} at the start, "
          f"{' '.join(f'{v:.1f}' for v in load_end)} at the end ({os.cpu_count()} cores)")
    for nm, libs in missing.items():
        print(f"skipped {nm}: {libs} not importable")
    vers = versions()
    print()
    print("versions: " + ", ".join(f"{k} {v}" for k, v in vers.items() if v))
    if smoke:
        return 0
    meta = {"python": platform.python_version(), "machine": platform.machine(), "processor": platform.processor(),
            "samples": n, "do_mpc_samples": entry_samples.get("do-mpc"), "python_control_samples": entry_samples.get("python-control"),
            "P": P, "M": M, "N": N_MODEL, "Q": Q_W, "R": R_W, "du_max": DU_MAX, "u_box": [U_MIN, U_MAX],
            "osqp_settings": OSQP_SETTINGS, "entries": names, "skipped": missing, "versions": vers,
            "load_average": {"start": list(load_start), "end": list(load_end)}, "cpus": os.cpu_count()}
    out = {"meta": meta, "results": rows, "equivalence": eq, "paper_scenario": paper, "paper_kalman": kalman, "joint_speed_limits": lim, "constrained_presets": presets, "physics_plant": physics}
    (HERE / "results.json").write_text(json.dumps(out, indent=2, default=float) + "\n")
    (HERE / "RESULTS.md").write_text(results_md(meta, lines, eq_lines, paper, missing, rows, eq, lim_lines, phys_lines, kal_lines) + "\n")
    print(f"\nwrote {HERE / 'results.json'} and {HERE / 'RESULTS.md'}")
    import sweep_bench  # the sweep entries: a section of their own in RESULTS.md (rerun on a full run, else kept)

    sweep_bench.after_bench(rerun=not args.only)
    return 0


if __name__ == "__main__":
    sys.exit(main())
