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


def test_the_defaults_are_the_paper_presets_working_configuration():
    """An empty file is the paper's experiment: the schema's defaults carry the paper preset's tuning and frames.

    One key differs on purpose: the paper holds the measured deviation (its method), the default is the Kalman bank.
    """
    import tomllib
    from importlib import resources

    from dualarm.task.scenario import Scenario

    sc = Scenario()
    paper = tomllib.loads((resources.files("dualarm.task") / "presets" / "paper.toml").read_text())
    for key, value in paper["dmc"].items():
        assert getattr(sc.dmc, key) == value, key
    assert paper["sensor"].pop("estimator") == "hold" and sc.sensor.estimator == "kalman"
    for section in ("timing", "servo", "sensor", "pid", "run"):
        for key, value in paper[section].items():
            got = getattr(getattr(sc, section), key)
            got = got.model_dump() if hasattr(got, "model_dump") else got
            assert got == value, f"{section}.{key}"
    for key, value in paper["path"].items():
        assert getattr(sc.path, key) == value, key
    assert sc.frames.master_end_to_slave_tool.model_dump() == paper["frames"]["master_end_to_slave_tool"]
    assert sc.frames.mode == "auto" and sc.frames.master_base_to_slave_base is None


@pytest.mark.parametrize(
    "frames, mode, needle",
    [
        ("", "auto", None),
        ('placement = "auto"\n', "auto", None),
        ("master_base_to_slave_base = { xyz_m = [1.0, 0.0, 0.0] }\n", "manual", None),
        ('placement = "manual"\nmaster_base_to_slave_base = { xyz_m = [1.0, 0.0, 0.0] }\n', "manual", None),
        ('placement = "auto"\nmaster_base_to_slave_base = { xyz_m = [1.0, 0.0, 0.0] }\n', None, 'frames: placement = "auto"'),
        ('placement = "manual"\n', None, "frames: placement = \"manual\" needs master_base_to_slave_base"),
        ('placement = "magic"\n', None, "frames.placement"),
    ],
)
def test_frames_placement_mode(tmp_path, frames, mode, needle):
    p = tmp_path / "s.toml"
    p.write_text("[frames]\n" + frames)
    if needle is None:
        assert load_scenario(p).frames.mode == mode
    else:
        with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
            load_scenario(p)


def test_a_files_placement_wins_over_the_inherited_one(tmp_path):
    # "auto" over the paper's hand placement drops it; a transform over seam-line's "auto" makes it manual
    a = tmp_path / "a.toml"
    a.write_text('extends = "paper"\n[frames]\nplacement = "auto"\n')
    sc = load_scenario(a)
    assert sc.frames.mode == "auto" and sc.frames.master_base_to_slave_base is None
    assert sc.frames.master_end_to_slave_tool == load_scenario("paper").frames.master_end_to_slave_tool
    b = tmp_path / "b.toml"
    b.write_text('extends = "seam-line"\n[frames]\nmaster_base_to_slave_base = { xyz_m = [1.3, 0.0, 0.0], rpy_deg = [0.0, 0.0, 180.0] }\n')
    sc = load_scenario(b)
    assert sc.frames.mode == "manual" and sc.frames.master_base_to_slave_base.xyz_m == [1.3, 0.0, 0.0]
    # the same through a calibration fragment
    (tmp_path / "cal.toml").write_text("[frames.master_base_to_slave_base]\nxyz_m = [1.2, 0.1, 0.0]\nrpy_deg = [0.0, 0.0, 180.0]\n")
    c = tmp_path / "c.toml"
    c.write_text('extends = "seam-line"\ninclude = ["cal.toml"]\n')
    assert load_scenario(c).frames.mode == "manual"


def test_home_posture_outside_the_limits_names_the_joint(tmp_path):
    from dualarm.sim.cell import build_cell

    p = tmp_path / "s.toml"
    p.write_text('[slave]\nmodel = "KR5"\nhome_q_deg = [0.0, -60.0, -50.0, 0.0, -80.0, 180.0]\n')
    with pytest.raises(ConfigError, match=r"slave.home_q_deg: home posture is outside the joint limits \(joint 3\)"):
        build_cell(load_scenario(p))
