"""Scenario keys of the estimator and the disturbance, and the no-tracking metric, on a short seam."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.errors import ConfigError
from dualarm.task.scenario import scenario_from_dict


def sensor(**kw):
    return scenario_from_dict({"sensor": kw}).sensor


def test_estimator_default_and_old_files_keep_their_tracker():
    assert sensor().estimator == "kalman"
    assert sensor(deviation_filter_hz=20.0).estimator == "polynomial"  # a file from before the Kalman bank
    assert sensor(estimator="hold").estimator == "hold"
    s = load_scenario("seam-line")
    assert scenario_from_dict(s.model_dump()) == s  # round trip with every key given


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"estimator": "kalman", "deviation_filter_hz": 20.0}, "sensor.deviation_filter_hz"),
        ({"estimator": "hold", "deviation_filter_hz": 5.0}, "sensor.deviation_filter_hz"),
        ({"estimator": "polynomial"}, "sensor.deviation_filter_hz"),
        ({"estimator": "hold", "kalman_models": 4}, "sensor.kalman_models"),
        ({"estimator": "kalman", "rate_hz": 20.0}, "sensor.kalman_band_hz"),
        ({"kalman_band_hz": [5.0, 2.0]}, "sensor.kalman_band_hz"),
        ({"estimator": "median"}, "sensor.estimator"),
    ],
)
def test_contradictions_are_refused_naming_the_field(kw, field):
    with pytest.raises(ConfigError) as e:
        scenario_from_dict({"sensor": kw})
    assert e.value.field == field and "\n" not in str(e.value)


def test_several_vibrations_add_up():
    from dualarm.sim.cell import _disturbance

    sc = scenario_from_dict({"disturbance": {
        "vibration_amplitude_mm": 0.1, "vibration_frequency_hz": 2.0,
        "vibrations": [{"frequency_hz": 7.0, "amplitude_mm": 0.05, "direction": [1.0, 0.0, 0.0], "phase_deg": 90.0},
                       {"frequency_hz": 3.0, "amplitude_mm": 0.02, "direction": [0.0, 3.0, 4.0]}]}})
    T, n = 1e-3, 400
    t = np.arange(n) * T
    d = _disturbance(sc, n, T, np.eye(3))
    want = np.zeros((n, 3))
    want[:, 2] += 1e-4 * np.sin(2 * np.pi * 2 * t)
    want[:, 0] += 5e-5 * np.cos(2 * np.pi * 7 * t)
    want[:, 1:] += 2e-5 * np.sin(2 * np.pi * 3 * t)[:, None] * np.array([0.6, 0.8])
    np.testing.assert_allclose(d, want, rtol=0, atol=1e-15)
    with pytest.raises(ConfigError, match="direction"):
        scenario_from_dict({"disturbance": {"vibrations": [{"frequency_hz": 1.0, "amplitude_mm": 0.1, "direction": [0.0, 0.0, 0.0]}]}})


def test_the_kalman_bank_in_the_loop_beats_holding():
    """A 40 mm seam, 20 ms latency, 0.2 mm at 3 Hz: the bank's torch-to-seam error is far below holding the last measurement."""
    d = load_scenario("seam-line").model_dump()
    d["path"]["start_mm"], d["path"]["end_mm"] = [0.0, -20.0, 0.0], [0.0, 20.0, 0.0]
    d["sensor"].update(estimator="kalman", deviation_filter_hz=0.0, latency_ms=20.0)
    d["disturbance"]["vibration_frequency_hz"] = 3.0
    out, ratio = {}, {}
    for est in ("kalman", "hold"):
        d["sensor"]["estimator"] = est
        c = simulate(scenario_from_dict(d)).metrics["controllers"]["dmc"]
        out[est] = c["relative_position_error_mm"]["rms"]
        # no tracking is the vibration itself (the relative pose carries a translation unchanged): 0.2 / sqrt(2) mm
        # RMS over the 1.9 s after the start ramp (5.7 periods), 0.2 mm at its peak (plus in quadrature the master's own
        # lag behind its plan along the seam, 0.01 mm: 0.20025)
        nt = c["no_tracking_mm"]
        assert nt["rms"] == pytest.approx(0.2 / math.sqrt(2), rel=0.02) and nt["max"] == pytest.approx(math.hypot(0.2, 0.01), rel=1e-4)
        ratio[est] = c["tracked_over_no_tracking"]
        assert ratio[est]["rms"] == pytest.approx(out[est] / nt["rms"], rel=1e-12)
        assert ratio[est]["max"] == pytest.approx(c["relative_position_error_mm"]["max"] / nt["max"], rel=1e-12)
    assert ratio["kalman"]["rms"] < 0.5 and out["kalman"] < 0.6 * out["hold"], out
