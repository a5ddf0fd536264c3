"""A controller of the user's own (the Controller protocol) runs in the closed loop and is scored like the built-in ones."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.control import DMC, Controller
from dualarm.errors import ConfigError, MeasurementError
from dualarm.report.figures import write_figures
from dualarm.report.summary import summary_table
from dualarm.report.timeseries import read_timeseries, write_timeseries


def _short(name: str, samples: int):
    sc = load_scenario(name)
    return sc.model_copy(update={"timing": sc.timing.model_copy(update={"samples": samples})})


class Proportional:
    """The README's example: the preview's next reference fed forward, plus a proportional correction."""

    name = "p-ff"

    def __init__(self, kp: float = 0.5):
        self.kp = kp
        self.seen: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.calls: list[str] = []

    def setup(self, step_response, period_s, horizon):
        self.calls.append("setup")
        self.setup_args = (step_response, period_s, horizon)

    def reset(self, y0, u0):
        self.calls.append("reset")
        self.y0 = np.array(y0)

    def step(self, y_measured, reference):
        u = reference[0] + self.kp * (reference[0] - y_measured)
        self.seen.append((y_measured, reference, u))
        return u


class DelegatingDMC:
    """A user's controller that builds the scenario's DMC from the step response it is given, and delegates to it."""

    def __init__(self, d):
        self.d = d

    def setup(self, step_response, period_s, horizon):
        d = self.d
        self.dmc = DMC(step_response, horizon, d.M, Q=d.Q, R=d.R, h=d.h, alpha=d.alpha)

    def reset(self, y0, u0):
        self.dmc.reset(y0, u0)

    def step(self, y_measured, reference):
        return self.dmc.step(y_measured, reference)


def test_a_users_controller_runs_through_simulate_the_metrics_figures_timeseries_and_summary(tmp_path):
    sc = _short("paper", 800)
    ctrl = Proportional()
    assert isinstance(ctrl, Controller)
    res = simulate(sc, ["dmc", ctrl])
    assert list(res.runs) == ["dmc", "p-ff"]
    run = res["p-ff"]
    # setup before reset, with the identified step response, the period and the horizon
    assert ctrl.calls == ["setup", "reset"]
    a, T, P = ctrl.setup_args
    np.testing.assert_array_equal(a, res.step_responses["position"])
    assert a.shape == (sc.dmc.model_length, 3, 3) and T == sc.timing.period_s and P == sc.dmc.P
    # the loop gave it y(k) and y_r(k+1..k+P) and applied what it returned
    assert len(ctrl.seen) == 800
    np.testing.assert_array_equal(ctrl.y0, run.actual[0])
    for k in (0, 1, 399, 799):
        y, ref, u = ctrl.seen[k]
        assert y.shape == (3,) and ref.shape == (P, 3)
        np.testing.assert_array_equal(y, run.actual[k])
        np.testing.assert_array_equal(u, run.command[k])
    assert np.all(np.isnan(run.predicted))  # no prediction attribute: none recorded
    # scored like the built-in ones; the feedforward tracks the moving reference within a few paper units' thousandths
    m = res.metrics["controllers"]["p-ff"]
    assert set(m) == set(res.metrics["controllers"]["dmc"]) - {"one_step_prediction_error_mm"}  # it predicts nothing
    rms = m["relative_position_error"]["rms"]
    assert 0.0 < rms < 0.05
    assert m["step_time_us"]["median"] > 0
    figs = write_figures(res, tmp_path / "figs")
    assert all(p.stat().st_size > 10_000 for p in figs.values())
    ts = read_timeseries(write_timeseries(res, tmp_path / "timeseries.csv"))
    np.testing.assert_allclose(ts["p_ff_actual_x_m"], run.actual[:, 0], rtol=1e-8, atol=1e-12)  # the CSV keeps 9 significant digits
    from rich.console import Console

    console = Console(record=True, width=200)
    console.print(summary_table(res.metrics))
    assert "p-ff" in console.export_text()


def test_a_users_dmc_is_the_built_in_dmc_bit_for_bit():
    """The same DMC behind the user path (stepwise, its own step) and as the built-in name (fused)."""
    sc = _short("paper", 500)
    res = simulate(sc, ["dmc", DelegatingDMC(sc.dmc)])
    built_in, user = res["dmc"], res["custom"]
    for f in ("reference", "actual", "command_full", "q_slave", "q_slave_command", "deviation_estimate"):
        np.testing.assert_array_equal(getattr(user, f), getattr(built_in, f), err_msg=f)


def test_names_default_and_repeat_and_pose_outputs():
    sc = _short("paper-orientation", 200)

    class Hold:
        outputs = "pose"

        def reset(self, y0, u0):
            self.u0 = np.array(u0)

        def step(self, y_measured, reference):
            assert y_measured.shape == (6,) and reference.shape == (sc.dmc.P, 6)
            return reference[0]

    res = simulate(sc, [Hold(), Hold(), "dmc:pose"])
    assert list(res.runs) == ["custom", "custom-2", "dmc:pose"]
    assert res["custom"].outputs == "pose" and res["custom"].command_full.shape == (201, 6)
    np.testing.assert_array_equal(res["custom"].actual, res["custom-2"].actual)


def test_bad_controllers_are_one_line_errors():
    sc = _short("paper", 50)
    with pytest.raises(ConfigError, match="controller.*neither a controller name nor an object"):
        simulate(sc, [object()])

    class Bad:
        def __init__(self, out, **attrs):
            self.out = out
            self.__dict__.update(attrs)

        def reset(self, y0, u0):
            pass

        def step(self, y, ref):
            return self.out

    with pytest.raises(ConfigError, match="outputs must be 'position' or 'pose'"):
        simulate(sc, [Bad(np.zeros(3), outputs="joint")])
    with pytest.raises(ConfigError, match=r"custom: step\(\) must return 3 numbers.*shape \(2,\)"):
        simulate(sc, [Bad(np.zeros(2))])
    with pytest.raises(ConfigError, match=r"mine: step\(\) returned u\[1\] = nan"):
        simulate(sc, [Bad(np.array([0.0, np.nan, 0.0]), name="mine")])
    with pytest.raises(ConfigError, match="engine"):
        simulate(sc, [Proportional()], engine="fused")


def test_a_users_controller_never_sees_a_non_finite_input():
    """A NaN in the master's plan is refused by the loop before the controller is called."""
    from dualarm.sim.cell import build_cell
    from dualarm.sim.closed_loop import run_loop

    cell = build_cell(_short("paper", 200))
    cell.master_plan[150, 0, 3] = np.nan  # first in the horizon at sample 100 (row 49)
    ctrl = Proportional()
    with pytest.raises(MeasurementError, match=r"reference\[49, 0\] is nan"):
        run_loop(cell, ctrl, "p-ff", 0)
    assert len(ctrl.seen) == 100 and all(np.isfinite(r).all() for _, r, _ in ctrl.seen)


def test_the_readme_example_runs_and_is_scored(capsys):
    """README's 'Your own controller' example, run as written."""
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("### Your own controller") :]
    code = section[section.index("```python\n") + len("```python\n") :]
    code = code[: code.index("```")]
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 - our own README
    res = ns["result"]
    assert list(res.runs) == ["dmc", "pid", "p-ff"]
    m = res.metrics["controllers"]
    # the numbers README quotes (measured: 0.021 mm, DMC 0.147 mm, PID 1.53 mm)
    assert ns["FeedforwardP"]().kp == 0.5 and res.runs["p-ff"].controller == "p-ff"
    rms = {nm: m[nm]["relative_position_error_mm"]["rms"] for nm in m}
    assert rms["p-ff"] == pytest.approx(0.021, abs=5e-4)
    assert rms["dmc"] == pytest.approx(0.15, abs=5e-3) and rms["pid"] == pytest.approx(1.5, abs=0.05)
    assert "rms" in capsys.readouterr().out
