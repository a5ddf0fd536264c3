"""Run a sweep: check everything, run what is missing, append each finished run, write tables and figures."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import os
from pathlib import Path

from dualarm.errors import DualArmError
from dualarm.study.executors import check_scheduler, executor as make_executor, security as make_security
from dualarm.study.spec import SweepSpec, load_sweep
from dualarm.study.store import SweepDir, build_table
from dualarm.study.summary import summarise


class SweepIncomplete(DualArmError):
    """The sweep stopped before every run finished (a worker died, the cluster went away); the finished runs are kept."""

    exit_code = 3


def _record(spec: SweepSpec, run: int, over: dict, study: dict, rows: list[dict]) -> dict:
    values = {k: (study if k in study else over)[k] for k in spec.varied_keys}
    return {"run": run, "seed": over["seed"], "values": values, "rows": rows}


def _progress(enabled: bool, total: int, done: int):
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    return Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("failed {task.fields[failed]}"),
        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
        console=Console(stderr=True), disable=not enabled, transient=False,
    )


def sweep(
    file,
    out,
    workers: int | None = None,
    scheduler=None,
    max_runs: int | None = None,
    *,
    executor=None,
    security=None,
    tls_ca_file: str | None = None,
    tls_cert: str | None = None,
    tls_key: str | None = None,
    figures: bool = True,
    progress: bool = False,
    command: str = "dualarm sweep",
):
    """Run the sweep ``file`` (a path or a :class:`SweepSpec`) into the directory ``out``; return the table (pyarrow).

    ``workers``: local processes (default: every core; 0: in this process);
    ``scheduler``: a Dask scheduler's address (``tcp://`` or ``tls://``, with
    ``security`` or the three TLS files) or a ``distributed.Client``;
    ``max_runs``: run at most this many of the missing runs (the rest on a
    later call); ``executor``: any :class:`concurrent.futures.Executor`
    of your own instead (e.g. a pool already warm).  Rerunning into the same directory runs only what is
    missing (see :mod:`dualarm.study.store`).  Raises
    :class:`~dualarm.errors.ConfigError` before any run for bad input, and
    :class:`SweepIncomplete` if runs were lost to a dead worker (rerun to
    finish).  A failed run is a row with ``status = "failed"``.
    """
    spec = file if isinstance(file, SweepSpec) else load_sweep(file)
    sec = security if security is not None else make_security(tls_ca_file, tls_cert, tls_key)
    check_scheduler(scheduler, sec)  # before any work
    n = spec.n_runs
    manifest = {
        "written_by": "dualarm sweep",
        "sweep_file": str(Path(spec.source).resolve()) if os.path.exists(spec.source) else spec.source,
        "scenario": spec.scenario_ref,
        "description": spec.description,
        "controllers": spec.controllers,
        "total_runs": n,
        "runs_per_cell": spec.runs,
        "seed": spec.seed,
        "grid": spec.grid,
        "random": {k: d.as_json() for k, d in spec.random.items()},
        "set": spec.fixed,
    }
    sdir = SweepDir(out, spec.fingerprint(), manifest, command=command)
    sdir.existing()  # before any work: a directory that may not be written is refused
    spec.validate(reach=True)
    done = sdir.open()
    todo = [i for i in range(n) if i not in done]
    if max_runs is not None:
        todo = todo[: max(0, int(max_runs))]
    base = spec.base.model_dump(mode="json")
    fp = sdir.fingerprint
    lost: BaseException | None = None
    try:
        if todo:
            where_to = (
                contextlib.nullcontext((executor, getattr(executor, "_max_workers", None) or os.cpu_count() or 1, "the given executor"))
                if executor is not None else make_executor(workers, scheduler, sec)
            )
            with where_to as (ex, slots, where), _progress(progress, len(todo), 0) as bar:
                task_id = bar.add_task(f"{Path(spec.source).name} on {where}", total=len(todo), failed=0)
                failed = 0
                pending: dict = {}
                queue = iter(todo)
                limit = 2 * slots + 2  # enough in flight to keep every worker busy, few enough to stop quickly

                def fill():
                    for run in queue:
                        over, study = spec.run_values(run)
                        task = {"run": run, "fingerprint": fp, "base": base, "overrides": over, "study": study,
                                "controllers": spec.controllers}
                        pending[ex.submit(_run_task, task)] = (run, over, study)
                        if len(pending) >= limit:
                            return

                fill()
                while pending:
                    finished, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED)
                    for f in finished:
                        run, over, study = pending.pop(f)
                        try:
                            res = f.result()
                        except Exception as exc:  # noqa: BLE001 - a dead worker: keep what finished, say how to go on
                            lost = exc
                            continue
                        rec = _record(spec, run, over, study, res["rows"])
                        sdir.append(rec)
                        if any(r["status"] != "ok" for r in res["rows"]):
                            failed += 1
                        bar.update(task_id, advance=1, failed=failed)
                    if lost is None:
                        fill()
    finally:
        sdir.close()
        records = sdir.records()
        table = build_table(records, spec.varied_keys, spec.controllers)
        summary = summarise(table, spec, n)
        sdir.finish(table, summary, complete=len(records) == n)
        if figures and records:
            from dualarm.report.sweep_figures import write_sweep_figures

            write_sweep_figures(table, spec, sdir.path)
    if lost is not None:
        raise SweepIncomplete(
            f"{len(records)} of {n} runs finished and kept in {out}; a worker was lost ({type(lost).__name__}: {lost}); "
            "rerun the same command to run the rest"
        )
    return table


def _run_task(task):
    from dualarm.study.worker import run_task

    return run_task(task)


__all__ = ["SweepIncomplete", "sweep"]
