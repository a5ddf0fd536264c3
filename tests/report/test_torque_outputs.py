"""The physics plant's outputs: joint torques in timeseries.csv and fig. 11, against the run's own arrays."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.report.figures import FIGURE_FILES, draw_figure
from dualarm.report.figures_torques import FILE, fig11_torques, torque_runs
from dualarm.report.timeseries import (
    read_timeseries,
    timeseries_columns,
    write_timeseries,
)


@pytest.fixture(scope="module")
def physics_result():
    sc = load_scenario("paper").with_overrides({
        "plant.kind": "mujoco", "timing.samples": 300, "dmc.model_length": 200, "dmc.identification_step_mm": 10.0,
        "run.controllers": ["dmc"],
    })
    return simulate(sc)


def test_timeseries_carries_the_joint_torques(physics_result, tmp_path):
    run = physics_result.runs["dmc"]
    back = read_timeseries(write_timeseries(physics_result, tmp_path / "ts.csv"))
    for who, tau in (("slave", run.torque_slave), ("master", run.torque_master)):
        got = np.column_stack([back[f"dmc_tau_{who}_{j}_N_m"] for j in range(1, 7)])
        assert np.allclose(got, tau, rtol=1e-8, atol=1e-12)
        lim = run.torque_limits[who]
        assert np.all(np.abs(tau) <= lim * (1 + 1e-12))
    # row 0 holds the arm at its start against gravity: the shoulder carries the weight
    assert abs(run.torque_slave[0, 1]) > 10.0


def test_fig11_draws_every_joint_of_both_arms(physics_result, tmp_path):
    fig = draw_figure("fig11_torques", physics_result)
    assert len(fig.axes) == 12
    assert "joint torques" in fig._suptitle.get_text()
    assert FIGURE_FILES["fig11_torques"] == FILE and list(torque_runs(physics_result)) == ["dmc"]
    assert fig11_torques(physics_result, tmp_path / FILE).stat().st_size > 10_000


def test_the_kinematic_plant_writes_no_torques():
    r = simulate(load_scenario("paper").with_overrides({"timing.samples": 100, "run.controllers": ["dmc"]}))
    assert not [c for c in timeseries_columns(r) if "_tau_" in c]
    with pytest.raises(ValueError, match="physics plant"):
        draw_figure("fig11_torques", r)
