"""A real Dask cluster on loopback (a `dask scheduler` and two `dask worker` processes started here): the same table as locally."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dualarm import sweep

DASK = Path(sys.executable).with_name("dask")
START_TIMEOUT_S = 90


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """Scheduler and two single-threaded workers bound to 127.0.0.1, started once for this module and torn down
    (by their pids) after it.

    The kernels are compiled (or loaded) here first, so that on a cold numba cache the workers load what this
    process wrote instead of both compiling everything side by side.
    """
    from dualarm.study.worker import warm

    warm()
    sched_file = tmp_path_factory.mktemp("dask") / "scheduler.json"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    common = ["--no-dashboard"]
    procs = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file", str(sched_file), *common],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)]
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sched_file.is_file(), "the dask scheduler did not start"
        for _ in range(2):
            procs.append(subprocess.Popen(
                [str(DASK), "worker", "--scheduler-file", str(sched_file), "--nthreads", "1", "--host", "127.0.0.1", "--no-nanny", *common],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
            ))
        address = json.loads(sched_file.read_text())["address"]
        from distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=max(1.0, deadline - time.monotonic()))
            workers = list(c.scheduler_info()["workers"])
        yield address, workers
    finally:
        for p in reversed(procs):  # workers first, then the scheduler (else they wait to reconnect)
            p.terminate()
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


def test_dask_cluster_gives_the_local_table_bit_for_bit(cluster, mini_serial, tmp_path, timing_free):
    address, workers = cluster
    assert address.startswith("tcp://127.0.0.1:") and len(workers) == 2
    assert all(w.startswith("tcp://127.0.0.1:") for w in workers)
    f, local, _ = mini_serial
    on_dask = sweep(f, tmp_path / "dask", scheduler=address, figures=False)
    assert on_dask.num_rows == 16
    assert timing_free(on_dask).equals(timing_free(local))
    # the runs went to both workers' processes: each one's cell cache was asked once per run it ran
    from distributed import Client

    def runs_done() -> int:  # local: pickled by value (the workers cannot import this test module)
        from dualarm.study import worker

        return worker._CACHE.builds + worker._CACHE.hits  # warm() uses a cache of its own

    with Client(address, timeout=30) as c:
        done = c.run(runs_done)
    assert sorted(done) == sorted(workers) and all(n > 0 for n in done.values()) and sum(done.values()) == 8
