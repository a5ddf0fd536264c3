"""The paper's claims on the `paper` and `paper-sensor` presets, and the closed loop's contracts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.robot import servo_discretisation
from dualarm.task.scenario import scenario_from_dict


@pytest.fixture(scope="module")
def paper():
    return simulate(load_scenario("paper"))


@pytest.fixture(scope="module")
def paper_sensor():
    return simulate(load_scenario("paper-sensor"))


def _strip_timing(m: dict) -> dict:
    m = {k: v for k, v in m.items()}
    m["controllers"] = {c: {k: v for k, v in d.items() if k != "step_time_us"} for c, d in m["controllers"].items()}
    return m


@pytest.mark.parametrize("preset", ["paper", "paper_sensor"])
def test_paper_claims(preset, request):
    res = request.getfixturevalue(preset)
    dmc = res.metrics["controllers"]["dmc"]["axes"]
    pid = res.metrics["controllers"]["pid"]["axes"]
    # Fig. 7: the x error stays within +-0.05 paper units after the transient ...
    assert dmc["x"]["max_abs_error_after_transient"] <= 0.05
    # ... and our aim is ten times inside that band
    assert dmc["x"]["max_abs_error_after_transient"] <= 0.005
    # y and z reach steady state with small overshoot, their error going to zero
    for ax in "yz":
        assert dmc[ax]["overshoot"] <= 0.05
        assert dmc[ax]["settling_time_s"] is not None and dmc[ax]["settling_time_s"] < 0.5
        e_end = res["dmc"].error[-200:, "xyz".index(ax)] / res.unit_m
        assert np.abs(e_end).max() < 1e-3
    # Fig. 6: DMC beats PID on RMS error, axis by axis
    for ax in "xyz":
        assert dmc[ax]["rms_error"] < pid[ax]["rms_error"]
    assert res.metrics["claims"]["dmc_beats_pid_rms"] is True


def test_metrics_shape_and_units(paper):
    m = paper.metrics
    assert m["scenario"] == "paper"
    assert m["units"]["paper_unit_m"] == pytest.approx(0.1)
    for c in ("dmc", "pid"):
        d = m["controllers"][c]
        assert set(d["axes"]) == {"x", "y", "z"}
        for a in d["axes"].values():
            assert {"rms_error", "max_abs_error_after_transient", "overshoot", "settling_time_s"} <= set(a)
            # mm and paper units are the same number scaled by the unit
            assert a["rms_error_mm"] == pytest.approx(a["rms_error"] * 100.0)
        assert set(d["relative_position_error"]) == {"rms", "max"}
        assert d["step_time_us"]["median"] > 0 and d["step_time_us"]["p99"] >= d["step_time_us"]["median"]


def test_reference_is_the_papers(paper):
    run = paper["dmc"]
    k = np.arange(1, 2001)
    np.testing.assert_allclose(run.planned_reference[1:, 0] / paper.unit_m, np.sin(2 * np.pi * k / 2000), atol=1e-12)
    np.testing.assert_allclose(run.planned_reference[1:, 1:] / paper.unit_m, np.tile([-0.8, 0.8], (2000, 1)), atol=1e-12)
    np.testing.assert_allclose(run.actual[0], 0.0, atol=1e-9)  # the slave starts at the task-frame origin


def test_identified_step_response_is_the_servo_response(paper):
    """All joints share the servo dynamics, so each Cartesian axis responds like one joint, nearly decoupled."""
    a = paper.step_response
    sc = paper.scenario.servo
    phi, gam = servo_discretisation(2 * math.pi * sc.natural_frequency_hz, sc.damping, paper.period_s)
    x = np.zeros(2)
    s = []
    for _ in range(a.shape[0]):
        x = phi @ x + gam
        s.append(x[0])
    s = np.array(s)
    for i in range(3):
        np.testing.assert_allclose(a[:, i, i], s, atol=5e-3)
    off = a.copy()
    off[:, [0, 1, 2], [0, 1, 2]] = 0
    assert np.abs(off).max() < 5e-3
    np.testing.assert_allclose(a[-1], np.eye(3), atol=1e-3)  # settled: N is long enough


def test_prediction_tracks_the_actual(paper):
    """Fig. 5: the one-step prediction and the actual trajectory agree closely once the servos leave their limits."""
    run = paper["dmc"]
    k0 = int(paper.transient_s / paper.period_s)
    d = np.abs(run.predicted[k0:] - run.actual[k0:]).max()
    assert d < 1e-5  # m; during the initial steps the joint limits make it up to ~0.5 mm


def test_same_seed_same_metrics(paper_sensor):
    again = simulate(load_scenario("paper-sensor"), controllers=["dmc"])
    a = _strip_timing(again.metrics)["controllers"]["dmc"]
    b = _strip_timing(paper_sensor.metrics)["controllers"]["dmc"]
    assert a == b
    np.testing.assert_array_equal(again["dmc"].actual, paper_sensor["dmc"].actual)


def test_sensor_presets_use_the_sensor(paper, paper_sensor):
    assert paper["dmc"].sensor_stats["dropped"] == 0
    st = paper_sensor["dmc"].sensor_stats
    assert 0 < st["dropped"] < 0.03 * st["acquired"]


def _paper_dict(**overrides):
    import tomllib
    from importlib import resources

    d = tomllib.loads((resources.files("dualarm.task") / "presets" / "paper.toml").read_text())
    for section, vals in overrides.items():
        d[section] = dict(d.get(section, {}), **vals)
    return d


def test_latency_costs_accuracy_not_stability():
    """Compensated: 50 ms of latency leaves the error as it was.  Naive (late measurement + current slave pose): it degrades badly."""
    out = {}
    for lat, comp in ((0.0, True), (50.0, True), (50.0, False)):
        d = _paper_dict(timing={"samples": 1000}, sensor={"latency_ms": lat, "compensate_latency": comp})
        r = simulate(scenario_from_dict(d), controllers=["dmc"])
        out[(lat, comp)] = r.metrics["controllers"]["dmc"]["relative_position_error_mm"]["rms"]
    assert out[(50.0, True)] == pytest.approx(out[(0.0, True)], rel=0.05)
    assert out[(50.0, False)] > 5 * out[(50.0, True)]


def _close(a, b, path="metrics"):
    if isinstance(a, dict):
        assert set(a) == set(b), f"{path}: keys differ: {set(a) ^ set(b)}"
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, float) and isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12), f"{path}: {a} != {b}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def test_results_match_the_golden_metrics(paper):
    """Speed work must not change the results: the paper preset's metrics to 1e-9 (tests/data/regenerate_golden.py)."""
    import json
    from pathlib import Path

    from dualarm.report.metrics import without_timing

    golden = json.loads((Path(__file__).resolve().parents[1] / "data" / "golden_paper_metrics.json").read_text())
    _close(without_timing(paper.metrics), golden)


def test_paper_matches_its_golden_file(paper, check_golden):
    """tests/data/golden/paper.json (see tests/sim/test_golden_presets.py for the bands)."""
    check_golden("paper", paper)


def test_paper_sensor_matches_its_golden_file(paper_sensor, check_golden):
    check_golden("paper-sensor", paper_sensor)
