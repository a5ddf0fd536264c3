"""A variant of `paper-limited` whose workspace box binds: DMC breaks it, QDMC keeps it, and the counter says so.

In the preset the box (+-150 mm) is never reached by the paper's path (x
amplitude 100 mm), so ``workspace_violations == 0`` could not fail.  Here the
box's upper x face is at 70 mm: the reference (x = 100 mm sin(2 pi k / 1000))
crosses it at k = 1000 asin(0.7) / (2 pi) = 123 and stays beyond it until
k = 377, past the run's end at 300.  Expected numbers come from the
scenario's own keys and the raw recorded commands, not from the metrics code.
"""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import simulate
from dualarm.task.scenario import load_scenario

BOX_X_MAX_MM = 70.0
SAMPLES = 300


@pytest.fixture(scope="module")
def binding(tmp_path_factory):
    p = tmp_path_factory.mktemp("ws") / "binding.toml"
    p.write_text(
        'extends = "paper-limited"\nname = "paper-limited-binding"\n'
        f"[timing]\nsamples = {SAMPLES}\n[path]\nx_period_samples = 1000\n"
        f"[limits]\nworkspace_max_mm = [{BOX_X_MAX_MM}, 150.0, 150.0]\n"
        '[run]\ncontrollers = ["dmc", "qdmc"]\ntransient_s = 0.1\n',
        encoding="utf-8",
    )
    return simulate(load_scenario(p))


def _outside(cmd_m: np.ndarray, sc) -> np.ndarray:
    """Samples whose command (rows 0..K-1; row K repeats K-1) leaves the scenario's box (mm), by 1 nm or more."""
    c = cmd_m[:-1] * 1e3
    lo, hi = np.asarray(sc.limits.workspace_min_mm), np.asarray(sc.limits.workspace_max_mm)
    return np.any((c < lo - 1e-6) | (c > hi + 1e-6), axis=1)


def test_the_reference_really_leaves_the_box(binding):
    ref_x_mm = binding["dmc"].planned_reference[:, 0] * 1e3
    assert ref_x_mm.max() > BOX_X_MAX_MM + 25.0  # 95 mm at k = 300 (the sine's 100 mm at k = 250)
    assert np.sum(ref_x_mm > BOX_X_MAX_MM) > 150  # k = 124 .. 300


def test_dmc_breaks_the_box_and_is_counted(binding):
    sc, run = binding.scenario, binding["dmc"]
    bad = _outside(run.command, sc)
    assert run.command[:-1, 0].max() * 1e3 > BOX_X_MAX_MM + 20.0  # DMC ignores the box and follows the reference
    n = binding.metrics["controllers"]["dmc"]["limits"]["workspace_violations"]
    assert n == int(bad.sum()) and n > 100  # the reference is beyond the face for 177 of the 300 samples


def test_qdmc_keeps_the_box_and_rides_on_it(binding):
    sc, run = binding.scenario, binding["qdmc"]
    x_mm = run.command[:-1, 0] * 1e3
    assert not _outside(run.command, sc).any()
    assert x_mm.max() <= BOX_X_MAX_MM + 1e-6
    assert np.sum(x_mm > BOX_X_MAX_MM - 1e-3) > 100  # active (within 1 um of the face) for most of those 177 samples
    m = binding.metrics["controllers"]["qdmc"]
    assert m["limits"]["workspace_violations"] == 0
    assert m["limits"]["qp_fallbacks"] == 0
    # held at the face, the slave's x lags the reference by what lies beyond it: 95 - 70 = 25 mm at the end (mm)
    ref_x = run.planned_reference[:, 0] * 1e3
    assert (ref_x - run.actual[:, 0] * 1e3).max() > 20.0
