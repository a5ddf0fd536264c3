"""Examples are tests: every file in scenarios/ loads, passes the reach check and runs stably."""

from __future__ import annotations

from pathlib import Path

import pytest

from dualarm import load_scenario, simulate
from dualarm.task.scenario import preset_names

SCENARIOS = sorted((Path(__file__).resolve().parents[1] / "scenarios").glob("*.toml"))


def test_there_are_examples():
    assert len(SCENARIOS) >= 2


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_scenario_runs(path):
    sc = load_scenario(path)
    res = simulate(sc)
    for name, m in res.metrics["controllers"].items():
        # inside the paper's band after the transient, on every axis, for every controller
        for ax, a in m["axes"].items():
            assert a["max_abs_error_after_transient"] <= 0.05, (name, ax)
    dmc = res.metrics["controllers"]["dmc"]["axes"]["x"]["max_abs_error_after_transient"]
    assert dmc <= 0.01


@pytest.mark.parametrize("name", preset_names())
def test_presets_load(name):
    assert load_scenario(name).name == name
