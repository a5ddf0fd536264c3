"""The output rule, failed runs, warnings and exit codes of `dualarm run` / `validate`.

Rule (README, "Outputs"): --out may be absent, empty, or a directory dualarm
wrote (marker file); anything else is refused before any work with exit 2 and
one line; results are moved into place at the end with the usual modes.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from dualarm.cli import main
from dualarm.outdir import MARKER

SHORT = '[timing]\nsamples = 300\n[run]\ntransient_s = 0.1\ncontrollers = ["dmc"]\n'


def _scenario(tmp_path: Path, body: str = SHORT, name: str = "short", extends: str = "paper") -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(f'extends = "{extends}"\n{body}\n', encoding="utf-8")
    return p


def _one_error_line(capsys, rc: int, code: int, *names: str) -> str:
    cap = capsys.readouterr()
    assert rc == code, f"exit {rc}, stderr {cap.err!r}"
    assert "Traceback" not in cap.err + cap.out
    errors = [ln for ln in cap.err.splitlines() if ln.startswith("dualarm: error: ")]
    assert len(errors) == 1, cap.err
    for n in names:
        assert n in errors[0], f"{n!r} not in {errors[0]!r}"
    return errors[0]


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if anything is simulated: refusals must come before any work."""
    import dualarm.sim.closed_loop as cl

    def boom(*a, **k):
        raise AssertionError("simulate() was called before the output directory was checked")

    monkeypatch.setattr(cl, "simulate", boom)


# ------------------------------------------------------------- the output rule
def test_a_users_directory_is_never_replaced(tmp_path, capsys, no_simulation):
    keep = tmp_path / "keep"
    keep.mkdir()
    (keep / "data.txt").write_text("precious", encoding="utf-8")
    p = _scenario(tmp_path)
    rc = main(["run", str(p), "--out", str(keep), "--no-figures"])
    line = _one_error_line(capsys, rc, 2, "--out", "keep", "not written by dualarm")
    assert "choose another directory" in line
    assert (keep / "data.txt").read_text(encoding="utf-8") == "precious"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["keep", "short.toml"]


def test_the_current_directory_is_never_replaced(tmp_path, capsys, monkeypatch, no_simulation):
    (tmp_path / "notes.md").write_text("mine", encoding="utf-8")
    p = _scenario(tmp_path)
    monkeypatch.chdir(tmp_path)
    rc = main(["run", str(p), "--out", ".", "--no-figures"])
    _one_error_line(capsys, rc, 2, "--out .", "not written by dualarm")
    assert (tmp_path / "notes.md").read_text(encoding="utf-8") == "mine"


def test_a_file_is_never_replaced(tmp_path, capsys, no_simulation):
    f = tmp_path / "result"
    f.write_text("a file", encoding="utf-8")
    p = _scenario(tmp_path)
    rc = main(["run", str(p), "--out", str(f), "--no-figures"])
    _one_error_line(capsys, rc, 2, "--out", "not a directory")
    assert f.read_text(encoding="utf-8") == "a file"


@pytest.mark.parametrize("target", ["/proc/dualarm-x", "/proc/self/no/such/dir", "FILE/sub"])
def test_an_unwritable_target_is_refused_before_the_run(tmp_path, capsys, no_simulation, target):
    (tmp_path / "FILE").write_text("x", encoding="utf-8")
    target = str(tmp_path / target) if target.startswith("FILE") else target
    p = _scenario(tmp_path)
    rc = main(["run", str(p), "--out", target, "--no-figures"])
    _one_error_line(capsys, rc, 2, "--out", target)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["FILE", "short.toml"]


@pytest.mark.parametrize("mask", [0o022, 0o027])
def test_written_directory_modes_follow_the_umask_and_carry_the_marker(tmp_path, capsys, mask):
    p = _scenario(tmp_path)
    out = tmp_path / "a" / "b" / "out"  # missing parents are created
    old = os.umask(mask)
    try:
        assert main(["run", str(p), "--out", str(out), "--no-figures", "--quiet"]) == 0
    finally:
        os.umask(old)
    capsys.readouterr()
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~mask
    for f in out.iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o666 & ~mask, f.name
    marker = json.loads((out / MARKER).read_text(encoding="utf-8"))
    assert marker["written_by"] == "dualarm" and marker["version"]
    assert "run" in marker["command"] and str(out) in marker["command"]
    # an empty directory is fine too, and a dualarm result is replaced
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["run", str(p), "--out", str(empty), "--no-figures", "--quiet"]) == 0
    assert (empty / "metrics.json").is_file()
    assert main(["run", str(p), "--out", str(out), "--no-figures", "--quiet"]) == 0
    capsys.readouterr()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a", "empty", "short.toml"]


def test_an_interrupted_write_leaves_the_earlier_result(tmp_path, capsys, monkeypatch):
    p = _scenario(tmp_path)
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--no-figures", "--quiet"]) == 0
    before = (out / "metrics.json").read_bytes()
    import dualarm.report.timeseries as ts

    def broken(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(ts, "write_timeseries", broken)
    assert main(["run", str(p), "--out", str(out), "--no-figures", "--quiet"]) == 130
    capsys.readouterr()
    assert (out / "metrics.json").read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out", "short.toml"]


# ------------------------------------------------------------- failed runs
FAILING = "[dmc]\nR = 1.0\nalpha = 0.0\n[timing]\nsamples = 400\n[run]\ncontrollers = [\"dmc\", \"pid\"]\n"


def test_a_failed_run_exits_3_and_writes_what_happened(tmp_path, capsys):
    """The README's bad tuning (R = 1, no softening) ends in an IK failure: exit 3, results up to it written."""
    p = _scenario(tmp_path, FAILING, "bad-tuning")
    out = tmp_path / "out"
    rc = main(["run", str(p), "--out", str(out), "--no-figures"])
    line = _one_error_line(capsys, rc, 3, "dmc", "sample", "t=", "target", "likely cause", "dmc.R")
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert m["status"] == "failed" and m["error"] in line
    fail = m["controllers"]["dmc"]["failure"]
    k = fail["sample"]
    assert 1 < k < 400 and fail["time_s"] == pytest.approx(k * 1e-3)
    assert fail["command_jump_mm"] > 10  # the cause it names: a command that jumps far beyond the path's speed
    assert "failure" not in m["controllers"]["pid"]  # the other controller ran to the end
    from dualarm.report.timeseries import read_timeseries

    ts = read_timeseries(out / "timeseries.csv")
    assert len(ts["t_s"]) == 401
    dmc_x = ts["dmc_actual_x_m"]
    assert np.all(np.isfinite(dmc_x[:k])) and np.all(np.isnan(dmc_x[k:]))
    assert np.all(np.isfinite(ts["pid_actual_x_m"]))


def test_failed_runs_agree_between_the_engines(tmp_path):
    """Both loops stop at the same sample and keep the same rows."""
    from dualarm import load_scenario, simulate
    from dualarm.errors import UnreachableTarget

    p = _scenario(tmp_path, FAILING.replace('"dmc", "pid"', '"dmc"'), "bad-tuning")
    runs = {}
    for engine in ("python", "compiled"):
        with pytest.raises(UnreachableTarget) as exc:
            simulate(load_scenario(p), engine=engine)
        runs[engine] = exc.value.result["dmc"]
        assert exc.value.result.failed and exc.value.result.metrics["status"] == "failed"
    a, b = runs["python"], runs["compiled"]
    assert a.failure["sample"] == b.failure["sample"] == len(a.t_s) == len(b.t_s)
    for name in ("reference", "actual", "command", "q_slave", "q_master", "deviation_estimate"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9, err_msg=name)
    assert a.sensor_stats == b.sensor_stats and a.sensor_stats["acquired"] > 0


def test_validate_runs_the_controllers_so_valid_means_runs(tmp_path, capsys):
    p = _scenario(tmp_path, FAILING, "bad-tuning")
    rc = main(["validate", str(p)])
    _one_error_line(capsys, rc, 3, "dry run", "dmc", "likely cause")
    assert main(["validate", str(p), "--no-dry-run"]) == 0
    assert "no dry run" in capsys.readouterr().out
    assert sorted(x.name for x in tmp_path.iterdir()) == ["bad-tuning.toml"]


# ------------------------------------------------------------- warnings
def test_a_blind_laser_warns_and_strict_exits_4(tmp_path, capsys):
    p = _scenario(tmp_path, SHORT + "[sensor]\nmax_range_mm = 10.0\n", "blind")
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--no-figures", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "dualarm: warning: dmc: the laser saw the target in 0.0 %" in err and "out of range" in err
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert m["status"] == "ok" and len(m["warnings"]) == 1 and "laser" in m["warnings"][0]
    rc = main(["run", str(p), "--out", str(out), "--no-figures", "--quiet", "--strict"])
    assert rc == 4
    assert (out / "metrics.json").is_file()  # the results are written all the same
    capsys.readouterr()


def test_noise_fed_through_warns(tmp_path, capsys):
    """A 100 Hz laser with 0.05 mm noise through a 20 Hz tracker: the command races far beyond the seam's speed."""
    body = (
        '[path]\nstart_mm = [0.0, -10.0, 0.0]\nend_mm = [0.0, 10.0, 0.0]\n'
        "[sensor]\nrate_hz = 100.0\nnoise_std_mm = 0.05\ndeviation_filter_hz = 20.0\ndeviation_filter_order = 2\n[timing]\ndwell_s = 0.05\n"
    )
    p = _scenario(tmp_path, body, "noisy", extends="seam-line")
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--no-figures", "--quiet", "--strict"]) == 4
    err = capsys.readouterr().err
    assert "exceeds 10 x the path's 20.0 mm/s" in err and "sensor.deviation_filter_hz" in err


def test_a_fast_catch_up_after_a_protective_stop_is_named_as_such(tmp_path, capsys):
    """A 120 ms blackout stops the slave (data older than 40 ms) while the master goes on at 20 mm/s; on resuming the DMC
    catches up far faster than the seam: the warning names the stop, when, and the key that limits the move."""
    body = (
        '[path]\nstart_mm = [0.0, -5.0, 0.0]\nend_mm = [0.0, 5.0, 0.0]\n[timing]\ndwell_s = 0.05\n'
        "[supervisor]\nenabled = true\nmax_data_age_ms = 40.0\n"
        '[[faults]]\nkind = "blackout"\nstart_s = 0.3\nduration_s = 0.12\n'
    )
    p = _scenario(tmp_path, body, "stop", extends="seam-line")
    assert main(["run", str(p), "--out", str(tmp_path / "out"), "--no-figures", "--quiet", "--strict"]) == 4
    line = [ln for ln in capsys.readouterr().err.splitlines() if "command speed" in ln]
    assert len(line) == 1 and "(the catch-up after a protective stop): limit the move with dmc.max_speed_m_s" in line[0], line
    t = float(line[0].split(" at t = ")[1].split(" s ")[0])
    assert 0.42 <= t <= 0.6, t  # after the data came back (0.42 s) and the resume, not during the stop
    # without the blackout nothing warns
    p2 = _scenario(tmp_path, body.split("[[faults]]")[0], "nostop", extends="seam-line")
    assert main(["run", str(p2), "--out", str(tmp_path / "out2"), "--no-figures", "--quiet", "--strict"]) == 0


def test_timing_and_fallback_warnings_follow_their_rules(tmp_path):
    """The real-time and QP-fallback warnings from the recorded step times and solver counts."""
    from dualarm import load_scenario, simulate
    from dualarm.report.metrics import compute_metrics

    r = simulate(load_scenario(_scenario(tmp_path)))
    assert r.metrics["warnings"] == []
    run = r["dmc"]
    run.step_time_s = np.full_like(run.step_time_s, 0.5e-3)
    run.step_time_s[-3:] = 2e-3  # 3 of 300 samples late: p99 stays inside the period
    assert compute_metrics(r)["warnings"] == []
    run.step_time_s[-10:] = 2e-3  # 10 of 300: the p99 is late
    w = compute_metrics(r)["warnings"]
    assert len(w) == 1 and "not real time" in w[0] and "1000 us" in w[0]
    run.step_time_s[:] = 0.5e-3
    run.controller_stats = {"qp_solves": 300, "qp_fallbacks": 2}
    w = compute_metrics(r)["warnings"]
    assert w == ["dmc: the QP fell back to the clipped unconstrained move in 2 of 300 samples"]


# ------------------------------------------------------------- library
def test_library_surface():
    import dualarm

    assert {"load_scenario", "simulate"} <= set(dir(dualarm))


def test_missing_controller_lists_what_ran(tmp_path):
    from dualarm import load_scenario, simulate

    r = simulate(load_scenario(_scenario(tmp_path)))
    with pytest.raises(KeyError, match=r"'qdmc'.*'dmc'"):
        r["qdmc"]


def test_presets_are_aligned_and_help_lists_every_file(capsys):
    assert main(["presets"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.strip()]
    starts = {len(ln) - len(ln.split(None, 1)[1]) for ln in lines}
    assert len(starts) == 1, lines  # every description starts in the same column
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = capsys.readouterr().out
    for f in ("metrics.json", "scenario.json", "timeseries.csv", "fig8_limits.png", "fig9_seam_error.png", MARKER):
        assert f in out, f
    for code in ("2", "3", "4"):
        assert f"{code} " in out


def test_a_run_that_fails_at_its_first_command_is_reported_not_a_traceback(tmp_path, capsys):
    """R = 0.01 without softening: the very first command is out of reach; metrics of a one-row run are null, not an IndexError."""
    p = _scenario(tmp_path, '[dmc]\nR = 0.01\nalpha = 0.0\n[timing]\nsamples = 300\n[run]\ncontrollers = ["dmc", "pid"]\n', "first")
    out = tmp_path / "out"
    rc = main(["run", str(p), "--out", str(out), "--no-figures"])
    _one_error_line(capsys, rc, 3, "dmc", "likely cause")
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    dmc = m["controllers"]["dmc"]
    assert m["status"] == "failed" and dmc["failure"]["sample"] == 1  # the first command (seeded, deterministic)
    assert all(dmc["axes"][a][k] is None for a in "xyz" for k in ("rms_error", "overshoot", "settling_time_s"))
    assert "failure" not in m["controllers"]["pid"]
    assert m["claims"]["dmc_beats_pid_rms"] is False
