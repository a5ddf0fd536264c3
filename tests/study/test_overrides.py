"""Scenario.with_overrides: dotted keys, validated like a file, errors naming the dotted key."""

from __future__ import annotations

import pytest

from dualarm import ConfigError, load_scenario


def test_overrides_equal_the_same_keys_in_a_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('extends = "seam-line"\nname = "seam-line"\n[sensor]\nlatency_ms = 20.0\n[dmc]\nR = 5.0\n', encoding="utf-8")
    sc = load_scenario("seam-line")
    varied = sc.with_overrides({"sensor.latency_ms": 20, "dmc.R": 5.0})
    assert varied == load_scenario(f)
    assert varied.sensor.latency_ms == 20.0 and isinstance(varied.sensor.latency_ms, float)
    assert sc.sensor.latency_ms == 5.0  # the original is frozen and unchanged


def test_a_whole_table_and_an_unset_table():
    p = load_scenario("paper")
    moved = p.with_overrides({"frames.master_base_to_slave_base.xyz_m": [1.2, -0.3, 0.0]})
    assert moved.frames.master_base_to_slave_base.xyz_m == [1.2, -0.3, 0.0]
    assert moved.frames.master_base_to_slave_base.rpy_deg == [0.0, 0.0, 180.0]  # the rest of the table kept
    table = p.with_overrides({"sensor.mount": {"xyz_m": [0.0, 0.01, 0.0], "rpy_deg": [0.0, 0.0, 0.0]}})
    assert table.sensor.mount.xyz_m == [0.0, 0.01, 0.0]


@pytest.mark.parametrize(
    "over, field, words",
    [
        ({"sensor.latency_m": 1.0}, "sensor.latency_m", "unknown key"),
        ({"sensor.latency_ms": -1.0}, "sensor.latency_ms", "greater than or equal to 0"),
        ({"sensor.latency_ms": "5"}, "sensor.latency_ms", "valid number"),
        ({"sensor.latency_ms": float("nan")}, "sensor.latency_ms", "finite"),
        ({"sensor.latency_ms.x": 1.0}, "sensor.latency_ms.x", "not a table"),
        ({"dmc.M": 60}, "dmc", "P=50 must be >= M=60"),
        ({"dmc.qdmc_move_blocks": [1, 2]}, "dmc", "qdmc_move_blocks sum to 3; they must sum to M=50"),
        ({"dmc.qdmc_move_blocks": [0, 50]}, "dmc.qdmc_move_blocks.0", "greater than or equal to 1"),
        ({"frames.master_base_to_slave_base.xyz_m": [1.0, 0.0, 0.0]}, "frames", 'placement = "auto"'),
        ({"": 1}, "", "dotted scenario key"),
    ],
)
def test_bad_overrides_name_the_dotted_key(over, field, words):
    with pytest.raises(ConfigError) as e:
        load_scenario("seam-line").with_overrides(over, source="mine")
    msg = str(e.value)
    assert msg.startswith("mine: ") and words in msg and "\n" not in msg
    assert (e.value.field or "") == field
