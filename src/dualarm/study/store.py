"""A sweep's result directory: manifest, finished runs appended as they come, tables, resume.

Layout of ``DIR``::

    .dualarm-result   the output rule's marker (version, command, time)
    manifest.json     the sweep's fingerprint, size, axes, and whether it is complete
    runs.jsonl        one JSON line per finished run (all its controllers), appended and flushed
    runs.parquet      the table: one row per run and controller (written at the end)
    runs.csv          the same table as CSV
    summary.json      per grid cell and controller: count, mean, std, p5/p50/p95, failures

Resuming: rerunning the same sweep into its directory runs only the runs
missing from ``runs.jsonl`` (a line cut short by a crash is dropped); a
directory holding another sweep (its file, scenario or seed changed: another
fingerprint) is refused.  Everything read back is JSON (never pickle), so a
directory from someone else cannot run code.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import time
from pathlib import Path

from dualarm.errors import ConfigError
from dualarm.outdir import MARKER, ResultDir

MANIFEST = "manifest.json"
ROWS = "runs.jsonl"
#: the first columns of the table, in this order; then the varied values, then the metrics (sorted)
FIRST = ("run", "seed", "controller")
AFTER_VALUES = ("status", "error", "warnings")


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    write(tmp)
    os.replace(tmp, path)


class SweepDir:
    """The directory of one sweep (see the module's docstring); ``open`` checks it before any work."""

    def __init__(self, path, fingerprint: str, manifest: dict, command: str = "dualarm sweep", option: str = "--out"):
        self.rd = ResultDir(path, command=command, option=option)
        self.path = self.rd.path
        self.fingerprint = fingerprint
        self.manifest = dict(manifest, fingerprint=fingerprint)
        self.command = command
        self._fh = None
        self._last_sync = 0.0

    def _error(self, why: str) -> ConfigError:
        return ConfigError(f"{self.rd.option} {self.rd.given}: {why}", self.rd.option, prefix=False)

    def existing(self) -> dict | None:
        """The manifest of a sweep already in the directory (checked against ours), or None for a new directory."""
        p = self.path
        if p.is_dir() and (p / MARKER).is_file():
            mf = p / MANIFEST
            if not mf.is_file():
                raise self._error("holds a dualarm result that is not a sweep; choose another directory")
            try:
                old = json.loads(mf.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise self._error(f"its {MANIFEST} cannot be read ({type(exc).__name__}); choose another directory") from None
            fp = old.get("fingerprint") if isinstance(old, dict) else None
            if fp != self.fingerprint:
                raise self._error(
                    f"holds another sweep (fingerprint {str(fp)[:12]}, this one {self.fingerprint[:12]}: the sweep file, "
                    "its scenario or its seed changed); choose another directory to start afresh"
                )
            return old
        self.rd.check()  # absent, or empty: the output rule decides
        return None

    def open(self) -> set[int]:
        """Create or reopen the directory; returns the indices of the runs already finished."""
        old = self.existing()
        p = self.path
        if old is None:
            self.rd._make_parents()
            p.mkdir(exist_ok=True)
            from dualarm import __version__

            (p / MARKER).write_text(
                json.dumps({"written_by": "dualarm", "version": __version__, "command": self.command, "time_utc": _now()}, indent=2) + "\n",
                encoding="utf-8",
            )
            self.manifest.update(created_utc=_now(), complete=False)
            self._write_manifest()
        else:
            self.manifest.update(created_utc=old.get("created_utc", _now()), complete=False)
            self._write_manifest()
        done = {int(r["run"]) for r in self.records()}
        self._fh = open(p / ROWS, "a", encoding="utf-8")
        return done

    def _write_manifest(self) -> None:
        text = json.dumps(self.manifest, indent=2, default=str) + "\n"
        _atomic_write(self.path / MANIFEST, lambda t: t.write_text(text, encoding="utf-8"))

    def records(self) -> list[dict]:
        """The finished runs in ``runs.jsonl`` (first record per run; a cut-short last line is dropped and cut off)."""
        f = self.path / ROWS
        if not f.is_file():
            return []
        data = f.read_bytes()
        out, seen, good_end = [], set(), 0
        pos = 0
        for line in data.splitlines(keepends=True):
            pos += len(line)
            if not line.endswith(b"\n"):
                break  # a line the crash cut short: dropped, and cut off so that appending continues cleanly
            try:
                rec = json.loads(line)
            except ValueError:
                break
            good_end = pos
            if isinstance(rec, dict) and isinstance(rec.get("run"), int) and rec["run"] not in seen:
                seen.add(rec["run"])
                out.append(rec)
        if good_end < len(data):
            with open(f, "r+b") as fh:
                fh.truncate(good_end)
        return out

    def append(self, record: dict) -> None:
        """Append one finished run and flush it (fsync at most once a second)."""
        self._fh.write(json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n")
        self._fh.flush()
        now = time.monotonic()
        if now - self._last_sync > 1.0:
            os.fsync(self._fh.fileno())
            self._last_sync = now

    def close(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None

    def finish(self, table, summary: dict, complete: bool) -> None:
        """Write the table (Parquet and CSV) and the summary beside the runs, each file replaced atomically."""
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq

        _atomic_write(self.path / "runs.parquet", lambda t: pq.write_table(table, t))
        _atomic_write(self.path / "runs.csv", lambda t: pcsv.write_csv(table, t))
        text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
        _atomic_write(self.path / "summary.json", lambda t: t.write_text(text, encoding="utf-8"))
        self.manifest.update(complete=complete, finished_runs=summary.get("finished_runs"), updated_utc=_now())
        self._write_manifest()


def _flat_values(values: dict) -> dict:
    out = {}
    for k, v in values.items():
        if isinstance(v, list):
            for i, x in enumerate(v):
                out[f"{k}[{i}]"] = x
        else:
            out[k] = v
    return out


def build_table(records: list[dict], varied_keys: list[str], controllers: list[str]):
    """The pyarrow table of finished runs: one row per run and controller, in run then controller order."""
    import pyarrow as pa

    order = {c: i for i, c in enumerate(controllers)}
    rows = []
    for rec in sorted(records, key=lambda r: r["run"]):
        vals = _flat_values({k: rec["values"][k] for k in varied_keys if k in rec["values"]})
        for row in sorted(rec["rows"], key=lambda r: order.get(r["controller"], len(order))):
            rows.append({"run": rec["run"], "seed": rec["seed"], "controller": row["controller"], **vals, **row})
    if not rows:
        return pa.table({c: pa.array([], type=pa.string()) for c in FIRST + AFTER_VALUES})
    value_cols = []
    for rec in records[:1]:
        value_cols = list(_flat_values({k: rec["values"][k] for k in varied_keys if k in rec["values"]}))
    fixed = set(FIRST) | set(AFTER_VALUES) | set(value_cols)
    metric_cols = sorted({k for r in rows for k in r} - fixed)
    cols = list(FIRST) + value_cols + list(AFTER_VALUES) + metric_cols
    arrays = {}
    for c in cols:
        col = [r.get(c) for r in rows]
        kinds = {type(v) for v in col if v is not None}
        if kinds == {int, float}:
            col = [None if v is None else float(v) for v in col]
        if kinds and kinds <= {int}:
            arrays[c] = pa.array(col, type=pa.int64())
        elif kinds and kinds <= {int, float}:
            arrays[c] = pa.array(col, type=pa.float64())
        elif not kinds:
            arrays[c] = pa.array(col, type=pa.float64() if c not in AFTER_VALUES else pa.string())
        else:
            arrays[c] = pa.array(col)
    return pa.table(arrays)


__all__ = ["MANIFEST", "ROWS", "SweepDir", "build_table"]
