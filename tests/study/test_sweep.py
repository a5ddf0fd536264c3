"""Sweeps end to end: determinism across executors, tables, summary, resume, failures, the CLI and the figures."""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest

from dualarm import ConfigError, sweep
from dualarm.cli import main
from dualarm.outdir import MARKER
from dualarm.study.store import ROWS


@pytest.fixture(scope="module")
def serial(mini_serial):
    return mini_serial


def test_table_columns_rows_and_files(serial):
    f, table, out = serial
    assert table.num_rows == 4 * 2 * 2  # 4 cells x 2 runs x 2 controllers
    cols = table.column_names
    assert cols[:3] == ["run", "seed", "controller"]
    assert cols[3:11] == ["sensor.latency_ms", "dmc.alpha", "sensor.noise_std_mm", "calibration_error.xyz_mm[0]",
                          "calibration_error.xyz_mm[1]", "calibration_error.xyz_mm[2]", "status", "error"]
    for c in ("relative_position_error_mm.rms", "relative_position_error_mm.max", "step_time_us.p99", "no_tracking.rms_mm",
              "warnings", "orientation_error_deg.max", "sensor.dropped"):
        assert c in cols
    d = table.to_pydict()
    assert d["run"] == [r for r in range(8) for _ in range(2)] and d["controller"] == ["dmc", "pid"] * 8
    # the DMC at R = 0.3 without reference softening (cells 0 and 2) fails part-way: its rows say so, and the sweep went on
    failed = {(r, c) for r, c, s in zip(d["run"], d["controller"], d["status"]) if s == "failed"}
    assert failed == {(0, "dmc"), (1, "dmc"), (4, "dmc"), (5, "dmc")}
    assert all("no IK solution" in d["error"][i] for i in range(16) if d["status"][i] == "failed")
    assert all(e is None for e, s in zip(d["error"], d["status"]) if s == "ok")
    assert pq.read_table(out / "runs.parquet").equals(table)
    csv = pcsv.read_csv(out / "runs.csv")
    assert csv.num_rows == 16 and csv.column_names == cols
    np.testing.assert_array_equal(csv["relative_position_error_mm.rms"].to_numpy(zero_copy_only=False),
                                  table["relative_position_error_mm.rms"].to_numpy(zero_copy_only=False))
    for name in (MARKER, "manifest.json", ROWS, "summary.json", "sweep_sensor_latency_ms.png", "sweep_dmc_alpha.png", "sweep_heatmap.png"):
        assert (out / name).is_file(), name


def test_summary_against_the_table(serial):
    _, table, out = serial
    s = json.loads((out / "summary.json").read_text())
    assert s["total_runs"] == s["finished_runs"] == 8 and s["failed_rows"] == 4
    d = table.to_pydict()
    for cell in s["cells"]:
        rows = [i for i in range(16) if d["controller"][i] == cell["controller"]
                and d["sensor.latency_ms"][i] == cell["values"]["sensor.latency_ms"] and d["dmc.alpha"][i] == cell["values"]["dmc.alpha"]]
        ok = [i for i in rows if d["status"][i] == "ok"]
        assert cell["runs"] == len(rows) == 2 and cell["failures"] == len(rows) - len(ok)
        st = cell["metrics"]["relative_position_error_mm.rms"]
        v = np.array([d["relative_position_error_mm.rms"][i] for i in ok])
        assert st["count"] == v.size
        if v.size:
            assert math.isclose(st["mean"], v.mean(), rel_tol=1e-12)
            assert math.isclose(st["std"], float(np.std(v, ddof=1)), rel_tol=1e-9, abs_tol=1e-15)
            assert st["p5"] <= st["p50"] <= st["p95"] and math.isclose(st["p50"], float(np.median(v)), rel_tol=1e-12)
        else:
            assert st["mean"] is None


def test_two_local_workers_give_the_serial_table_bit_for_bit(serial, tmp_path, timing_free):
    f, table, _ = serial
    pooled = sweep(f, tmp_path / "pool", workers=2, figures=False)
    assert timing_free(pooled).equals(timing_free(table))


def test_resume_runs_only_the_missing_runs_and_equals_a_fresh_sweep(serial, tmp_path, timing_free):
    f, table, _ = serial
    out = tmp_path / "resumed"
    part = sweep(f, out, workers=0, max_runs=3, figures=False)
    assert sorted(set(part["run"].to_pylist())) == [0, 1, 2]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is False and manifest["total_runs"] == 8
    # a crash in the middle of writing run 3: the cut-short line is dropped, run 3 runs again
    rows = out / ROWS
    good = rows.read_bytes()
    rows.write_bytes(good + b'{"run": 3, "seed": 1, "values": {"sensor.la')
    first = [json.loads(x)["run"] for x in good.splitlines()]
    full = sweep(f, out, workers=0, figures=False)
    lines = rows.read_bytes().splitlines()
    assert [json.loads(x)["run"] for x in lines[:3]] == first  # kept, not rerun
    assert sorted(json.loads(x)["run"] for x in lines) == list(range(8))
    assert timing_free(full).equals(timing_free(table))
    assert json.loads((out / "manifest.json").read_text())["complete"] is True
    again = sweep(f, out, workers=0, figures=False)  # nothing missing: nothing runs, the same table
    assert again.equals(full) and len(rows.read_bytes().splitlines()) == 8


def test_a_changed_sweep_into_an_old_directory_is_refused(serial, tmp_path, capsys):
    f, _, out = serial
    before = sorted(p.name for p in out.iterdir())
    g = tmp_path / "changed.toml"
    g.write_text(f.read_text().replace("seed = 3", "seed = 4"), encoding="utf-8")
    rc = main(["sweep", str(g), "--out", str(out), "--workers", "0"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "holds another sweep" in err and "seed" in err
    assert sorted(p.name for p in out.iterdir()) == before
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep")
    with pytest.raises(ConfigError, match="was not written by dualarm"):
        sweep(f, other, workers=0)
    assert [p.name for p in other.iterdir()] == ["notes.txt"]


def test_cli_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text('scenario = "paper"\n[grid]\n"sensor.latency_ms" = [0, -5]\n', encoding="utf-8")
    rc = main(["sweep", str(f), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("dualarm: error: ") and err.count("\n") == 1
    assert "grid sensor.latency_ms = -5" in err and not (tmp_path / "o").exists()
    rc = main(["sweep", str(f), "--out", str(tmp_path / "o"), "--scheduler", "http://x:1"])
    assert rc == 2 and "tcp://host:port or tls://host:port" in capsys.readouterr().err
    rc = main(["sweep", str(f), "--out", str(tmp_path / "o"), "--scheduler", "tls://127.0.0.1:1"])
    assert rc == 2 and "needs --tls-ca-file" in capsys.readouterr().err


def test_cli_runs_a_pure_monte_carlo_with_its_histogram(tmp_path, capsys):
    f = tmp_path / "mc.toml"
    f.write_text('scenario = "paper"\ncontrollers = ["dmc"]\nruns = 6\n[set]\n"timing.samples" = 300\n"run.transient_s" = 0.1\n'
                 '[random]\n"sensor.noise_std_mm" = { uniform = [0.0, 0.05] }\n', encoding="utf-8")
    rc = main(["sweep", str(f), "--out", str(tmp_path / "mc"), "--workers", "0", "--max-runs", "4", "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0 and "4 of 6 runs" in out and "rerun the same command" in out
    rc = main(["sweep", str(f), "--out", str(tmp_path / "mc"), "--workers", "0", "--quiet", "--strict"])
    out, err = capsys.readouterr()
    assert "6 of 6 runs" in out
    assert (tmp_path / "mc" / "sweep_histogram.png").is_file()
    t = pq.read_table(tmp_path / "mc" / "runs.parquet")
    assert t.num_rows == 6 and set(t["status"].to_pylist()) == {"ok"}
    # --strict: exit 4 exactly when a row warned (none failed here; the real-time warning depends on the machine)
    warned = [w for w in t["warnings"].to_pylist() if w]
    assert rc == (4 if warned else 0) and ("--strict" in err) == bool(warned)


def test_strict_exits_4_when_a_run_failed_after_writing_everything(serial, tmp_path, capsys):
    f, _, _ = serial  # its DMC fails in 4 runs (see test_table_columns_rows_and_files)
    out = tmp_path / "strict"
    rc = main(["sweep", str(f), "--out", str(out), "--workers", "0", "--quiet", "--strict", "--no-figures", "--max-runs", "2"])
    err = capsys.readouterr().err
    assert rc == 4 and err.splitlines()[-1].startswith("dualarm: error: 2 run(s) failed") and "--strict" in err
    assert pq.read_table(out / "runs.parquet").num_rows == 4 and (out / "summary.json").is_file()
    # without --strict the same failures are rows, and the exit is 0 (the next two runs: 2 and 3, both fine)
    rc = main(["sweep", str(f), "--out", str(out), "--workers", "0", "--quiet", "--no-figures", "--max-runs", "2"])
    assert rc == 0 and pq.read_table(out / "runs.parquet").num_rows == 8
