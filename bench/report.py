"""The benchmark's table, RESULTS.md and results.json."""

from __future__ import annotations

import platform

from harness import LABEL, iteration_text, version
from problem import DU_MAX, N_MODEL, OSQP_TOL, Q_W, R_W, U_MAX, U_MIN, UNCON_TOL, P


def table(rows) -> list[str]:
    head = (f"{'entry':34s} {'problem':7s} {'samples':>7s} {'median us':>11s} {'p99 us':>11s} {'max us':>11s} {'max k>0':>11s} "
            f"{'> 1 ms':>7s} {'QP it med/p99/max k>0':>22s} {'loop s':>7s} {'x ours':>9s} {'RMS err':>8s} {'fails':>5s}")
    out = [head, "-" * len(head)]
    for r in rows:
        x = f"{r['x_ours']:9.2f}" if r["x_ours"] is not None else "        -"
        prob = "constr" if r["constrained"] else "uncon"
        out.append(f"{r['label']:34s} {prob:7s} {r['samples']:7d} {r['median_us']:11.1f} {r['p99_us']:11.1f} {r['max_us']:11.1f} "
                   f"{r['max_after_first_us']:11.1f} {_pct(r['over_period_fraction']):>7s} {iteration_text(r.get('qp_iterations')):>22s} "
                   f"{r['closed_loop_s']:7.2f} {x} {r['rms']:8.5f} "
                   f"{r['solver_failures']:5d}")
    out.append("x ours: median over ours' median (DMC.step for unconstrained rows, QDMC.step for constrained rows); "
               "max k>0: worst sample but the first; > 1 ms: steps longer than the 1 ms control period (the deadline monitor); "
               "QP it: the solver's iterations a step (daqp and ours: active-set iterations, ours summed over its axis QPs; OSQP: ADMM; "
               "IPOPT and SLSQP: theirs; "
               "- for the unconstrained entries); fails: solves not reported optimal (ours: fallbacks).")
    return out


def _pct(f) -> str:
    return "-" if f is None else f"{100 * f:.2f} %"


def limits_lines(lim, presets) -> list[str]:
    """The joint-speed-limited QDMC entries (paper-orientation, fused loop) and the two constrained presets end to end."""
    out = []
    if lim:
        head = (f"{'entry (paper-orientation, fused)':34s} {'samples':>7s} {'median us':>10s} {'p99 us':>9s} {'max us':>9s} {'max k>0':>9s} "
                f"{'> 1 ms':>7s} {'QP it med/p99/max k>0':>22s} {'loop':>10s} {'vs daqp':>9s}")
        out += [head, "-" * len(head)]
        for name, e in lim.items():
            it = e["qp_iterations"]
            its = f"{it['median']:.0f} / {it['p99']:.0f} / {it['max_after_first']}"
            vd = e.get("vs_daqp", {}).get("max_abs_diff_moves")
            out.append(f"{name + ' + joint speeds':34s} {e['samples']:7d} {e['median_us']:10.1f} {e['p99_us']:9.1f} {e['max_us']:9.1f} "
                       f"{e['max_after_first_us']:9.1f} {_pct(e['over_period_fraction']):>7s} {its:>22s} "
                       f"{e['loop_realtime']:8.1f}x {'-' if vd is None else f'{vd:.1e}':>9s}")
        out.append("Pooled over the repeats (each a fresh controller); max k>0: worst sample but each run's first (its cold working set); "
                   "QP it: iterations a sample (last run); loop: simulated s per wall s of the fused run; vs daqp: largest |planned move "
                   "- daqp's| over every sample of a closed loop, daqp replaying the same QPs (m, bound 1e-8).")
        out.append("Loop wall / CPU time (median of the repeats): " + "; ".join(
            f"{n} {1e3 * e['loop_wall_s']:.1f} / {1e3 * e['loop_cpu_s']:.1f} ms" for n, e in lim.items() if "loop_cpu_s" in e))
        out.append("Steps over the period and the scheduler's preemptions of the process during those runs (involuntary context "
                   "switches; each one that lands in a step adds a time slice of the machine's other work to it): "
                   + "; ".join(f"{n} {e['over_period_steps']} steps, {e['preemptions']} preemptions" for n, e in lim.items()))
    for preset, p in (presets or {}).items():
        per = ", ".join(f"{n} median {c['step_median_us']:.1f} us (p99 {c['step_p99_us']:.1f}, max k>0 {c['step_max_after_first_us']:.1f}, "
                        f"> 1 ms {_pct(c['over_period_fraction'])}, QP it {iteration_text(c.get('qp_iterations'))}, "
                        f"speed / joint-speed violations {c['speed_violations']} / {c['joint_speed_violations']})"
                        for n, c in p["per_controller"].items())
        cpu = f" (CPU {1e3 * p['simulate_cpu_s']:.0f} ms)" if "simulate_cpu_s" in p else ""
        if "simulate_serial_wall_s" in p:  # the controllers' runs in threads (the default) and one after another
            out.append(f"{preset}: simulate() end to end, fused ({' + '.join(p['controllers'])}), median of {p['repeats']} interleaved: "
                       f"{p['workers']} threads {1e3 * p['simulate_wall_s']:.0f} ms wall (CPU of all threads {1e3 * p['simulate_cpu_s']:.0f} ms) = "
                       f"{p['simulate_realtime']:.1f}x real time; one after another (workers=1) {1e3 * p['simulate_serial_wall_s']:.0f} ms wall "
                       f"(CPU {1e3 * p['simulate_serial_cpu_s']:.0f} ms) = {p['simulate_serial_realtime']:.1f}x; {per}")
            continue
        out.append(f"{preset}: simulate() end to end, fused ({' + '.join(p['controllers'])}): {1e3 * p['simulate_wall_s']:.0f} ms{cpu} = "
                   f"{p['simulate_realtime']:.1f}x real time; {per}")
    return out


def equivalence_lines(eq, runs) -> list[str]:
    out = [f"Equivalence, unconstrained: largest |first move - ours| at samples {eq['states']} (bound {UNCON_TOL:g})"]
    for nm, d in eq["peers"].items():
        extra = f", closed loop {d['max_abs_diff_closed_loop']:.2e}" if "max_abs_diff_closed_loop" in d else ""
        ok = "ok" if d["max_abs_diff"] <= UNCON_TOL else "FAIL"
        out.append(f"  {nm:34s} {d['max_abs_diff']:.2e}{extra}  {ok}   ({d['how']})")
    mt = eq["model_truncation"]
    out.append(f"  model truncation (N = {N_MODEL}): ours' move vs ours' gain on the exact free response of the plant state: "
               f"{mt['at_mid']:.2e} at sample {eq['states'][-1]}, {mt['max_closed_loop']:.2e} max over samples 0..{eq['states'][-1]} "
               f"(at sample {mt['worst_sample']})")
    cons = [(nm, r["vs_ours"]) for nm, r in runs.items() if "vs_ours" in r]
    if cons:
        out.append("Equivalence, constrained closed loops vs ours QDMC.step: largest |du - du_ours| over the run, RMS tracking error")
        for nm, v in cons:
            bound = f"(bound {OSQP_TOL:g})" if nm in ("osqp", "osqp-loose", "cvxpy") else ""
            out.append(f"  {LABEL[nm]:34s} max |ddu| {v['max_du_diff']:.2e}  RMS {v['rms']:.6f} vs ours {v['rms_ours_same_samples']:.6f} "
                       f"(diff {v['rms_diff']:.1e}) {bound}")
    return out


def paper_lines(p) -> list[str]:
    py, cp = p["engines"]["python"], p["engines"]["compiled"]
    out = [
        f"Paper scenario (two Puma 560, IK every sample, {p['simulated_s']:.1f} s simulated = 2000 samples):",
        f"  simulate() end to end ({' + '.join(p['controllers'])}, incl. building the cell, identification, metrics): "
        f"{p['end_to_end_wall_s']:.3f} s wall = {p['end_to_end_realtime']:.1f} simulated s per wall s "
        f"(Python loop: {p['end_to_end_python_wall_s']:.2f} s); the first run in a process also loads numba's cached kernels "
        f"and tunes the PID ({p['pid_tuning_s']:.2f} s, remembered per model): {p['end_to_end_first_wall_s']:.2f} s",
    ]
    if "end_to_end_serial_wall_s" in p:
        out.append(f"  median of 5 interleaved: the two runs in threads (the default) {1e3 * p['end_to_end_wall_s']:.1f} ms wall, "
                   f"CPU of all threads {1e3 * p['end_to_end_cpu_s']:.1f} ms; one after another (workers=1) "
                   f"{1e3 * p['end_to_end_serial_wall_s']:.1f} ms wall, CPU {1e3 * p['end_to_end_serial_cpu_s']:.1f} ms")
    out += [
        f"  set-up: build_cell {p['build_cell_s']:.3f} s, identify {p['identify_s']:.3f} s",
    ]
    for name, e in (("Python loop", py), ("compiled loop", cp)):
        c = e["controller_in_loop"]
        out.append(
            f"  {name:14s} DMC: {1e3 * e['loop_wall_s']:.1f} ms (median of {e['repeats']}) = {e['loop_realtime']:.1f}x real time, "
            f"{e['loop_per_sample_us']:.1f} us a sample; DMC step inside: median {c['median_us']:.2f} us, p99 {c['p99_us']:.2f}, "
            f"max {c['max_us']:.1f}, max k>0 {c['max_after_first_us']:.1f}, > 1 ms {_pct(c['over_period_fraction'])}, QP it - "
            f"(unconstrained) ({100 * e['controller_share_of_loop']:.0f} % of the loop)"
        )
    out.append(f"  compiled / Python: {p['speedup_compiled']:.0f}x faster; results: largest |difference| of the recorded arrays "
               f"{p['max_abs_diff_runs']:.1e} (m, rad), of the metrics {p['max_rel_diff_metrics']:.1e} relative")
    return out


def versions() -> dict:
    mods = ["numpy", "scipy", "daqp", "osqp", "cvxpy", "do-mpc", "casadi", "control"]
    v = {"python": platform.python_version()}
    for m in mods:
        v[m] = version(m)
    return v


def results_md(meta, lines, eq_lines, paper, missing, rows, eq, lim_lines=None, phys_lines=None, kal_lines=None) -> str:

    md = [
        "# Benchmark: our DMC / QDMC against the usual tools",
        "",
        f"Written by `make bench` (`bench/run.py`), one process run, Python {meta['python']} on {meta['machine']}. "
        "All figures below come from that one run. " + load_line(meta),
        "",
        "## The problem (identical for every entry)",
        "",
        "- 3 independent axes, each a second-order servo (8 Hz, damping 0.7, exact ZOH at 1 ms) followed by a 2-sample measurement delay.",
        "- Reference (paper preset, paper units): x = sin(2 pi k / 2000), y = -0.8, z = 0.8; the controller at sample k gets r(k+1..k+50).",
        f"- P = M = {P}, Q = {Q_W:g}, R = {R_W:g}; plant and controller start at rest at 0; {meta['samples']} closed-loop samples on the exact plant.",
        f"- DMC model: N = {N_MODEL} samples of the unit step response of servo + delay (a_1 = a_2 = 0), diagonal (300, 3, 3).",
        f"- Constrained variant: |du| <= {DU_MAX:g} per sample and axis, {U_MIN:g} <= u <= {U_MAX:g}, over the whole control horizon (150 variables, 300 two-sided constraints).",
        "",
        "Per-step times: `time.perf_counter_ns` around the controller call only (for the peers the call includes their own "
        "prediction update, as ours does). \"loop s\": closed-loop wall time including the plant simulation. "
        "\"x ours\": median over ours' median, against `DMC.step` for unconstrained rows and `QDMC.step` for constrained rows.",
        "",
        "## Results",
        "",
        "| entry | problem | samples | median (us) | p99 (us) | max (us) | max k>0 (us) | > 1 ms | QP it med / p99 / max k>0 | loop (s) | set-up (s) | x ours | RMS error | fails |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        x = f"{r['x_ours']:.2f}" if r["x_ours"] is not None else "-"
        md.append(f"| {r['label']} | {'constrained' if r['constrained'] else 'unconstrained'} | {r['samples']} | {r['median_us']:.1f} | "
                  f"{r['p99_us']:.1f} | {r['max_us']:.1f} | {r['max_after_first_us']:.1f} | {_pct(r['over_period_fraction'])} | "
                  f"{iteration_text(r.get('qp_iterations'))} | "
                  f"{r['closed_loop_s']:.2f} | {r['setup_s']:.2f} | {x} | {r['rms']:.5f} | {r['solver_failures']} |")
    md += ["", "RMS error: of y(k) - r(k) over the samples run, all three axes (the y and z steps of 0.8 dominate it). "
           "> 1 ms: the deadline monitor, the fraction of steps longer than the 1 ms control period. "
           "QP it: the solver's iterations a step, median / p99 / max after the first sample (daqp and ours: active-set iterations, ours "
           "summed over its independent axis QPs, so 3 when no row binds; "
           "OSQP: ADMM iterations; do-mpc: IPOPT's; python-control: SLSQP's).", ""]
    if lim_lines:
        md += ["## QDMC with the slave's joint-speed limits (paper-orientation, fused loop)", "",
               "The 6D pose QDMC (the preset's 50 moves in 15 blocks of equal moves, `dmc.qdmc_move_blocks`: 90 variables; rows: 90 "
               "move limits and 90 joint-speed rows |J(q)^-1 B du| <= 0.9 x 3 rad/s x 1 ms, one per block, so on every move of the "
               "horizon; G rebuilt from the slave's Jacobian every sample) and the position QDMC (45 variables) in the "
               "fused loop of `paper-orientation`; step time: the loop's own clock around the controller step (Jacobian, G and the QP "
               "sample). Answers checked against daqp on the same QPs.", "", "```", *lim_lines, "```", ""]
    md += ["## Equivalence check", "", "```", *eq_lines, "```", ""]
    md += [
        "Unconstrained: every formulation solved once at the same state (rest at sample 0, and a mid-run state of our DMC's closed loop). "
        "The DMC-form QPs (daqp, OSQP, cvxpy) get our free response; the state-space formulations get the plant state and are compared with "
        "our first-move gain `_K1` applied to the exact free response of that state. The textbook DMC runs in the same closed loop as ours "
        "and is compared at every sample. Constrained: each entry's own closed loop, compared with ours sample by sample.",
        "",
    ]
    if paper:
        md += ["## The paper scenario end to end", "", "```", *paper_lines(paper), "```", ""]
    if kal_lines:
        md += ["## The paper scenario with the Kalman bank (sensor.estimator = \"kalman\")", "",
               "The fused loop: one controller's closed-loop run of `paper` in the fused engine, the cell and the step response built "
               "once beforehand; beside it simulate() end to end (workers=1). The preset's own estimator (hold) interleaved with it.",
               "", "```", *kal_lines, "```", ""]
    if phys_lines:
        md += ["## The paper scenario on the physics plant end to end (paper-dynamics)", "", "```", *phys_lines, "```", ""]
    md += ["## Notes", ""]
    md += notes(meta, rows, eq, missing, paper)
    md += ["", "## Versions", "", ", ".join(f"{k} {v}" for k, v in meta["versions"].items() if v), ""]
    return "\n".join(md)


def load_line(meta) -> str:
    la = meta.get("load_average")
    if not la:
        return ""
    return (f"The machine's load average (1 min) was {la['start'][0]:.1f} at the start and {la['end'][0]:.1f} at the end "
            f"({meta.get('cpus', '?')} cores; other users' processes included): timings are the machine's at that load.")


def notes(meta, rows, eq, missing, paper) -> list[str]:
    by = {r["entry"]: r for r in rows}
    peers = eq["peers"]
    out = []
    mt = eq["model_truncation"]
    out.append(f"- Model truncation: with N = {N_MODEL} the step response has not settled (a_300 = 1 + 3.4e-5: the 4.6 % overshoot of "
               "damping 0.7 decays as exp(-35 t)), and with R = 0.01 the first moves are large (6.2 in y and z at sample 0). Our "
               "closed-loop move therefore differs from an exact-model MPC (our gain `_K1` on the exact free response of the plant "
               f"state) by up to {mt['max_closed_loop']:.1e} (sample {mt['worst_sample']}, when the first big moves leave the model "
               f"window), {mt['at_mid']:.1e} at sample {eq['states'][-1]}. The DMC-form peers share the model and do not see it; the "
               "state-space peers (do-mpc, python-control) do, which is why they are compared with `_K1` on the exact free response. "
               "With N = 450 the largest difference is 1.6e-6, with N = 600 7.9e-9 (checked by hand, not part of this run).")
    if "osqp" in by or "cvxpy" in by:
        loose = by.get("osqp-loose", {}).get("vs_ours", {}).get("max_du_diff")
        txt = f" (the \"cvxpy's default eps\" row: {loose:.1e})" if loose is not None else ""
        out.append("- OSQP, direct and through cvxpy, runs with eps_abs = eps_rel = 1e-6, polishing on, max_iter 20000. With the settings "
                   "cvxpy passes by default (eps 1e-5, and no polishing of a warm-started re-solve) the applied moves stray from ours by "
                   f"more than 1e-4 in the saturated start-up{txt}; polishing alone at eps 1e-5 made it worse (wrong active sets). "
                   "The median hardly depends on the settings; the p99 and max do (the start-up samples).")
    out.append("- The untimed unconstrained equivalence solves use OSQP eps 1e-10 with polishing and IPOPT tol 1e-12.")
    if "cvxpy" in by:
        inner = by["cvxpy"].get("inner_solver_median_us")
        itxt = (f" Of its median {by['cvxpy']['median_us']:.0f} us, OSQP's own solve time (cvxpy's solver_stats) is {inner:.0f} us "
                "(cvxpy's canonical form of the sum of squares is larger than the direct QP); the rest is cvxpy.") if inner else ""
        out.append("- cvxpy: the move limit is written as two-sided bounds. Written as `cp.abs(dU) <= du_max` it is canonicalised with "
                   "150 more variables, and OSQP at eps 1e-6 then stopped at max_iter in 46 start-up samples (up to 0.9 s each; checked "
                   "by hand, not part of this run).")
        out.append("- cvxpy compiles the problem once (DPP, parameters for the free response, the reference and the last command); "
                   "each call still maps the parameters into OSQP's data and the solution back." + itxt)
    if "do-mpc" in by:
        out.append(f"- do-mpc is run for {by['do-mpc']['samples']} samples only (IPOPT on 50 stages x 18 variables every sample is slow); "
                   "its per-step times are what matter. It is formulated the way do-mpc offers: a discrete linear model (12 plant states "
                   "plus u(k-1)), absolute input u with the native `rterm` penalty on u_k - u_(k-1), input bounds for the box and two "
                   "nonlinear-constraint rows u - u_prev for the move limit (do-mpc has no move limits). The state is measured exactly. "
                   "Its moves and RMS error are compared with ours over the same first samples; the difference is IPOPT's (interior-point) "
                   "tolerance, default tol 1e-8 (these samples are inside the model window, so no truncation effect).")
    if "python-control" in by:
        pc = peers.get("python-control (no constraints)", {}).get("max_abs_diff")
        pctxt = f"; its unconstrained first move is off by {pc:.1e} (finite-difference gradients), so it fails the 1e-6 bound" if pc is not None else ""
        out.append(f"- python-control 0.10 has no `compute_mpc`. The nearest is `control.optimal.solve_optimal_trajectory` (single "
                   f"shooting over the 153 inputs, scipy SLSQP with finite-difference gradients): tens of seconds a step, so it is run for "
                   f"{by['python-control']['samples']} samples only and checked at rest only{pctxt}. Its costs are time-invariant "
                   "functions of (x, u), so the reference is generated by extra states of the model (a sin/cos oscillator and a constant) "
                   "and the move is the input (u(k-1) an extra state). SLSQP reported failure in both closed-loop samples (\"positive "
                   "directional derivative for linesearch\"), though its moves, on the move limit there, match ours. Its 'max k>0' "
                   "and RMS over 2 samples say little.")
    out.append("- Ours QDMC.step runs its own compiled dual active-set solver (`solver=\"dual\"`, the default without a joint-speed "
               "move matrix; the method daqp uses). The problem splits into one QP per axis (3 x 50 variables, 100 rows) whose "
               "constant factors are computed once; the working set and its factorisation carry over between samples, and the whole "
               "sample is one compiled call. daqp.Model persistent is the same QP in one piece through daqp's Python API "
               "(`QDMC(..., solver=\"daqp\")` does that; it stays the tests' reference). daqp.solve from scratch pays the set-up "
               "(factorisation of the 150 x 150 Hessian) and a cold active set every sample.")
    out.append("- Worst case: the first sample includes one-off work (ours: a cold working set, about 250 iterations), hence the "
               "'max k>0' column. "
               "The p99 of the constrained entries comes from the start-up, where the 0.8 steps in y and z saturate the move limit "
               "for about 100 samples and the active set is large; after it only the sine is tracked (at most 3.1e-3 a sample).")
    out.append("- BLAS runs single-threaded for every entry (threadpoolctl): the matrices are small, and threaded OpenBLAS "
               "turned some 3 x 3 LAPACK calls into milliseconds while the machine was busy.")
    out.append("- Timings vary by 20-30 % from run to run on this 2-core machine (the same entry run twice); compare ratios within "
               "one run, and treat single max values as noisy (the garbage collector and the scheduler are not switched off).")
    if paper:
        out.append("- Paper scenario: the loop alone excludes building the cell (IK of the master plan) and the step-response "
                   "identification; `simulate` also computes the metrics. The compiled loop (`engine=\"compiled\"`, the default for "
                   "DMC and PID) runs kinematics, IK, servos, sensor, estimator and controller in one numba function; the Python "
                   "loop is the reference it is checked against.")
    for nm, libs in missing.items():
        out.append(f"- {nm} left out: {libs} not importable here.")
    return out
