"""A small sweep for the study tests: the paper path, 300 samples, DMC and PID, a grid, random draws."""

from __future__ import annotations

import pytest

MINI = """scenario = "paper"
controllers = ["dmc", "pid"]
runs = 2
seed = 3
[set]
"timing.samples" = 300
"run.transient_s" = 0.1
"dmc.R" = 0.3
[grid]
"sensor.latency_ms" = [0, 20]
"dmc.alpha" = [0.0, 0.985]
[random]
"sensor.noise_std_mm" = { uniform = [0.01, 0.05] }
"calibration_error.xyz_mm" = { normal_std = 0.2 }
"""


@pytest.fixture
def mini(tmp_path):
    f = tmp_path / "mini.toml"
    f.write_text(MINI, encoding="utf-8")
    return f


@pytest.fixture(scope="session")
def mini_text():
    return MINI


@pytest.fixture(scope="session")
def mini_serial(tmp_path_factory):
    """(sweep file, table, directory) of MINI run serially in this process, with its figures: the reference table
    that the pool, the Dask cluster and a resumed sweep must give (computed once per test process)."""
    from dualarm import sweep

    d = tmp_path_factory.mktemp("serial")
    f = d / "mini.toml"
    f.write_text(MINI, encoding="utf-8")
    return f, sweep(f, d / "out", workers=0), d / "out"


def _timing_free(table):
    # the columns measured by the wall clock differ from run to run on any machine
    keep = [c for c in table.column_names if not c.startswith("step_time_us.") and c != "warnings"]
    return table.select(keep)


@pytest.fixture(scope="session")
def timing_free():
    """The table without its wall-clock columns (step_time_us.*, and the warnings that quote them)."""
    return _timing_free
