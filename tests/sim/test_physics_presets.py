"""The physics-plant presets (paper-dynamics, seam-line-dynamics): their golden files and their stated targets, one run each."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate


@pytest.fixture(scope="module")
def paper_dynamics():
    return simulate(load_scenario("paper-dynamics"))


@pytest.fixture(scope="module")
def seam_dynamics():
    return simulate(load_scenario("seam-line-dynamics"))


def test_paper_dynamics_matches_its_golden_file(check_golden, paper_dynamics):
    check_golden("paper-dynamics", paper_dynamics)


def test_seam_line_dynamics_matches_its_golden_file(check_golden, seam_dynamics):
    check_golden("seam-line-dynamics", seam_dynamics)


def test_paper_dynamics_targets(paper_dynamics):
    """DMC keeps x inside the paper's +-0.05 band by more than 5x and beats the PID on RMS on every axis.

    Both under the same 1 m/s command speed limit (dmc.max_speed_m_s, pid.max_speed_m_s): without it the DMC's
    first moves saturate the elbow and the wrist and it loses z to the PID (README "The physics plant").
    """
    m = paper_dynamics.metrics["controllers"]
    d, p = m["dmc"]["axes"], m["pid"]["axes"]
    assert d["x"]["max_abs_error_after_transient"] <= 0.05 / 5
    for ax in "xyz":
        assert d[ax]["rms_error"] < p[ax]["rms_error"], ax
    cmd = np.diff(paper_dynamics.runs["dmc"].command, axis=0)
    assert np.abs(cmd).max() <= 1.0 * 1e-3 * (1 + 1e-9)  # 1 m/s at 1 kHz, in task-frame metres
    run = paper_dynamics.runs["dmc"]
    for who in ("slave", "master"):
        tau = getattr(run, f"torque_{who}")
        lim = run.torque_limits[who]
        assert np.all(np.abs(tau) <= lim * (1 + 1e-12))
    assert np.isclose(np.abs(run.torque_slave[:, 1]).max(), run.torque_limits["slave"][1])  # the shoulder at its limit in the step


def test_seam_line_dynamics_target(seam_dynamics):
    """Torch-to-seam RMS <= 0.1 mm on the physics plant, the supervisor tracking throughout."""
    m = seam_dynamics.metrics["controllers"]["dmc"]
    assert m["relative_position_error_mm"]["rms"] <= 0.1
    assert m["supervisor"]["protective_stops"] == 0 and m["supervisor"]["time_in_state_s"]["hold"] == 0.0
