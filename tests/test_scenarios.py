"""Examples are tests: every file in scenarios/ loads, passes the reach check and meets its targets.

Paper-path files must stay inside the paper's band; seam files must meet the
seam-tracking targets (5 ms laser, 0.02 mm noise, 0.2 mm / 2 Hz vibration):
torch-to-seam error <= 0.05 mm RMS and <= 0.2 mm max after the start ramp,
orientation error <= 0.2 deg.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from dualarm import load_scenario, simulate
from dualarm.task.scenario import preset_names

SCENARIOS = sorted((Path(__file__).resolve().parents[1] / "scenarios").glob("*.toml"))


def test_the_issue_examples_are_there():
    names = {p.stem for p in SCENARIOS}
    assert {"fillet-line-200mm", "circle-r50", "csv-seam"} <= names


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_scenario_runs_and_meets_its_targets(path):
    sc = load_scenario(path)
    res = simulate(sc)
    for name, m in res.metrics["controllers"].items():
        if sc.path.kind == "paper":
            for ax, a in m["axes"].items():
                assert a["max_abs_error_after_transient"] <= 0.05, (name, ax)
        else:
            rel, rot = m["relative_position_error_mm"], m["orientation_error_deg"]
            assert rel["rms"] <= 0.05 and rel["max"] <= 0.2, (name, rel)
            assert rot["max"] <= 0.2, (name, rot)
    if sc.path.kind != "paper":
        run = next(iter(res.runs.values()))
        # the master really moved off its plan (vibration): the slave followed its actual motion
        assert res.metrics["controllers"][run.controller]["master_deviation_from_plan_mm"]["max"] > 0.15
        assert res.metrics["seam"]["start_ramp_s"] > 0


@pytest.mark.parametrize("name", preset_names())
def test_presets_load(name):
    assert load_scenario(name).name == name
