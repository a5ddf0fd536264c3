"""``dualarm sweep``: a parameter sweep or Monte-Carlo study from a sweep file, locally or on a Dask cluster."""

from __future__ import annotations

import argparse
from pathlib import Path

from dualarm.cli._common import EXIT_WARNINGS, err, warn

SWEEP_FILES = (
    "runs.parquet / runs.csv  one row per run and controller: run, seed, controller, every varied value, "
    "status (ok/failed), error, warnings, the flattened metrics and no_tracking.*",
    "summary.json       per grid cell and controller: count, mean, std, p5/p50/p95 and failures of the main metrics",
    "runs.jsonl         every finished run as it came (appended and flushed: what a rerun resumes from)",
    "manifest.json      the sweep's fingerprint (a changed sweep file into an old directory is refused)",
    "sweep_*.png        the metric against each grid axis (p5-p95 band), a heatmap of two axes, "
    "a histogram of a Monte-Carlo; each with the no-tracking line",
    "report.html        with --report: the figures as interactive plots, the table of cells and every failed "
    "run's message, one offline file (also: dualarm report DIR)",
)


def add_parser(sub) -> None:
    r = sub.add_parser(
        "sweep",
        help="run a parameter sweep or Monte-Carlo study (local processes or a Dask cluster)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Run every cell of a sweep file's [grid] (and its [random] draws) 'runs' times, on local worker "
            "processes or a Dask cluster, and write one table row per run and controller.\n\n"
            "Every run's scenario is validated before anything runs. Rerun the same command after an "
            "interruption and only the missing runs are run. A failed run is a row (status failed), not the "
            "end of the sweep.\n\nFiles written:\n  " + "\n  ".join(SWEEP_FILES) + "\n\n"
            "Security: a Dask scheduler runs whatever it is sent; never let one listen on an untrusted network "
            "without TLS (tls:// with --tls-ca-file, --tls-cert, --tls-key). Nothing read back from --out is "
            "unpickled (JSON, CSV and Parquet only).\n\n"
            "exit codes: 0 done (failed runs are rows, counted in the last line); 2 bad input or an --out that "
            "may not be written; 3 runs were lost to a dead worker (the finished ones are kept: rerun to finish); "
            "4 --strict and a run failed or warned (after writing every result); "
            "130 interrupted (the finished runs are kept: rerun to finish)"
        ),
    )
    r.add_argument("file", type=Path, help="the sweep file (TOML), see sweeps/*.toml")
    r.add_argument("--out", required=True, type=Path, help="result directory: absent, empty, or this sweep's own (resumed)")
    r.add_argument("--workers", type=int, default=None, metavar="N", help="local worker processes (default: every core; 0: in this process)")
    r.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, tcp://host:port or tls://host:port")
    r.add_argument("--tls-ca-file", metavar="FILE", help="CA certificate of a tls:// scheduler")
    r.add_argument("--tls-cert", metavar="FILE", help="this client's certificate for a tls:// scheduler")
    r.add_argument("--tls-key", metavar="FILE", help="this client's private key for a tls:// scheduler")
    r.add_argument("--max-runs", type=int, metavar="N", help="run at most N of the missing runs (rerun for the rest)")
    r.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    r.add_argument("--report", action="store_true", help="also write DIR/report.html (interactive, offline; see dualarm report)")
    r.add_argument("--strict", action="store_true",
                   help="exit 4 when any run failed or warned (after writing every result, like run --strict)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    from dualarm.errors import ConfigError
    from dualarm.study import sweep

    if args.max_runs is not None and args.max_runs < 0:
        raise ConfigError(f"must be >= 0, got {args.max_runs}", "--max-runs")
    if args.workers is not None and args.scheduler:
        raise ConfigError("--workers and --scheduler exclude each other (the cluster's workers run the runs)", "--workers")
    import sys

    table = sweep(
        args.file, args.out, workers=args.workers, scheduler=args.scheduler, max_runs=args.max_runs,
        tls_ca_file=args.tls_ca_file, tls_cert=args.tls_cert, tls_key=args.tls_key,
        figures=not args.no_figures, progress=not args.quiet and sys.stderr.isatty(), command=args.command_line,
    )
    d = table.select(["run", "status", "warnings"]).to_pydict() if table.num_rows else {"run": [], "status": [], "warnings": []}
    runs = len(set(d["run"]))
    failed = sorted({r for r, s in zip(d["run"], d["status"]) if s != "ok"})
    warned = sorted({r for r, w in zip(d["run"], d["warnings"]) if w})
    from dualarm.study.spec import load_sweep

    total = load_sweep(args.file).n_runs
    if failed:
        warn(f"{len(failed)} of {runs} runs failed (rows with status 'failed', the error in column 'error'); first: run {failed[0]}")
    print(f"{runs} of {total} runs in {args.out} (runs.parquet, runs.csv, summary.json)")
    if runs < total:
        print(f"rerun the same command to run the remaining {total - runs}")
    if args.report:
        from dualarm.report.html import write_report

        print(f"report written to {write_report(args.out)}")
    if args.strict and (failed or warned):
        return err(f"{len(failed)} run(s) failed and {len(warned)} warned, and --strict (first: run {min(failed + warned)})",
                   EXIT_WARNINGS)
    return 0


__all__ = ["add_parser", "run"]
