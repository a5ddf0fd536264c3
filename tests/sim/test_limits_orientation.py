"""Issue: constrained DMC on the slave, and 6D relative-pose tracking."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.cli import main


@pytest.fixture(scope="module")
def limited():
    return simulate(load_scenario("paper-limited"))


@pytest.fixture(scope="module")
def orientation():
    return simulate(load_scenario("paper-orientation"))


def test_qdmc_keeps_the_limits_dmc_breaks_them(limited):
    c = limited.metrics["controllers"]
    dmc, qdmc = c["dmc"]["limits"], c["qdmc"]["limits"]
    assert dmc["speed_violations"] > 0 and dmc["command_speed_max_m_s"] > 2 * dmc["speed_limit_m_s"]
    assert dmc["joint_speed_violations"] > 0
    assert qdmc["speed_violations"] == 0
    assert qdmc["joint_speed_violations"] == 0
    assert qdmc["workspace_violations"] == 0
    assert qdmc["qp_solves"] == limited.scenario.samples and qdmc["qp_fallbacks"] == 0
    # per-axis speed never above the limit, checked on the raw commands too
    cmd = limited["qdmc"].command[:-1]
    assert np.abs(np.diff(cmd, axis=0)).max() <= 0.5 * limited.period_s * (1 + 1e-6) + 1e-9


def test_qdmc_still_tracks(limited):
    axes = limited.metrics["controllers"]["qdmc"]["axes"]
    assert axes["x"]["max_abs_error_after_transient"] <= 0.005
    for ax in "yz":
        assert axes[ax]["overshoot"] <= 0.05
        assert axes[ax]["max_abs_error_after_transient"] <= 0.005


def test_pose_tracking_controls_orientation(orientation):
    c = orientation.metrics["controllers"]
    pose, pos = c["qdmc:pose"], c["qdmc:position"]
    assert pose["outputs"] == "pose" and pos["outputs"] == "position"
    assert pose["orientation_error_deg"]["max"] < 0.5
    assert pos["orientation_error_deg"]["max"] > 0.5  # open loop: the servo lag shows
    # position is tracked as well by both
    for m in (pose, pos):
        assert m["axes"]["x"]["max_abs_error_after_transient"] <= 0.005
    # the 6x6 model was identified: rotations respond like positions, nearly decoupled
    a = orientation.step_response
    assert a.shape[1:] == (6, 6)
    np.testing.assert_allclose(a[-1], np.eye(6), atol=1e-3)


def test_orientation_metric_present_everywhere(limited):
    for m in limited.metrics["controllers"].values():
        assert set(m["orientation_error_deg"]) == {"rms", "max"}


def _bad(tmp_path, capsys, body, field):
    p = tmp_path / "bad.toml"
    p.write_text('extends = "paper"\n' + body + "\n")
    rc = main(["run", str(p), "--out", str(tmp_path / "out"), "--controller", "qdmc"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("dualarm: error:")
    assert field in err[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "body, field",
    [
        ("[limits]\nworkspace_min_mm = [0.0, 0.0, 0.0]\nworkspace_max_mm = [-1.0, 10.0, 10.0]", "workspace_min_mm"),
        ("[limits]\noutput_min_mm = [5.0, 0.0, 0.0]\noutput_max_mm = [1.0, 10.0, 10.0]", "output_min_mm"),
        ("[limits]\nslave_speed_m_s = -0.5", "slave_speed_m_s"),
        ("[limits]\nslave_speed_m_s = 0.0", "slave_speed_m_s"),
        ("[limits]\nslack_weight = 0.0", "slack_weight"),
        ("[limits]\nworkspace_max_mm = [150.0, 150.0, 50.0]", "workspace_max_mm"),  # z starts at 80 mm
        ("[run]\ncontrollers = [\"qdmc:sideways\"]", "controllers"),
    ],
)
def test_bad_limits(tmp_path, capsys, body, field):
    _bad(tmp_path, capsys, body, field)


def test_paper_limited_matches_its_golden_file(limited, check_golden):
    """tests/data/golden/paper-limited.json (see tests/sim/test_golden_presets.py for the bands)."""
    check_golden("paper-limited", limited)


def test_paper_orientation_matches_its_golden_file(orientation, check_golden):
    check_golden("paper-orientation", orientation)
