"""One run on a worker: the cached cell gives simulate()'s numbers, built once per cell-defining set; the calibration error."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.coordination.frames import transform
from dualarm.report.metrics import without_timing
from dualarm.sim.cell_cache import uncached
from dualarm.study.worker import CellCache, calibration_offset, cell_for, cell_key, run_task, simulate_cached

SHORT = {"timing.samples": 300, "run.transient_s": 0.1}


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper").with_overrides(SHORT)


def test_cached_runs_equal_simulate_bit_for_bit_and_build_once(paper):
    cache = CellCache()
    variations = [
        {},
        {"sensor.latency_ms": 10.0, "sensor.noise_std_mm": 0.03, "seed": 5},
        {"dmc.R": 5.0, "sensor.dropout_probability": 0.1, "sensor.rate_hz": 500.0, "seed": 9},
        {"pid.max_speed_m_s": 0.5, "sensor.mount.xyz_m": [0.0, 0.02, 0.0], "sensor.compensate_latency": False, "sensor.latency_ms": 5.0},
    ]
    for over in variations:
        sc = paper.with_overrides(over)
        with uncached():  # the reference builds its own cell
            ref = simulate(sc)
        got = simulate_cached(sc, list(sc.run.controllers), cache=cache)
        assert without_timing(got.metrics) == without_timing(ref.metrics), over
    assert (cache.builds, cache.hits) == (1, len(variations) - 1)
    # what the cell depends on makes another one
    simulate_cached(paper.with_overrides({"disturbance.vibration_amplitude_mm": 0.1}), ["dmc"], cache=cache)
    simulate_cached(paper.with_overrides({"path.y": -0.7}), ["dmc"], cache=cache)
    assert cache.builds == 3


def test_cell_key_ignores_the_seed_unless_the_drift_uses_it(paper):
    assert cell_key(paper.with_overrides({"seed": 1})) == cell_key(paper.with_overrides({"seed": 2}))
    drift = paper.with_overrides({"disturbance.drift_std_mm": 0.1})
    assert cell_key(drift.with_overrides({"seed": 1})) != cell_key(drift.with_overrides({"seed": 2}))


def test_calibration_offset_closed_forms(paper):
    cell, _ = cell_for(paper, CellCache())
    R_sb = cell.chain.T_w_sb[:3, :3]
    # a pure translation d of the real base (slave base frame): the master appears moved by -R_w_sb d, everywhere
    off = calibration_offset(cell, [0.2, -0.1, 0.3], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(off, np.broadcast_to(-R_sb @ np.array([0.2e-3, -0.1e-3, 0.3e-3]), off.shape), atol=1e-15)
    # a pure rotation about the base's own z: a point at distance r from that axis moves by about r * angle
    off = calibration_offset(cell, [0.0, 0.0, 0.0], [0.0, 0.0, 0.05])
    p = cell.master_plan[: cell.samples + 1, :3, 3] + cell.disturbance_w
    rel = (p - cell.chain.T_w_sb[:3, 3]) @ R_sb  # in the slave base's frame
    r = np.hypot(rel[:, 0], rel[:, 1])
    np.testing.assert_allclose(np.linalg.norm(off, axis=1), 2 * r * np.sin(np.radians(0.05) / 2), rtol=1e-9)
    T = cell.chain.T_w_sb @ np.linalg.inv(transform([0, 0, 0], [0, 0, np.radians(0.05)])) @ np.linalg.inv(cell.chain.T_w_sb)
    np.testing.assert_allclose(off, p @ T[:3, :3].T + T[:3, 3] - p, atol=1e-15)


def test_tracking_removes_a_calibration_error_that_the_plan_carries(paper):
    err = {"calibration_error.xyz_mm": [0.3, 0.0, 0.0], "calibration_error.rpy_deg": [0.0, 0.0, 0.0]}
    sc = paper.with_overrides({"timing.samples": 600})
    base = simulate_cached(sc, ["dmc"], cache=CellCache())
    off = simulate_cached(sc, ["dmc"], cache=CellCache(), calibration_error=err)
    rows0, rows1 = (run_rows(r) for r in (base, off))
    # without the laser the slave would be off by the whole 0.3 mm (after the transient the master tracks its plan closely)
    assert rows1["no_tracking.max_mm"] > 0.29 and rows1["no_tracking.max_mm"] > rows0["no_tracking.max_mm"] + 0.25
    # with it the error hardly changes
    assert abs(rows1["relative_position_error_mm.max"] - rows0["relative_position_error_mm.max"]) < 0.05


def run_rows(result):
    from dualarm.study.worker import result_rows

    return result_rows(result, ["dmc"])[0]


def test_a_failing_run_is_rows_not_an_exception(paper):
    base = paper.model_dump(mode="json")
    task = {"run": 3, "fingerprint": "x", "base": base, "overrides": {"dmc.R": 0.3, "dmc.alpha": 0.0}, "study": {},
            "controllers": ["dmc", "pid"]}
    out = run_task(task)
    dmc, pid = out["rows"]
    assert out["run"] == 3 and dmc["status"] == "failed" and pid["status"] == "ok"
    assert "no IK solution" in dmc["error"] and "likely cause" in dmc["error"] and "\n" not in dmc["error"]
    assert dmc["samples_run"] < 300 and pid["samples_run"] == 300
    bad = run_task(dict(task, overrides={"path.y": -20.0}))
    assert [r["status"] for r in bad["rows"]] == ["failed", "failed"] and "cannot reach" in bad["rows"][0]["error"]
