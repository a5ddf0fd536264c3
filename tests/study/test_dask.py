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


@pytest.fixture
def cluster(tmp_path):
    """Scheduler and two single-threaded workers bound to 127.0.0.1; torn down (by their pids) after the test."""
    sched_file = tmp_path / "scheduler.json"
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


def test_dask_cluster_gives_the_local_table_bit_for_bit(cluster, tmp_path, mini_text, timing_free):
    address, workers = cluster
    assert address.startswith("tcp://127.0.0.1:") and len(workers) == 2
    assert all(w.startswith("tcp://127.0.0.1:") for w in workers)
    f = tmp_path / "mini.toml"
    f.write_text(mini_text, encoding="utf-8")
    on_dask = sweep(f, tmp_path / "dask", scheduler=address, figures=False)
    local = sweep(f, tmp_path / "local", workers=0, figures=False)
    assert on_dask.num_rows == 16
    assert timing_free(on_dask).equals(timing_free(local))
