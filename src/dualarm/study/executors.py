"""Where a sweep's runs go: this process, a local process pool, or a Dask cluster, all as one Executor.

* ``workers=0``: in this process, one run after another (:class:`InlineExecutor`).
* ``workers=N`` (default: every core): a :class:`concurrent.futures.ProcessPoolExecutor`
  of N processes.  It opens no port.  The kernels are compiled (or loaded
  from numba's cache) once before the first run: in this process, whose
  forked workers inherit them (Linux), or in each worker (other systems).
* ``scheduler="tcp://host:port"`` or ``"tls://host:port"``: a running
  ``dask scheduler`` with ``dask worker`` processes, through
  ``distributed.Client(...).get_executor()``.  Every worker is warmed once
  (``client.run``) before the first task.  A Dask scheduler runs whatever it
  is sent (pickled code): never let one listen on a network you do not
  trust without TLS (``tls://`` with ``security=`` or the CA, certificate
  and key files).  :func:`local_cluster` starts one bound to 127.0.0.1.

A shared ``NUMBA_CACHE_DIR`` (on a cluster: one directory all workers can
write, or a per-machine one) lets every worker load the compiled kernels
instead of compiling them again (about a minute on a cold machine).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import sys

from dualarm.errors import ConfigError


class InlineExecutor(cf.Executor):
    """An Executor that runs each task in this process when it is submitted (serial, no pickling)."""

    def submit(self, fn, /, *args, **kwargs):
        f = cf.Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed to the future, like any executor
            if isinstance(exc, KeyboardInterrupt):
                raise
            f.set_exception(exc)
        return f


def _init_worker() -> None:
    # one BLAS thread per process: the matrices are small and the cores are the pool's
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from dualarm.study.worker import warm

    warm()


def _pool_context():
    # fork is the cheapest start (the parent's imports and compiled kernels come along); elsewhere forkserver or spawn
    methods = multiprocessing.get_all_start_methods()
    if sys.platform.startswith("linux") and "fork" in methods:
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def security(ca_file: str | None = None, cert: str | None = None, key: str | None = None):
    """A ``distributed.Security`` requiring TLS from the CA, certificate and key files (None if none given)."""
    if not (ca_file or cert or key):
        return None
    for opt, f in (("--tls-ca-file", ca_file), ("--tls-cert", cert), ("--tls-key", key)):
        if not f:
            raise ConfigError(f"TLS needs --tls-ca-file, --tls-cert and --tls-key; {opt} is missing", opt, prefix=False)
        if not os.path.isfile(f):
            raise ConfigError(f"{opt} {f}: no such file", opt, prefix=False)
    from distributed import Security

    return Security(tls_ca_file=ca_file, tls_client_cert=cert, tls_client_key=key, require_encryption=True)


def check_scheduler(scheduler, sec) -> None:
    """Refuse a scheduler address that is not tcp:// or tls://, and TLS options that do not match it."""
    if scheduler is None or not isinstance(scheduler, str):
        return
    _check_address(scheduler, sec)


def _check_address(address: str, sec) -> None:
    scheme = address.split("://", 1)[0] if "://" in address else ""
    if scheme not in ("tcp", "tls"):
        raise ConfigError(f"--scheduler {address}: give tcp://host:port or tls://host:port", "--scheduler", prefix=False)
    if sec is not None and scheme != "tls":
        raise ConfigError(f"--scheduler {address}: TLS certificates need a tls:// address", "--scheduler", prefix=False)
    if scheme == "tls" and sec is None:
        raise ConfigError(
            f"--scheduler {address}: a tls:// scheduler needs --tls-ca-file, --tls-cert and --tls-key (or security=)",
            "--scheduler", prefix=False,
        )


@contextlib.contextmanager
def executor(workers: int | None = None, scheduler=None, security=None, timeout_s: float = 30.0):
    """Yield ``(executor, slots, description)``: where the runs go (see the module's docstring).

    ``scheduler``: None, an address, or a ``distributed.Client`` already
    connected.  ``slots``: how many runs may usefully be in flight.
    """
    if scheduler is not None:
        from distributed import Client

        own = not isinstance(scheduler, Client)
        if own:
            _check_address(str(scheduler), security)
            try:
                client = Client(str(scheduler), security=security, timeout=timeout_s)
            except (OSError, TimeoutError) as exc:
                raise ConfigError(f"--scheduler {scheduler}: cannot connect ({type(exc).__name__}: {exc})", "--scheduler", prefix=False) from None
        else:
            client = scheduler
        try:
            from dualarm.study.worker import warm

            client.run(warm)  # every worker compiles (or loads) the kernels once, before the first task
            n = max(1, sum(int(w.get("nthreads", 1)) for w in client.scheduler_info()["workers"].values()))
            yield client.get_executor(pure=False), n, f"Dask scheduler {client.scheduler.address} ({n} worker threads)"
        finally:
            if own:
                client.close()
        return
    if workers is None:
        workers = os.cpu_count() or 1
    if workers < 0:
        raise ConfigError(f"must be >= 0 (0: in this process), got {workers}", "--workers")
    if workers == 0:
        yield InlineExecutor(), 1, "this process"
        return
    ctx = _pool_context()
    if ctx.get_start_method() == "fork":
        from dualarm.study.worker import warm

        warm()  # compile (or load) once here: the forked workers inherit the kernels instead of compiling them side by side
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker)
    try:
        yield pool, workers, f"{workers} local worker process{'es' if workers != 1 else ''}"
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    else:
        pool.shutdown(wait=True)


def local_cluster(n_workers: int, threads_per_worker: int = 1):
    """A Dask cluster on this machine, every process bound to 127.0.0.1 (scheduler and workers); returns its Client."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=n_workers, threads_per_worker=threads_per_worker, processes=True, host="127.0.0.1",
        scheduler_port=0, dashboard_address=None,
    )
    return Client(cluster)


__all__ = ["InlineExecutor", "check_scheduler", "executor", "local_cluster", "security"]
