"""A short real run with hostile strings in its name and description, shared by the HTML report's tests."""

from __future__ import annotations

import pytest

#: the strings a scenario could use to inject script or markup into a report someone else opens
EVIL_NAME = "<script>window.__pwned = 'name'</script>cell"
EVIL_DESCRIPTION = "short run <img src=x onerror=\"window.__pwned = 'description'\"> & \"quotes\""


@pytest.fixture(scope="session")
def evil_strings() -> tuple[str, str]:
    """(name, description) of :func:`short_run_dir`'s scenario."""
    return EVIL_NAME, EVIL_DESCRIPTION


@pytest.fixture(scope="session")
def short_run_dir(tmp_path_factory):
    """`dualarm run` of the paper's experiment over 0.4 s (DMC and PID), with the report; its directory."""
    from dualarm.cli import main

    root = tmp_path_factory.mktemp("html-report")
    toml = root / "evil.toml"
    toml.write_text(
        'extends = "paper"\n'
        f"name = '''{EVIL_NAME}'''\n"
        f"description = '''{EVIL_DESCRIPTION}'''\n"
        "[timing]\nsamples = 400\n",
        encoding="utf-8",
    )
    out = root / "run"
    assert main(["run", str(toml), "--out", str(out), "--no-figures", "--report", "--quiet"]) == 0
    return out


#: a sweep file's name, description and [set] scenario name carrying the same kind of strings
EVIL_SWEEP_FILE = "sweep <img src=x onerror=alert(1)>.toml"
EVIL_SWEEP = f"""scenario = "paper"
description = '''<script>window.__pwned = 'sweep'</script> latency & alpha'''
controllers = ["dmc", "pid"]
runs = 2
seed = 3
[set]
"timing.samples" = 300
"run.transient_s" = 0.1
"dmc.R" = 0.3
name = '''{EVIL_DESCRIPTION}'''
[grid]
"sensor.latency_ms" = [0, 20]
"dmc.alpha" = [0.0, 0.985]
[random]
"sensor.noise_std_mm" = {{ uniform = [0.01, 0.05] }}
"""


@pytest.fixture(scope="session")
def evil_sweep_strings() -> tuple[str, str, str]:
    """(file name, description, scenario name) of :func:`sweep_dir`'s sweep."""
    return EVIL_SWEEP_FILE, "<script>window.__pwned = 'sweep'</script> latency & alpha", EVIL_DESCRIPTION


@pytest.fixture(scope="session")
def sweep_dir(tmp_path_factory):
    """`dualarm sweep --report --strict` of 8 short paper runs (2 x 2 grid, 2 runs a cell, DMC and PID) into a directory.

    The DMC without reference softening (dmc.alpha = 0) at R = 0.3 fails part-way in every run of its cells: 4
    failed rows, so --strict exits 4 after writing everything.
    """
    from dualarm.cli import main

    root = tmp_path_factory.mktemp("sweep-report")
    f = root / EVIL_SWEEP_FILE
    f.write_text(EVIL_SWEEP, encoding="utf-8")
    out = root / "out"
    assert main(["sweep", str(f), "--out", str(out), "--workers", "0", "--report", "--strict", "--quiet"]) == 4
    return out


FAULTS = """extends = "paper"
name = "paper-faults"
[timing]
samples = 400
[supervisor]
max_data_age_ms = 60.0
[[faults]]
kind = "blackout"
start_s = 0.12
duration_s = 0.1
[[faults]]
kind = "master_jump"
start_s = 0.3
offset_mm = [0.0, 0.0, 0.5]
"""


@pytest.fixture(scope="session")
def faults_run_dir(tmp_path_factory):
    """A 0.4 s paper run (DMC, PID) with a 100 ms laser blackout (hold, then a protective stop after 60 ms without data,
    resumed once data is back) and a 0.5 mm slip at 0.3 s; its report."""
    root = tmp_path_factory.mktemp("faults-report")
    (root / "faults.toml").write_text(FAULTS, encoding="utf-8")
    out = root / "run"
    from dualarm.cli import main

    assert main(["run", str(root / "faults.toml"), "--out", str(out), "--no-figures", "--report", "--quiet"]) == 0
    return out
