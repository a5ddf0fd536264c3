"""The multi-rate loop: the controller every timing.period_s, both arms' plants every plant.period_s (a whole fraction), the command held.

Closed forms: the kinematic servo's zero-order hold is exact, so while no
joint reaches a limit the multi-rate run is the single-rate run (to
rounding); the physics plant's set-point is held over the control period, so
n plant periods of s physics steps are n s physics steps.  The two runners
agree bit for bit on a multi-rate run (also tests/sim/test_compiled_loop.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.errors import ConfigError

FIELDS = ("actual", "command", "q_slave", "q_master", "master_actual", "deviation_estimate")


def _paper(**over):
    base = {"timing.period_s": 0.002, "sensor.rate_hz": 500.0, "timing.samples": 250, "path.x_period_samples": 1000.0, "dmc.model_length": 120,
            "run.controllers": ["dmc", "pid"]}
    return load_scenario("paper").with_overrides({**base, **over})


@pytest.mark.parametrize("over, msg", [
    ({"plant.period_s": 0.0007}, r"plant\.period_s=0\.0007 must divide timing\.period_s=0\.002"),
    ({"plant.period_s": 0.004}, r"plant\.period_s=0\.004 is longer than the control period timing\.period_s=0\.002"),
    ({"plant.period_s": 1e-5}, r"plant\.period_s=1e-05 gives 200 plant periods per control period; at most 100"),
    ({"plant.period_s": -0.001}, r"plant\.period_s"),
])
def test_bad_plant_periods_are_refused_in_one_line_naming_the_key(over, msg):
    with pytest.raises(ConfigError, match=msg) as e:
        _paper(**over)
    assert "\n" not in str(e.value)


def test_the_plant_period_splits_the_control_period():
    sc = _paper(**{"plant.period_s": 0.0005})
    assert sc.plant_periods == 4 and sc.plant_period_s == pytest.approx(0.0005, rel=1e-15)
    assert _paper().plant_periods == 1 and _paper().plant_period_s == 0.002
    assert _paper(**{"plant.period_s": 0.002}).plant_periods == 1


def test_unsaturated_multi_rate_run_is_the_single_rate_run_and_a_saturated_one_is_not():
    """No joint at a limit (the paper's start from rest reaches the default 50 rad/s^2): the exact ZOH makes 4 plant periods of 0.5 ms one period of 2 ms (rounding apart).
    Acceleration limited to 3 rad/s^2 (reached in the paper's start-up): the clipped rule is not exact and the plant period shows."""
    for lim, same in ((1e6, True), (3.0, False)):
        over = {"servo.max_acceleration_rad_s2": lim, "servo.max_velocity_rad_s": 1e3}
        one, four = simulate(_paper(**over)), simulate(_paper(**over, **{"plant.period_s": 0.0005}))
        for c in ("dmc", "pid"):
            a, b = one.runs[c], four.runs[c]
            gap = max(float(np.abs(getattr(a, f) - getattr(b, f)).max()) for f in ("actual", "q_slave", "q_master"))
            if same:
                assert gap < 1e-10, c
            else:
                assert gap > 1e-6, c


def test_both_runners_agree_bit_for_bit_on_a_multi_rate_run_with_limits_and_a_protective_stop():
    sc = _paper(**{"plant.period_s": 0.0005, "servo.max_acceleration_rad_s2": 3.0, "supervisor.enabled": True,
                   "faults": [{"kind": "blackout", "start_s": 0.1, "duration_s": 0.3}], "supervisor.max_data_age_ms": 60.0})
    a, b = simulate(sc, engine="fused"), simulate(sc, engine="stepwise")
    for c in ("dmc", "pid"):
        for f in FIELDS:
            assert np.array_equal(getattr(a.runs[c], f), getattr(b.runs[c], f)), (c, f)
        assert (a.runs[c].supervisor_state == 2).any()  # the braked slave, the master on its servos


def test_physics_plant_periods_of_s_substeps_are_n_s_substeps():
    """MuJoCo's set-point is held over the control period: plant.period_s = T/2 with 1 physics step each is 2 substeps at T, step for step."""
    base = {"plant.kind": "mujoco", "run.controllers": ["dmc"], "dmc.identification_step_mm": 10.0}
    a = simulate(_paper(**base, **{"plant.substeps": 2}))
    b = simulate(_paper(**base, **{"plant.substeps": 1, "plant.period_s": 0.001}), engine="stepwise")
    for f in FIELDS + ("torque_slave", "torque_master"):
        assert np.array_equal(getattr(a.runs["dmc"], f), getattr(b.runs["dmc"], f)), f
