"""Shared by the simulation tests: the check of a run against its preset's golden file (tests/data/golden/), and the faults tests' short cell."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "data" / "golden"


def load_golden(preset: str) -> dict:
    path = GOLDEN_DIR / f"{preset}.json"
    if not path.is_file():
        pytest.fail(f"no golden file {path}: run python tests/data/regenerate_golden.py {preset}")
    return json.loads(path.read_text(encoding="utf-8"))


def _walk(actual, golden, band: dict, path: str, out: list) -> None:
    if isinstance(golden, dict):
        if not isinstance(actual, dict) or set(actual) != set(golden):
            extra = set(actual) ^ set(golden) if isinstance(actual, dict) else "not a table"
            out.append(f"{path}: keys differ: {extra}")
            return
        for k in golden:
            _walk(actual[k], golden[k], band, f"{path}.{k}", out)
    elif isinstance(golden, list):  # a list (of numbers or tables, e.g. the supervisor's faults): element by element, in the band
        if not isinstance(actual, list) or len(actual) != len(golden):
            out.append(f"{path}: {actual!r} != golden {golden!r}")
            return
        for i, (a, g) in enumerate(zip(actual, golden)):
            _walk(a, g, band, f"{path}[{i}]", out)
    elif isinstance(golden, float) and isinstance(actual, float):
        tol = max(band["rel"] * abs(golden), band["abs"])
        if not abs(actual - golden) <= tol:
            out.append(f"{path}: {actual!r} != golden {golden!r} (|diff| {abs(actual - golden):.3g} > {tol:.3g})")
    elif actual != golden:
        out.append(f"{path}: {actual!r} != golden {golden!r}")


@pytest.fixture(scope="session")
def check_golden():
    """``check_golden(preset, result)``: the run's metrics (without timings) against tests/data/golden/<preset>.json.

    The band is the file's own (``band``: floats within max(rel * |golden|,
    abs), all else equal), written by tests/data/regenerate_golden.py from
    the measured run-to-run and engine variation; every difference is listed.
    """
    from dualarm.report.metrics import without_timing

    def check(preset: str, result) -> None:
        g = load_golden(preset)
        assert g["preset"] == preset == result.scenario.name
        diffs: list[str] = []
        _walk(without_timing(result.metrics), g["metrics"], g["band"], "metrics", diffs)
        assert not diffs, f"{preset}: {len(diffs)} metrics off the golden file:\n" + "\n".join(diffs[:20])

    return check


#: the faults tests' cell: the paper path, 800 samples of 1 ms, a noisy late laser, a vibrating master
FAULT_CELL_SAMPLES = 800


def _fault_cell(samples: int):
    import math

    from dualarm.sim.cell import build_cell
    from dualarm.sim.identify import identify_step_response
    from dualarm.task.scenario import scenario_from_dict

    sc = scenario_from_dict({
        "name": "faults-test", "seed": 3, "timing": {"samples": samples},
        "sensor": {"latency_ms": 2.0, "noise_std_mm": 0.01, "deviation_filter_hz": 20.0},
        "disturbance": {"vibration_amplitude_mm": 0.1, "vibration_frequency_hz": 2.0},
        "run": {"controllers": ["dmc"]},
    })
    cell = build_cell(sc)
    d = sc.dmc
    a = identify_step_response(cell.slave_plant(), cell.q_slave_home, d.model_length, d.identification_step_mm * 1e-3,
                               cell.T_w_task[:3, :3], outputs="position", step_rad=math.radians(d.identification_step_deg))
    return sc, cell, a


@pytest.fixture(scope="session")
def fault_base():
    """(scenario, cell, DMC's step response) of a short paper-path cell with a noisy laser, built once for the faults tests.

    Each test swaps the scenario's faults and supervisor into it (the cell's arms and plans do not depend on them).
    """
    return _fault_cell(FAULT_CELL_SAMPLES)


@pytest.fixture(scope="session")
def fault_base_long():
    """As :func:`fault_base`, 1500 samples: past the sine's crest, where the slave's wrist bends back."""
    return _fault_cell(1500)
