"""Every supported robot works out of the box: defaults that run, the slave's base placed automatically.

A file that names only the two models (over ``seam-line``, over nothing, or
with a bare line seam) must run; where the slave was put is recorded, both
tools meet at the path's start, the arms keep out of each other's base, and
a run meets the seam-tracking targets.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.cli import main
from dualarm.errors import ConfigError
from dualarm.robot import MODEL_NAMES
from dualarm.sim.cell import build_cell
from dualarm.sim.placement import BASE_CLEARANCE_M, MIN_BASE_DISTANCE_M, segment_points

PAIRS = [(m, m) for m in MODEL_NAMES] + [("Puma560", "UR5"), ("UR5", "Puma560")]
IDS = [f"{a}-{b}" for a, b in PAIRS]


def _file(tmp_path, body: str, name: str = "s.toml"):
    p = tmp_path / name
    p.write_text(body)
    return p


def _models(master: str, slave: str) -> str:
    return f'[master]\nmodel = "{master}"\n[slave]\nmodel = "{slave}"\n'


def _check_cell(cell):
    """The placement's promises, checked on the built cell from outside the search."""
    pl = cell.placement
    assert pl["mode"] == "auto"
    T_mb_sb = cell.chain.T_mb_sb
    np.testing.assert_allclose(T_mb_sb[:3, 3], pl["master_base_to_slave_base"]["xyz_m"], atol=1e-6)
    assert abs(pl["master_base_to_slave_base"]["rpy_deg"][0]) < 1e-9 and abs(pl["master_base_to_slave_base"]["rpy_deg"][1]) < 1e-9
    assert np.linalg.norm(T_mb_sb[:2, 3]) >= MIN_BASE_DISTANCE_M
    assert T_mb_sb[2, 3] >= 0.0, "the slave's base is never sunk below the master's floor"
    # both tools at the path's start: the slave's tool at its start posture is the desired start pose
    T0 = cell.slave.fk(cell.q_slave_home)
    T_des0 = cell.master_plan[0] @ cell.T_me_st_path[0] if cell.seam_s_m is not None else None
    if T_des0 is not None:
        np.testing.assert_allclose(T0, T_des0, atol=1e-7)
    # no link of one arm inside the other's base (a 0.15 m cylinder up to its shoulder), along the path
    T_w_mb, T_w_sb = cell.chain.T_w_mb, cell.chain.T_w_sb
    K = cell.samples
    for k in (0, K // 4, K // 2, 3 * K // 4, K):
        qm = cell.q_master_plan[k]
        pts_m = segment_points(cell.master.link_points(qm)[1:])
        sb = T_w_sb[:3, 3]
        shoulder_s = cell.slave.link_points(cell.q_slave_home)[1, 2]
        near = np.linalg.norm(pts_m[:, :2] - sb[:2], axis=1) < BASE_CLEARANCE_M
        assert not np.any(near & (pts_m[:, 2] < shoulder_s) & (pts_m[:, 2] > sb[2] - 0.1))
    qs = cell.q_slave_home
    pts_s = segment_points(cell.slave.link_points(qs)[1:])
    mb = T_w_mb[:3, 3]
    shoulder_m = cell.master.link_points(cell.q_master_plan[0])[1, 2]
    near = np.linalg.norm(pts_s[:, :2] - mb[:2], axis=1) < BASE_CLEARANCE_M
    assert not np.any(near & (pts_s[:, 2] < shoulder_m) & (pts_s[:, 2] > mb[2] - 0.1))
    assert pl["min_manipulability"] > 1e-3


@pytest.mark.parametrize("pair", PAIRS, ids=IDS)
def test_seam_line_runs_with_only_the_two_models_named(tmp_path, pair):
    sc = load_scenario(_file(tmp_path, 'extends = "seam-line"\n' + _models(*pair)))
    res = simulate(sc)
    _check_cell(res.cell)
    m = res.metrics["controllers"]["dmc"]
    rel, rot = m["relative_position_error_mm"], m["orientation_error_deg"]
    # the seam-tracking targets of the examples (5 ms laser, 0.02 mm noise, 0.2 mm vibration)
    assert rel["rms"] <= 0.05 and rel["max"] <= 0.2, rel
    assert rot["max"] <= 0.2, rot
    assert res.metrics["placement"] == res.cell.placement


@pytest.mark.parametrize("pair", PAIRS, ids=IDS)
def test_a_bare_line_seam_and_the_paper_path_build_for_every_pair(tmp_path, pair):
    line = '[path]\nkind = "line"\nstart_mm = [0.0, -50.0, 0.0]\nend_mm = [0.0, 50.0, 0.0]\n'
    for body in (line, ""):
        cell = build_cell(load_scenario(_file(tmp_path, _models(*pair) + body)))
        _check_cell(cell)


def test_a_bare_line_seam_runs_on_two_ur5(tmp_path):
    body = _models("UR5", "UR5") + '[path]\nkind = "line"\nstart_mm = [0.0, -30.0, 0.0]\nend_mm = [0.0, 30.0, 0.0]\n'
    res = simulate(load_scenario(_file(tmp_path, body)), ["dmc"])
    rel = res.metrics["controllers"]["dmc"]["relative_position_error_mm"]
    assert rel["rms"] <= 0.05 and rel["max"] <= 0.2, rel


def test_paper_path_on_two_ur5_meets_the_paper_band(tmp_path):
    res = simulate(load_scenario(_file(tmp_path, _models("UR5", "UR5"))), ["dmc"])
    assert res.metrics["controllers"]["dmc"]["axes"]["x"]["max_abs_error_after_transient"] <= 0.005


def test_an_empty_file_runs_the_paper_experiment(tmp_path, capsys):
    """The schema's defaults are a working configuration (they were R = 1, alpha = 0: an IK failure at sample 89)."""
    f = _file(tmp_path, "")
    out = tmp_path / "out"
    rc = main(["run", str(f), "--out", str(out), "--no-figures"])
    assert rc == 0, capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    x = m["controllers"]["dmc"]["axes"]["x"]["max_abs_error_after_transient"]
    assert x <= 0.005  # the paper's band is 0.05 units: ten times the margin
    assert m["claims"]["dmc_x_within_band"] and m["claims"]["dmc_beats_pid_rms"]
    assert m["placement"]["mode"] == "auto"


def test_placement_is_deterministic():
    sc = load_scenario("seam-line")
    a, b = build_cell(sc), build_cell(sc)
    assert a.placement == b.placement
    np.testing.assert_array_equal(a.chain.T_mb_sb, b.chain.T_mb_sb)


def test_the_paper_preset_keeps_its_hand_placement():
    cell = build_cell(load_scenario("paper"))
    assert cell.placement == {"mode": "manual"}
    np.testing.assert_allclose(cell.chain.T_mb_sb[:3, 3], [1.2425, -0.3001, 0.0])


def test_hand_placed_frames_for_other_arms_say_how_far_off_and_how_to_fix_it(tmp_path, capsys):
    f = _file(tmp_path, 'extends = "paper"\n' + _models("UR5", "UR5"))
    rc = main(["validate", str(f)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert " mm and " in err[0] and "off" in err[0]
    assert 'frames.placement = "auto"' in err[0]
    # ... and that fix works: "auto" in the file drops the inherited transform
    f2 = _file(tmp_path, 'extends = "paper"\n' + _models("UR5", "UR5") + '[frames]\nplacement = "auto"\n', "s2.toml")
    sc = load_scenario(f2)
    assert sc.frames.master_base_to_slave_base is None and sc.frames.mode == "auto"
    _check_cell(build_cell(sc))


def test_a_seam_out_of_reach_says_how_far_and_why(tmp_path):
    f = _file(tmp_path, 'extends = "seam-line"\n[path]\nkind = "line"\nstart_mm = [0.0, 0.0, 0.0]\nend_mm = [0.0, 2000.0, 0.0]\n')
    with pytest.raises(ConfigError) as ei:
        build_cell(load_scenario(f))
    msg = str(ei.value)
    assert msg.startswith("path: master cannot reach sample") and "t=" in msg
    assert "mm and" in msg and "beyond the arm's reach:" in msg and "from the shoulder, reach 0.88 m" in msg
