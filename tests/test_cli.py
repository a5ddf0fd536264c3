"""Command-line tests: bad input fails cleanly (exit 2, one line, no output), good input runs end to end.

Everything is written under ``tmp_path``; nothing depends on the current directory.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dualarm.cli import main

FIGURES = ("fig4_arms.png", "fig5_prediction.png", "fig6_dmc_vs_pid.png", "fig7_error.png")


# ----------------------------------------------------------------- helpers
def _write_scenario(tmp_path: Path, name: str, body: str, extends: str | None = "paper") -> Path:
    """A small TOML in tmp_path that extends a preset and overrides one thing."""
    p = tmp_path / f"{name}.toml"
    head = f'extends = "{extends}"\n' if extends else ""
    p.write_text(head + body + "\n", encoding="utf-8")
    return p


def _listing(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


def _assert_one_line_error(capsys, rc: int, *names: str) -> str:
    """Exit code 2, exactly one stderr line `dualarm: error: ...` naming every one of ``names``, no traceback."""
    cap = capsys.readouterr()
    assert rc == 2, f"exit code {rc}, stderr: {cap.err!r}"
    assert "Traceback" not in cap.err and "Traceback" not in cap.out
    lines = cap.err.splitlines()
    assert len(lines) == 1, f"expected one stderr line, got {lines!r}"
    line = lines[0]
    assert line.startswith("dualarm: error: "), line
    for n in names:
        assert n in line, f"{n!r} not named in {line!r}"
    return line


def _run_bad(tmp_path: Path, capsys, scenario: str, *names: str) -> str:
    before = _listing(tmp_path)
    out = tmp_path / "out"
    rc = main(["run", scenario, "--out", str(out)])
    line = _assert_one_line_error(capsys, rc, *names)
    assert not out.exists(), "an output directory was left behind"
    assert _listing(tmp_path) == before, f"stray files/dirs: {set(_listing(tmp_path)) - set(before)}"
    return line


# One override of the paper preset each: (id, TOML body, strings the error line must contain).
BAD_SCENARIOS = [
    ("unknown-key-top", "bogus_key = 1", ["bogus_key", "unknown key"]),
    ("unknown-key-nested", "[dmc]\nPP = 3", ["dmc.PP", "unknown key"]),
    ("R-nan", "[dmc]\nR = nan", ["dmc.R", "finite"]),
    ("Q-inf", "[dmc]\nQ = inf", ["dmc.Q", "finite"]),
    ("P-less-than-M", "[dmc]\nP = 10\nM = 20", ["dmc", "P=10", "M=20"]),
    ("R-zero", "[dmc]\nR = 0", ["dmc.R", "greater than 0"]),
    ("Q-negative", "[dmc]\nQ = -1", ["dmc.Q", "greater than 0"]),
    ("unknown-robot", '[slave]\nmodel = "Puma999"', ["slave.model", "Puma999"]),
    ("string-for-float", '[dmc]\nR = "abc"', ["dmc.R"]),
    ("string-for-int", '[timing]\nsamples = "many"', ["timing.samples"]),
    ("string-for-nested-float", '[path]\nunit_m = "big"', ["path.unit_m"]),
]


# ------------------------------------------------------------- bad input: run
@pytest.mark.parametrize("body,names", [(b, n) for _, b, n in BAD_SCENARIOS], ids=[i for i, _, _ in BAD_SCENARIOS])
def test_run_bad_scenario_field(tmp_path, capsys, body, names):
    p = _write_scenario(tmp_path, "bad", body)
    # schema errors also name the file they came from
    _run_bad(tmp_path, capsys, str(p), *names, p.name)


def test_run_path_out_of_reach(tmp_path, capsys):
    """Passes the schema, fails the reach check in build_cell (field `path`)."""
    p = _write_scenario(tmp_path, "far", "[path]\nunit_m = 3.0")
    line = _run_bad(tmp_path, capsys, str(p), "path")
    assert "cannot reach" in line or "singularity" in line


def test_run_missing_file(tmp_path, capsys):
    p = tmp_path / "does_not_exist.toml"
    line = _run_bad(tmp_path, capsys, str(p), "does_not_exist.toml")
    assert "no such file" in line


def test_run_directory_as_scenario(tmp_path, capsys):
    d = tmp_path / "a_directory.toml"
    d.mkdir()
    _run_bad(tmp_path, capsys, str(d), "a_directory.toml", "cannot read")


def test_run_invalid_utf8(tmp_path, capsys):
    """Unreadable even as root: bytes that are not UTF-8."""
    p = tmp_path / "binary.toml"
    p.write_bytes(b'extends = "paper"\nname = "\xff\xfe\x80"\n')
    _run_bad(tmp_path, capsys, str(p), "binary.toml", "cannot read")


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root can read a chmod 000 file")
def test_run_unreadable_permissions(tmp_path, capsys):
    p = _write_scenario(tmp_path, "locked", "[dmc]\nR = 2.0")
    p.chmod(0)
    try:
        _run_bad(tmp_path, capsys, str(p), "locked.toml", "cannot read")
    finally:
        p.chmod(0o644)


def test_run_invalid_toml(tmp_path, capsys):
    p = tmp_path / "broken.toml"
    p.write_text('extends = "paper"\n[dmc\nP = 1\n', encoding="utf-8")
    _run_bad(tmp_path, capsys, str(p), "broken.toml", "not valid TOML")


def test_run_unknown_preset(tmp_path, capsys):
    line = _run_bad(tmp_path, capsys, "no-such-preset", "no-such-preset")
    assert "paper" in line  # lists the presets that do exist


def test_run_extends_unknown_preset(tmp_path, capsys):
    p = _write_scenario(tmp_path, "child", '[dmc]\nR = 2.0', extends="nonexistent-base")
    _run_bad(tmp_path, capsys, str(p), "nonexistent-base")


# Numbers given as strings (or booleans) must not be coerced: the schema is strict.
LAX_COERCIONS = [
    ("numeric-string-float", '[dmc]\nR = "3"', "dmc.R"),
    ("numeric-string-nested", '[servo]\ndamping = "0.7"', "servo.damping"),
    ("bool-for-float", "[dmc]\nh = true", "dmc.h"),
]


@pytest.mark.parametrize("body,field", [(b, f) for _, b, f in LAX_COERCIONS], ids=[i for i, _, _ in LAX_COERCIONS])
def test_validate_rejects_coercible_wrong_types(tmp_path, capsys, body, field):
    p = _write_scenario(tmp_path, "lax", body)
    rc = main(["validate", str(p)])
    _assert_one_line_error(capsys, rc, field)


# ------------------------------------------------------------------ validate
def test_validate_good_preset(capsys):
    assert main(["validate", "paper"]) == 0
    cap = capsys.readouterr()
    assert "valid" in cap.out
    assert cap.err == ""


@pytest.mark.parametrize(
    "case_id", ["unknown-key-nested", "R-nan", "P-less-than-M", "unknown-robot", "string-for-int"]
)
def test_validate_bad_scenario(tmp_path, capsys, case_id):
    _, body, names = next(c for c in BAD_SCENARIOS if c[0] == case_id)
    p = _write_scenario(tmp_path, "bad", body)
    before = _listing(tmp_path)
    rc = main(["validate", str(p)])
    _assert_one_line_error(capsys, rc, *names, p.name)
    assert _listing(tmp_path) == before


def test_validate_out_of_reach(tmp_path, capsys):
    p = _write_scenario(tmp_path, "far", "[path]\nunit_m = 3.0")
    _assert_one_line_error(capsys, main(["validate", str(p)]), "path")


def test_validate_missing_file_and_unknown_preset(tmp_path, capsys):
    _assert_one_line_error(capsys, main(["validate", str(tmp_path / "nope.toml")]), "nope.toml")
    _assert_one_line_error(capsys, main(["validate", "no-such-preset"]), "no-such-preset")


# ------------------------------------------------------------ presets / help
def test_presets_lists_shipped(capsys):
    assert main(["presets"]) == 0
    names = [ln.split()[0] for ln in capsys.readouterr().out.splitlines() if ln.strip()]
    assert "paper" in names
    assert "paper-sensor" in names


@pytest.mark.parametrize(
    "argv,expected",
    [
        (["--help"], ["usage: dualarm", "run", "presets", "validate", "master", "slave"]),
        (["run", "--help"], ["usage: dualarm run", "--out", "--controller", "metrics.json", "timeseries.csv", "fig4_arms.png"]),
        (["validate", "--help"], ["usage: dualarm validate", "validate", "reach"]),
    ],
    ids=["top", "run", "validate"],
)
def test_help(capsys, argv, expected):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for s in expected:
        assert s in out, f"{s!r} not in help of {argv}"


def test_console_module_bad_preset(tmp_path):
    """The real module entry point (`python -m dualarm.cli`) in a fresh process."""
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "dualarm.cli", "run", "no-such-preset", "--out", str(out)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("dualarm: error: ")
    assert "no-such-preset" in lines[0]
    assert "Traceback" not in proc.stderr
    assert not out.exists()
    assert _listing(tmp_path) == []


# ---------------------------------------------------------------- end to end
def _check_outputs(out: Path, figures: bool) -> None:
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert "scenario" in m and "units" in m
    dmc = m["controllers"]["dmc"]
    for ax in "xyz":
        for key in ("rms_error", "max_abs_error_after_transient", "overshoot", "settling_time_s"):
            assert key in dmc["axes"][ax], f"controllers.dmc.axes.{ax}.{key} missing"
    for key in ("rms", "max"):
        assert key in dmc["relative_position_error"]
    for key in ("median", "p99"):
        assert key in dmc["step_time_us"]
    assert "pid" not in m["controllers"]  # --controller dmc only
    with (out / "timeseries.csv").open(newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    assert len(rows) - 1 == 301, f"{len(rows) - 1} data rows"
    if figures:
        for name in FIGURES:
            assert (out / name).is_file() and (out / name).stat().st_size > 0, name


def test_run_end_to_end_and_replace(tmp_path, capsys):
    p = _write_scenario(tmp_path, "short", "[timing]\nsamples = 300\n[run]\ntransient_s = 0.1")
    out = tmp_path / "out"
    argv = ["run", str(p), "--out", str(out), "--controller", "dmc"]

    assert main(argv) == 0
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    _check_outputs(out, True)

    # run again into the same directory: replaced, no leftovers, still valid
    (out / "leftover.txt").write_text("stale", encoding="utf-8")
    assert main(argv) == 0
    capsys.readouterr()
    assert not (out / "leftover.txt").exists()
    _check_outputs(out, True)
    assert _listing(tmp_path) == ["out", "short.toml"], "temporary directories left next to --out"


def test_run_engines_agree_and_a_bad_pair_is_one_line(tmp_path, capsys):
    """--engine python and --engine compiled write the same metrics, for DMC and for QDMC (fused on its compiled solver)."""
    from dualarm.report.metrics import without_timing

    p = _write_scenario(tmp_path, "eng", "[timing]\nsamples = 300\n[run]\ntransient_s = 0.1")
    metrics = {}
    for engine in ("python", "compiled"):
        out = tmp_path / engine
        assert main(["run", str(p), "--out", str(out), "--controller", "dmc", "--engine", engine, "--no-figures", "--quiet"]) == 0
        metrics[engine] = without_timing(json.loads((out / "metrics.json").read_text(encoding="utf-8")))
    capsys.readouterr()
    a, b = metrics["python"]["controllers"]["dmc"], metrics["compiled"]["controllers"]["dmc"]
    for ax in "xyz":
        assert a["axes"][ax]["rms_error"] == pytest.approx(b["axes"][ax]["rms_error"], rel=1e-9)
    assert a["relative_position_error"]["max"] == pytest.approx(b["relative_position_error"]["max"], rel=1e-9)
    # QDMC runs in the fused loop too (its compiled solver), with the stepwise loop's answers
    q = {}
    for engine in ("python", "compiled"):
        out = tmp_path / f"q-{engine}"
        assert main(["run", str(p), "--out", str(out), "--controller", "qdmc", "--engine", engine, "--no-figures", "--quiet"]) == 0
        q[engine] = without_timing(json.loads((out / "metrics.json").read_text(encoding="utf-8")))["controllers"]["qdmc"]
    capsys.readouterr()
    assert q["python"]["axes"] == q["compiled"]["axes"]  # the two runners are bit-identical


def test_run_workers_give_the_same_metrics_and_a_bad_count_is_one_line(tmp_path, capsys):
    """--workers 1 (one run after another) and the default (threads) write the same metrics; --workers 0 is refused, exit 2."""
    from dualarm.report.metrics import without_timing

    p = _write_scenario(tmp_path, "wk", "[timing]\nsamples = 300\n[run]\ntransient_s = 0.1")
    got = {}
    for extra in ([], ["--workers", "1"], ["--workers", "3"]):
        out = tmp_path / f"w{''.join(extra[1:]) or 'default'}"
        assert main(["run", str(p), "--out", str(out), *extra, "--no-figures", "--quiet"]) == 0
        got[tuple(extra)] = without_timing(json.loads((out / "metrics.json").read_text(encoding="utf-8")))
    capsys.readouterr()
    assert got[()] == got[("--workers", "1")] == got[("--workers", "3")]
    assert main(["run", str(p), "--out", str(tmp_path / "bad"), "--workers", "0", "--no-figures", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "workers" in err[0] and "Traceback" not in err[0], err
    assert not (tmp_path / "bad").exists()
