"""Fig. 13 (the Kalman bank's forecast against the truth) and the replay behind it, on a 1 s seam."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.report.figures import FIGURE_FILES, draw_figure, write_figures
from dualarm.report.figures_forecast import FILE, forecast_replay, forecast_runs
from dualarm.task.scenario import scenario_from_dict


def _short(estimator: str):
    d = load_scenario("seam-line").model_dump()
    d["path"]["start_mm"], d["path"]["end_mm"] = [0.0, -10.0, 0.0], [0.0, 10.0, 0.0]
    d["sensor"].update(estimator=estimator, latency_ms=20.0)
    return simulate(scenario_from_dict(d, "short seam"))


@pytest.fixture(scope="module")
def kalman_result():
    return _short("kalman")


def test_the_replay_is_the_runs_estimator(kalman_result):
    """The replay sees the run's deviation through the same laser model: its estimate follows the run's to the noise."""
    r = kalman_result
    run = r.runs["dmc"]
    k0 = int(0.5 / r.period_s)
    ats = [k0, k0 + 100]
    rep = forecast_replay(r, "dmc", ats)
    diff = rep["estimate"][k0:] - run.deviation_estimate[k0:]
    noise = r.scenario.sensor.noise_std_mm * 1e-3
    assert np.sqrt(np.mean(diff**2)) < noise  # two noise draws through the same filter: well below the laser's noise
    assert sorted(rep["forecast"]) == ats
    for k in ats:
        f, s = rep["forecast"][k], rep["std"][k]
        assert f.shape == s.shape == (r.scenario.dmc.P + 1, 3)
        assert np.all(np.diff(s[:, 0]) > 0)  # the uncertainty grows over the horizon
        # the truth over the horizon lies inside the +-4 sd band (0.2 mm vibration at 2 Hz, 20 ms latency)
        truth = rep["truth"][k : k + len(f)]
        assert np.all(np.abs(truth[:, 0] - f[:, 0]) < 4 * s[:, 0] + 1e-9)


def test_fig13_is_drawn_for_the_kalman_estimator_only(kalman_result, tmp_path):
    assert FIGURE_FILES["fig13_forecast"] == FILE and list(forecast_runs(kalman_result)) == ["dmc"]
    fig = draw_figure("fig13_forecast", kalman_result)
    assert len(fig.axes) == 2 and len(fig.axes[1].collections) == len(range(0, 400, 50))  # one band per forecast
    hold = _short("hold")
    assert forecast_runs(hold) == {}
    with pytest.raises(ValueError, match="Kalman estimator"):
        draw_figure("fig13_forecast", hold)
    assert "fig13_forecast" not in write_figures(hold, tmp_path / "hold")
