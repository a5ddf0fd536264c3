"""The closed loops of one :func:`~dualarm.sim.closed_loop.simulate`: one after another, or several at the same time in threads.

The controllers of a scenario are independent runs on the same cell: each
builds its own controller, sensor, estimator and run arrays
(:func:`dualarm.sim.loop.prepare`) and only reads the cell's.  The fused
runner (:func:`dualarm.sim.loop.run_fused`) is compiled with ``nogil=True``:
while one thread is inside it, another can run its own loop, or the Python
around one (building a controller, its metrics).  So ``workers`` threads
run the runs that take the fused runner at the same time; a run that takes
the stepwise runner (a controller in Python, QDMC on daqp, a real-time
runner) holds the GIL for every sample and runs in the calling thread, one
after another, while the threads work.  The arithmetic of a run is the same
in either case: the results are the same bit for bit as one run after
another (tested), only the wall time changes.

:func:`default_workers` is the default: as many threads as runs that can be
fused, at most the CPUs this process may use.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

from dualarm.errors import ConfigError


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask; ``os.cpu_count()`` where there is none)."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # pragma: no cover - not Linux
        return max(os.cpu_count() or 1, 1)


def default_workers(n_fused: int) -> int:
    """Threads for ``n_fused`` runs that take the fused runner: one each, at most :func:`usable_cpus`, at least 1."""
    return max(1, min(n_fused, usable_cpus()))


def check_workers(workers) -> int | None:
    """``workers`` as given to simulate(): None (the default) or an int >= 1; anything else a ConfigError naming it."""
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"must be an integer >= 1 (1: one run after another), got {workers!r}", "workers")
    return workers


def threads_for(concurrent: list[bool], workers: int | None) -> int:
    """How many of the runs :func:`run_all` runs at the same time: 1 (one after another) unless two or more may run
    in threads, else ``workers`` (None: :func:`default_workers`) at most their number."""
    n_conc = sum(concurrent)
    if n_conc < 2:
        return 1
    return max(1, default_workers(n_conc) if workers is None else min(workers, n_conc))


def run_all(jobs: list, concurrent: list[bool], workers: int | None) -> list:
    """Call every ``jobs[i]()`` and return their values in order; the first error (in job order) is raised after all started ones end.

    ``concurrent[i]``: job i may run in a worker thread (its run takes the
    fused runner).  With ``workers`` = 1, or fewer than two such jobs, all
    run in order in this thread, as a plain loop would (the first error
    stops the rest).  Otherwise the concurrent jobs go to a pool of
    ``workers`` threads (None: :func:`default_workers`) in their order, and
    the others run here meanwhile, in order, until one fails.  An interrupt
    (KeyboardInterrupt, SystemExit) is not an error of a run: the runs not
    yet started are cancelled and it is raised as soon as the running ones end.
    """
    n = threads_for(concurrent, workers)
    if n <= 1:
        return [job() for job in jobs]
    out: list = [None] * len(jobs)
    errors: dict[int, Exception] = {}
    with ThreadPoolExecutor(max_workers=n, thread_name_prefix="dualarm-run") as pool:
        futures = {i: pool.submit(job) for i, (job, c) in enumerate(zip(jobs, concurrent)) if c}
        try:
            for i, job in enumerate(jobs):
                if i in futures:
                    continue
                try:
                    out[i] = job()
                except Exception as exc:  # noqa: BLE001 - raised below, in job order
                    errors[i] = exc
                    break
            for i, fut in futures.items():
                try:
                    out[i] = fut.result()
                except Exception as exc:  # noqa: BLE001 - raised below, in job order
                    errors[i] = exc
        except BaseException:  # Ctrl-C, SystemExit: the runs not yet started are dropped, the running ones end, it is raised
            for fut in futures.values():
                fut.cancel()
            raise
    if errors:
        raise errors[min(errors)]
    return out


__all__ = ["check_workers", "default_workers", "run_all", "threads_for", "usable_cpus"]
