"""Sweep speed (`make bench`, or `python bench/sweep_bench.py`): simulate() end to end, and 1000 paper runs on 1 and 2 workers.

Entries
    simulate end to end: ``simulate(load_scenario("paper"), controllers=["dmc"])``,
        median of 10 after a warm-up run, with its parts (cell, identification,
        loop, metrics) timed the same way.
    1000 paper runs (DMC only; laser noise and latency drawn per run):
        ``dualarm.sweep`` on a local process pool of 1 and 2 workers, and on a
        Dask cluster on loopback (``LocalCluster`` bound to 127.0.0.1, 1 and 2
        single-threaded worker processes); wall time of the whole sweep
        (validation, runs, tables; no figures) after the workers are warm.

``run_sweep_bench()`` returns the results and the Markdown section;
``write_section(md)`` puts the section into bench/RESULTS.md (replacing an
earlier one of its own, leaving the rest of the file alone).  bench/run.py
calls :func:`after_bench` once it has rewritten RESULTS.md: a full run
reruns these entries, a partial one (``--only``) puts back their last
section (from bench/sweep_results.json).
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SECTION = "## Sweeps (1000 paper runs, 1 vs 2 workers)"
END = "<!-- end of the sweep section -->"

SPEC = {
    "scenario": "paper",
    "controllers": ["dmc"],
    "runs": 1000,
    "seed": 1,
    "random": {"sensor.noise_std_mm": {"uniform": [0.0, 0.05]}, "sensor.latency_ms": {"uniform": [0.0, 20.0]}},
}


def _simulate_times(repeats: int = 10) -> dict:
    from dualarm import load_scenario, simulate
    from dualarm.report.metrics import compute_metrics
    from dualarm.sim.cell import build_cell
    from dualarm.study.worker import CellCache, simulate_cached

    from dualarm.sim.cell_cache import uncached

    sc = load_scenario("paper")
    simulate(sc, controllers=["dmc"])  # warm: numba's kernels
    ends, cells, metrics, cached, fresh = [], [], [], [], []
    for _ in range(repeats):
        t = time.perf_counter()
        r = simulate(sc, controllers=["dmc"])
        ends.append(time.perf_counter() - t)
        with uncached():  # the cell built and the model identified anew
            t = time.perf_counter()
            simulate(sc, controllers=["dmc"])
            fresh.append(time.perf_counter() - t)
        t = time.perf_counter()
        build_cell(sc)
        cells.append(time.perf_counter() - t)
        t = time.perf_counter()
        compute_metrics(r)
        metrics.append(time.perf_counter() - t)
    cache = CellCache()
    simulate_cached(sc, ["dmc"], cache=cache)
    for _ in range(repeats):
        t = time.perf_counter()
        simulate_cached(sc, ["dmc"], cache=cache)
        cached.append(time.perf_counter() - t)
    med = statistics.median
    return {
        "simulate_s": med(ends), "simulate_uncached_s": med(fresh), "build_cell_s": med(cells), "metrics_s": med(metrics),
        "cached_run_s": med(cached),
        "simulated_s": sc.samples * sc.timing.period_s,
    }


def _sweep_once(spec, executor=None, scheduler=None) -> float:
    from dualarm import sweep

    out = Path(tempfile.mkdtemp(prefix="dualarm-sweep-bench-")) / "out"
    try:
        t = time.perf_counter()
        table = sweep(spec, out, executor=executor, scheduler=scheduler, figures=False)
        dt = time.perf_counter() - t
        bad = [s for s in table["status"].to_pylist() if s != "ok"]
        if bad:
            raise RuntimeError(f"{len(bad)} failed runs in the benchmark sweep")
        return dt
    finally:
        shutil.rmtree(out.parent, ignore_errors=True)


def _local(spec, workers: int) -> float:
    import concurrent.futures as cf

    from dualarm.study.executors import _init_worker, _pool_context

    import resource

    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context(), initializer=_init_worker) as pool:
        list(pool.map(_warm_task, range(4 * workers)))  # every worker started and warm
        me0 = resource.getrusage(resource.RUSAGE_SELF)
        kids0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        dt = _sweep_once(spec, executor=pool)
        me1 = resource.getrusage(resource.RUSAGE_SELF)
    kids1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the workers' CPU time, counted once they have exited
    cpu = {"parent_cpu_s": (me1.ru_utime + me1.ru_stime) - (me0.ru_utime + me0.ru_stime),
           "workers_cpu_s": (kids1.ru_utime + kids1.ru_stime) - (kids0.ru_utime + kids0.ru_stime)}
    return dt, cpu


def _warm_task(_):
    from dualarm.study.worker import warm

    return warm()


def _dask(spec, workers: int) -> float:
    from dualarm.study.executors import local_cluster
    from dualarm.study.worker import warm

    client = local_cluster(workers)
    try:
        client.run(warm)
        return _sweep_once(spec, scheduler=client)
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()


def run_sweep_bench(runs: int = 1000) -> tuple[dict, str]:
    from dualarm.study import load_sweep

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    spec = load_sweep(dict(SPEC, runs=runs), base_dir=HERE, source="bench")
    res: dict = {"runs": runs, "simulate": _simulate_times()}
    for kind, fn in (("local", _local), ("dask", _dask)):
        for w in (1, 2):
            out = fn(spec, w)
            dt, cpu = out if isinstance(out, tuple) else (out, {})
            res[f"{kind}_{w}"] = {"wall_s": dt, "runs_per_s": runs / dt, "load_average_1min": os.getloadavg()[0], **cpu}
            print(f"  {kind} {w} worker(s): {dt:.1f} s, {runs / dt:.1f} runs/s", flush=True)
    return res, section(res)


def section(res: dict) -> str:
    s = res["simulate"]
    n = res["runs"]
    lines = [
        SECTION,
        "",
        f"`python bench/sweep_bench.py` ({os.cpu_count()} cores; {n} runs of `paper`, DMC only, laser noise U(0, 0.05) mm and "
        "latency U(0, 20) ms drawn per run; wall time of `dualarm.sweep` after the workers are warm: validation of every run, "
        "the runs, the tables; no figures).",
        "",
        "| executor | 1 worker | 2 workers | speed-up |",
        "| --- | --- | --- | --- |",
    ]
    for kind, name in (("local", "local process pool"), ("dask", "Dask on loopback (LocalCluster, 127.0.0.1)")):
        a, b = res[f"{kind}_1"], res[f"{kind}_2"]
        lines.append(
            f"| {name} | {a['wall_s']:.1f} s ({a['runs_per_s']:.1f} runs/s) | {b['wall_s']:.1f} s ({b['runs_per_s']:.1f} runs/s) "
            f"| {a['wall_s'] / b['wall_s']:.2f}x |"
        )
    loads = [res[k]["load_average_1min"] for k in ("local_1", "local_2", "dask_1", "dask_2") if "load_average_1min" in res.get(k, {})]
    if loads and max(loads) > 0.5 * (os.cpu_count() or 1):
        lines += ["", f"The machine was busy while this ran (1-minute load average {min(loads):.1f} to {max(loads):.1f} on "
                  f"{os.cpu_count()} cores, other processes included): the wall times and the speed-ups are the machine's, "
                  "not the code's; rerun on a quiet machine."]
    cpu = [(w, res[f"local_{w}"]) for w in (1, 2) if "workers_cpu_s" in res.get(f"local_{w}", {})]
    if cpu:
        lines += ["", "Local pool, CPU time (s) during the sweep: " + "; ".join(
            f"{w} worker{'s' if w > 1 else ''}: workers {c['workers_cpu_s']:.1f} ({1e3 * c['workers_cpu_s'] / n:.1f} ms a run), "
            f"this process {c['parent_cpu_s']:.1f} (validation, dispatch, the tables)" for w, c in cpu)
            + ". The workers' CPU time a run against the wall time says what the speed-up lost: more CPU a run with 2 workers is "
            "contention inside the machine, a wall time above the CPU time over the workers is waiting for a core."]
    rt = s["simulated_s"] / s["simulate_s"]
    fresh = s.get("simulate_uncached_s")
    lines += [
        "",
        f"- `simulate(load_scenario(\"paper\"), controllers=[\"dmc\"])` end to end: {1e3 * s['simulate_s']:.1f} ms "
        f"(median of 10) = {rt:.0f}x faster than real time ({s['simulated_s']:.1f} s simulated), the cell and the model from "
        "the process's cache (`dualarm.sim.cell_cache`: built once per set of cell-defining parameters)"
        + (f"; building the cell and identifying the model anew each time: {1e3 * fresh:.1f} ms" if fresh else "")
        + f". `build_cell` alone {1e3 * s['build_cell_s']:.1f} ms, the metrics {1e3 * s['metrics_s']:.1f} ms.",
        f"- A sweep's run reuses the worker's built cell and identified model (`dualarm.sim.cell_cache.CellCache`): "
        f"{1e3 * s['cached_run_s']:.1f} ms a run (loop and metrics).",
        END,
    ]
    return "\n".join(lines) + "\n"


def write_section(md: str, path: Path = HERE / "RESULTS.md") -> None:
    """Put the sweep section into RESULTS.md, replacing an earlier one (the rest of the file untouched)."""
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    if SECTION in text:
        start = text.index(SECTION)
        end = text.index(END, start) + len(END) + 1 if END in text[start:] else len(text)
        text = text[:start] + md + text[end:]
    else:
        text = text.rstrip("\n") + "\n\n" + md
    path.write_text(text, encoding="utf-8")


def after_bench(rerun: bool) -> None:
    """bench/run.py's hook after it rewrote RESULTS.md: run the sweep entries, or put back their last section."""
    stored = HERE / "sweep_results.json"
    if rerun or not stored.is_file():
        res, md = run_sweep_bench()
        stored.write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    else:
        md = section(json.loads(stored.read_text(encoding="utf-8")))
    write_section(md)


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    res, md = run_sweep_bench(args.runs)
    print(md)
    if not args.no_write:
        write_section(md)
        (HERE / "sweep_results.json").write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
