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
