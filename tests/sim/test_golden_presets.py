"""Every preset against its golden file (tests/data/golden/<preset>.json, written by tests/data/regenerate_golden.py).

The seam presets run here; the four paper presets are checked where their
runs already are (tests/sim/test_paper.py and test_limits_orientation.py),
so that no preset runs twice.  The bands are the files' own; this module also
holds them to what the measured variation needs.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dualarm import load_scenario, simulate
from dualarm.task.scenario import preset_names

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "data" / "golden"


def load_golden(preset: str) -> dict:
    return json.loads((GOLDEN_DIR / f"{preset}.json").read_text(encoding="utf-8"))


#: the bands may not be wider than the refactor's contract (issue 10: golden metrics to 1e-9) and the
#: absolute floor the regenerate script justifies (engine differences up to ~3e-14 near zero)
MAX_REL, MAX_ABS = 1e-9, 1e-12
#: where each preset's golden check lives (module of tests/sim)
CHECKED_IN = {
    "paper": "test_paper.py",
    "paper-sensor": "test_paper.py",
    "paper-limited": "test_limits_orientation.py",
    "paper-orientation": "test_limits_orientation.py",
    "paper-constrained": "test_paper_constrained.py",
    "seam-line": "test_golden_presets.py",
    "seam-circle": "test_golden_presets.py",
    "seam-line-faults": "test_faults_preset.py",
    "paper-dynamics": "test_physics_presets.py",
    "seam-line-dynamics": "test_physics_presets.py",
}


def test_every_preset_has_a_golden_file_and_a_check():
    assert sorted(p.stem for p in GOLDEN_DIR.glob("*.json")) == preset_names()
    assert sorted(CHECKED_IN) == preset_names()
    here = Path(__file__).resolve().parent
    for preset, module in CHECKED_IN.items():
        assert f'check_golden("{preset}"' in (here / module).read_text(encoding="utf-8"), (preset, module)


@pytest.mark.parametrize("preset", preset_names())
def test_golden_bands_are_no_wider_than_the_measured_variation_needs(preset):
    g = load_golden(preset)
    band = g["band"]
    assert band["rel"] <= MAX_REL and band["abs"] <= MAX_ABS
    for what, m in g["measured"].items():
        assert m["discrete_differences"] == [], (what, m["discrete_differences"])
        if m["min_margin"] is not None:  # None: the runs were bit-identical
            assert m["min_margin"] >= band["margin_required"] >= 10.0, (what, m)
    if any(not c.startswith("qdmc") for c in load_scenario(preset).run.controllers):
        assert "engines" in g["measured"]  # a compiled controller: compiled and Python loops were compared


def test_paper_golden_file_is_the_long_standing_one():
    """tests/data/golden_paper_metrics.json (the 1e-9 contract of issue 10) and golden/paper.json hold the same metrics."""
    old = json.loads((GOLDEN_DIR.parent / "golden_paper_metrics.json").read_text(encoding="utf-8"))
    assert load_golden("paper")["metrics"] == old


def test_seam_line_matches_its_golden_file(check_golden):
    check_golden("seam-line", simulate(load_scenario("seam-line")))


def test_seam_circle_matches_its_golden_file(check_golden):
    check_golden("seam-circle", simulate(load_scenario("seam-circle")))


def test_golden_walk_holds_lists_element_by_element_to_the_band():
    """Lists in the metrics (the supervisor's faults: tables of floats) are held to the band element by element,
    not to exact equality; out of the band, a different length or a different discrete value is a difference."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("sim_conftest", Path(__file__).with_name("conftest.py"))  # this folder's, by path
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    _walk = mod._walk
    band = {"rel": 1e-9, "abs": 1e-12}
    golden = [{"kind": "blackout", "worst_error_mm": 0.17618883939558824}, 0.5]
    diffs: list = []
    _walk([{"kind": "blackout", "worst_error_mm": 0.17618883939558616}, 0.5 * (1 + 5e-10)], golden, band, "m", diffs)
    assert diffs == []
    for bad in ([{"kind": "blackout", "worst_error_mm": 0.1762}, 0.5], [{"kind": "freeze", "worst_error_mm": 0.17618883939558824}, 0.5],
                [{"kind": "blackout", "worst_error_mm": 0.17618883939558824}]):
        diffs = []
        _walk(bad, golden, band, "m", diffs)
        assert len(diffs) == 1, bad
