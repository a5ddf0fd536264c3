"""``dualarm calibrate`` on its own parser: the simulate -> calibrate loop, --json, --out, bad input.

The tests build their own parser with :func:`dualarm.cli.calibrate.add_parser`
(``dualarm calibrate`` through :func:`dualarm.cli.main` is tested too).
Everything is written under ``tmp_path``.
"""

from __future__ import annotations

import argparse
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dualarm.cli.calibrate import add_parser, run
from dualarm.coordination.calibration import COLUMNS
from dualarm.coordination.frames import transform


def cli(*argv) -> int:
    p = argparse.ArgumentParser(prog="dualarm")
    add_parser(p.add_subparsers(dest="command"))
    return run(p.parse_args(["calibrate", *map(str, argv)]))


def listing(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


def assert_one_line_error(capsys, rc, *needles) -> str:
    cap = capsys.readouterr()
    assert rc == 2, cap.err
    assert cap.out == ""
    lines = cap.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dualarm: error: "), cap.err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


TRUTH_XYZ = (1.25, -0.28, 0.015)
TRUTH_RPY = (0.8, -1.7, 178.5)


def simulate(tmp_path, capsys, *extra, name="pts.csv") -> tuple[Path, dict]:
    f = tmp_path / name
    rc = cli("--simulate", f, "--truth-xyz-m", *TRUTH_XYZ, "--truth-rpy-deg", *TRUTH_RPY, "--json", *extra)
    assert rc == 0
    return f, json.loads(capsys.readouterr().out)


def test_simulate_then_calibrate_json_recovers_truth_and_planted_outliers(tmp_path, capsys):
    f, sim = simulate(tmp_path, capsys, "--outliers", 2, "--seed", 5)
    assert sim["points"] == 20 and len(sim["outliers"]) == 2 and sim["csv"] == str(f)
    H_true = transform(TRUTH_XYZ, np.radians(TRUTH_RPY))
    np.testing.assert_allclose(sim["truth"]["H_mb_sb"], H_true)
    assert f.read_text().splitlines()[0] == ",".join(COLUMNS)

    assert cli(f, "--json") == 0
    cap = capsys.readouterr()
    assert cap.err == ""
    d = json.loads(cap.out)  # the JSON is the only thing on stdout
    assert d["outliers"] == sim["outliers"] and d["inliers"] == 18
    # noise 0.2 mm, 18 points: 1-sigma ~0.33 mm and ~0.034 deg (see tests/coordination/test_calibration.py
    # for the derivation); 5 sigma bounds
    assert np.linalg.norm(np.array(d["translation_m"]) - TRUTH_XYZ) < 5 * 0.33e-3
    angle = Rotation.from_matrix(np.array(d["rotation"]) @ H_true[:3, :3].T).magnitude()
    assert math.degrees(angle) < 5 * 0.034
    assert 0.1 < d["translation_uncertainty_mm"] < 1.0 and 0.01 < d["rotation_uncertainty_deg"] < 0.1
    assert all(d["residuals_m"][i] > 0.015 for i in sim["outliers"])
    assert listing(tmp_path) == ["pts.csv"]


def test_out_writes_toml_fragment_equal_to_result(tmp_path, capsys):
    f, _ = simulate(tmp_path, capsys, "--outliers", 1)
    out = tmp_path / "cal.toml"
    assert cli(f, "--json", "--out", out, "--seed", 3) == 0
    d = json.loads(capsys.readouterr().out)
    pose = tomllib.loads(out.read_text(encoding="utf-8"))["frames"]["master_base_to_slave_base"]
    np.testing.assert_allclose(pose["xyz_m"], d["translation_m"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(transform(pose["xyz_m"], np.radians(pose["rpy_deg"])), d["H_mb_sb"], atol=1e-12)
    np.testing.assert_allclose(np.array(d["H_mb_sb"])[:3, :3], d["rotation"])
    assert listing(tmp_path) == ["cal.toml", "pts.csv"]  # no temporary file left behind


def test_human_report_flags_outliers(tmp_path, capsys):
    f, sim = simulate(tmp_path, capsys, "--outliers", 1, "--seed", 2)
    out = tmp_path / "cal.toml"
    assert cli(f, "--out", out) == 0
    text = capsys.readouterr().out
    for needle in ("H_mb_sb", "xyz_m", "rpy_deg", "OUTLIER", "RMS residual", "translation uncertainty",
                   "rotation uncertainty", f"TOML fragment written to {out}"):
        assert needle in text, needle
    assert text.count("OUTLIER") == 1
    row = sim["outliers"][0] + 1  # 1-based in the human report
    assert any(line.split("│")[1].strip() == str(row) and "OUTLIER" in line for line in text.splitlines() if "│" in line)


def test_simulate_human_output_prints_truth(tmp_path, capsys):
    f = tmp_path / "sim.csv"
    assert cli("--simulate", f, "--points", 8, "--outliers", 1, "--noise-mm", 0.1) == 0
    text = capsys.readouterr().out
    assert "truth H_mb_sb" in text and "1.200000" in text and "177.000000" in text and "rows" in text
    assert len(f.read_text().splitlines()) == 9


@pytest.mark.parametrize(
    ("content", "needles"),
    [
        (None, ["nope.csv", "no such file"]),
        ("", ["points.csv", "empty file"]),
        ("x_mb,y_mb,z_mb,x_sb,y_sb\n", ["points.csv", "missing column 'z_sb'"]),
        (",".join(COLUMNS) + "\n1,2,3,4,5,6\n1,2,x,4,5,6\n", ["points.csv", "row 2", "column 'z_mb'", "not a number: 'x'"]),
        (",".join(COLUMNS) + "\n0,0,0,0,0,0\n1,1,1,1,1,1\n2,2,2,2,2,2\n", ["points.csv", "collinear"]),
    ],
    ids=["missing-file", "empty", "missing-column", "non-number", "collinear"],
)
def test_bad_point_file_exits_2_one_line_nothing_written(tmp_path, capsys, content, needles):
    f = tmp_path / ("nope.csv" if content is None else "points.csv")
    if content is not None:
        f.write_text(content, encoding="utf-8")
    before = listing(tmp_path)
    rc = cli(f, "--out", tmp_path / "cal.toml", "--json")
    assert_one_line_error(capsys, rc, *needles)
    assert listing(tmp_path) == before


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["--threshold-mm", "-1"], ["--threshold-mm", "positive"]),
        (["--threshold-mm", "nan"], ["--threshold-mm"]),
        (["--bootstrap", "-3"], ["--bootstrap"]),
        (["--seed", "-1"], ["--seed"]),
        (["--points", "30"], ["--points", "only applies to --simulate"]),
        (["--out", "{points}"], ["--out", "the point file itself"]),
        (["--out", "{tmp}/no/such/dir/cal.toml"], ["cal.toml", "cannot write"]),
    ],
)
def test_bad_calibrate_options(tmp_path, capsys, argv, needles):
    f, _ = simulate(tmp_path, capsys)
    text = f.read_text()
    argv = [a.format(points=f, tmp=tmp_path) for a in argv]
    rc = cli(f, *argv)
    assert_one_line_error(capsys, rc, *needles)
    assert listing(tmp_path) == ["pts.csv"] and f.read_text() == text


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["--points", "2"], ["--points", "at least 3"]),
        (["--outliers", "18"], ["--outliers"]),
        (["--noise-mm", "-0.1"], ["--noise-mm"]),
        (["--noise-mm", "inf"], ["--noise-mm"]),
        (["--truth-xyz-m", "1", "nan", "0"], ["--truth-xyz-m"]),
        (["--out", "x.toml"], ["--out", "only applies to calibrating a point file"]),
        (["--threshold-mm", "1"], ["--threshold-mm"]),
    ],
)
def test_bad_simulate_options(tmp_path, capsys, argv, needles):
    rc = cli("--simulate", tmp_path / "sim.csv", *argv)
    assert_one_line_error(capsys, rc, *needles)
    assert listing(tmp_path) == []


def test_simulate_into_missing_directory_is_an_error(tmp_path, capsys):
    rc = cli("--simulate", tmp_path / "missing" / "sim.csv")
    assert_one_line_error(capsys, rc, "sim.csv", "cannot write")
    assert listing(tmp_path) == []


def test_exactly_one_mode_is_required(tmp_path, capsys):
    with pytest.raises(SystemExit) as ei:
        cli()
    assert ei.value.code == 2
    with pytest.raises(SystemExit) as ei:
        cli(tmp_path / "a.csv", "--simulate", tmp_path / "b.csv")
    assert ei.value.code == 2
    assert "not allowed" in capsys.readouterr().err
    assert listing(tmp_path) == []


# ----------------------------------------------------------------- repeats, warnings, --strict
def repeated_csv(tmp_path, k=3, m=11, seed=3) -> Path:
    """k points, each recorded m times (touch error 0.2 mm drawn once per point, 0.02 mm jitter per row)."""
    from dualarm.coordination.calibration import simulate_points, write_points_csv

    H = transform(TRUTH_XYZ, np.radians(TRUTH_RPY))
    rng = np.random.default_rng(seed)
    p_mb, p_sb, _ = simulate_points(H, k, 0.0, seed=seed)
    pm = np.repeat(p_mb + rng.normal(0, 2e-4, p_mb.shape), m, 0) + rng.normal(0, 2e-5, (k * m, 3))
    ps = np.repeat(p_sb + rng.normal(0, 2e-4, p_sb.shape), m, 0) + rng.normal(0, 2e-5, (k * m, 3))
    f = tmp_path / "rep.csv"
    write_points_csv(f, pm, ps)
    return f


def test_repeated_points_human_report_counts_distinct_points_and_warns_on_stderr(tmp_path, capsys):
    f = repeated_csv(tmp_path)
    assert cli(f) == 0
    cap = capsys.readouterr()
    assert "33 rows, 3 distinct points used" in " ".join(cap.out.split())  # the console may wrap a long path
    assert "warning" not in cap.out
    lines = cap.err.splitlines()
    assert lines and all(line.startswith("dualarm: warning: ") for line in lines)
    assert any("only 3 distinct points used (33 rows" in line for line in lines)


def test_repeated_points_json_warnings_and_strict_exit_4(tmp_path, capsys):
    f = repeated_csv(tmp_path)
    out = tmp_path / "cal.toml"
    assert cli(f, "--json", "--strict", "--out", out) == 4
    cap = capsys.readouterr()
    d = json.loads(cap.out)  # the results are still printed ...
    assert d["rows"] == d["points"] == 33 and d["distinct_points"] == 3 and d["inliers"] == 33
    assert d["point_ids"] == [i // 11 for i in range(33)]
    assert any("only 3 distinct points" in w for w in d["warnings"])
    # ... and written, with the warnings in the fragment's comments
    text = out.read_text(encoding="utf-8")
    assert "(3 distinct points)" in text and "# warning: only 3 distinct points" in text
    assert tomllib.loads(text)["frames"]["master_base_to_slave_base"]["xyz_m"] == d["translation_m"]
    err = cap.err.splitlines()
    assert [line for line in err if line.startswith("dualarm: warning: ")] == [f"dualarm: warning: {w}" for w in d["warnings"]]
    assert err[-1] == f"dualarm: error: {len(d['warnings'])} warning(s) and --strict"
    # the uncertainty is of the size of a 3-point fit's error (~1-2 mm), not of 33 rows' (~0.1 mm)
    assert d["translation_uncertainty_mm"] > 0.5
    cov = np.array(d["covariance"])
    assert cov.shape == (6, 6) and np.all(np.linalg.eigvalsh(cov) > 0)


def test_strict_without_warnings_exits_0(tmp_path, capsys):
    f, _ = simulate(tmp_path, capsys, "--seed", 4)
    assert cli(f, "--strict") == 0
    cap = capsys.readouterr()
    assert cap.err == "" and "20 rows, 20 distinct points used" in " ".join(cap.out.split())


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["--repeat-mm", "-1"], ["--repeat-mm", "non-negative"]),
        (["--repeat-mm", "nan"], ["--repeat-mm"]),
    ],
)
def test_bad_repeat_radius(tmp_path, capsys, argv, needles):
    f, _ = simulate(tmp_path, capsys)
    assert_one_line_error(capsys, cli(f, *argv), *needles)


def test_calibrate_only_flags_refused_with_simulate(tmp_path, capsys):
    for flag in (["--strict"], ["--repeat-mm", "2"]):
        rc = cli("--simulate", tmp_path / "sim.csv", *flag)
        assert_one_line_error(capsys, rc, flag[0], "only applies to calibrating a point file")
    assert listing(tmp_path) == []


def test_repeat_mm_zero_counts_every_row(tmp_path, capsys):
    f = repeated_csv(tmp_path, k=6, m=2)
    assert cli(f, "--json", "--repeat-mm", 0) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["rows"] == 12 and d["distinct_points"] == 12 and d["repeat_radius_m"] == 0.0
    assert cli(f, "--json") == 0
    d = json.loads(capsys.readouterr().out)
    assert d["distinct_points"] == 6 and d["repeat_radius_m"] >= 1e-3


def test_calibrate_through_the_main_entry_point(tmp_path, capsys):
    """The subcommand as a user types it: simulate a file, then fit it, through dualarm.cli.main."""
    from dualarm.cli import main

    pts = tmp_path / "pts.csv"
    assert main(["calibrate", "--simulate", str(pts), "--points", "12", "--seed", "3", "--json"]) == 0
    truth = json.loads(capsys.readouterr().out)
    assert main(["calibrate", str(pts), "--json", "--seed", "3"]) == 0
    fit = json.loads(capsys.readouterr().out)
    t_true = np.asarray(truth["truth"]["H_mb_sb"])[:3, 3]
    assert np.allclose(fit["translation_m"], t_true, atol=1e-3)  # 12 points, 0.2 mm noise: ~0.1 mm
