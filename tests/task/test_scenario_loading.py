"""Scenario loading: extends, include (the calibration fragment), outputs, kind changes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dualarm.cli import main
from dualarm.errors import ConfigError
from dualarm.task.scenario import load_scenario


def test_include_merges_the_calibration_fragment(tmp_path, capsys):
    pts, cal = tmp_path / "pts.csv", tmp_path / "cal.toml"
    assert main(["calibrate", "--simulate", str(pts), "--seed", "3"]) == 0
    assert main(["calibrate", str(pts), "--out", str(cal), "--json"]) == 0
    (tmp_path / "cell.toml").write_text('extends = "paper"\ninclude = ["cal.toml"]\nname = "cell"\n[dmc]\nR = 2.0\n')
    sc = load_scenario(tmp_path / "cell.toml")
    import tomllib

    frag = tomllib.loads(cal.read_text())["frames"]["master_base_to_slave_base"]
    assert sc.frames.master_base_to_slave_base.xyz_m == pytest.approx(frag["xyz_m"])
    assert sc.dmc.R == 2.0 and sc.dmc.P == 50  # own keys and the base's both kept


def test_own_keys_override_includes(tmp_path):
    (tmp_path / "frag.toml").write_text("[dmc]\nR = 7.0\nP = 40\nM = 40\n")
    (tmp_path / "s.toml").write_text('extends = "paper"\ninclude = "frag.toml"\n[dmc]\nR = 2.0\n')
    sc = load_scenario(tmp_path / "s.toml")
    assert sc.dmc.R == 2.0 and sc.dmc.P == 40


@pytest.mark.parametrize(
    "body, needle",
    [
        ('include = ["missing.toml"]\n', "no such file"),
        ("include = 3\n", "include"),
        ('include = ["bad.toml"]\n', "not valid TOML"),
    ],
)
def test_bad_include(tmp_path, body, needle):
    (tmp_path / "bad.toml").write_text("[dmc\n")
    (tmp_path / "s.toml").write_text('extends = "paper"\n' + body)
    with pytest.raises(ConfigError, match=needle):
        load_scenario(tmp_path / "s.toml")


def test_circular_extends(tmp_path):
    (tmp_path / "a.toml").write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\n')
    with pytest.raises(ConfigError, match="circular"):
        load_scenario(tmp_path / "a.toml")


def test_a_seam_replaces_the_paper_path_whole(tmp_path):
    (tmp_path / "s.toml").write_text('extends = "paper"\n[path]\nkind = "line"\nstart_mm = [0.0, 0.0, 0.0]\nend_mm = [10.0, 0.0, 0.0]\n')
    sc = load_scenario(tmp_path / "s.toml")
    assert sc.path.kind == "line" and not hasattr(sc.path, "unit_m")


def test_outputs_switch_files_off(tmp_path):
    (tmp_path / "s.toml").write_text(
        'extends = "paper"\nname = "short"\n[timing]\nsamples = 200\n[run]\ncontrollers = ["dmc"]\ntransient_s = 0.1\n'
        "[outputs]\nfigures = false\ntimeseries = false\n"
    )
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(out), "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [".dualarm-result", "metrics.json", "scenario.json"]
    m = json.loads((out / "metrics.json").read_text())
    assert np.isfinite(m["controllers"]["dmc"]["axes"]["x"]["rms_error"])
