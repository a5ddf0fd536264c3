"""``dualarm drive``'s arguments: refused with one line naming the option and exit 2, before anything connects."""

from __future__ import annotations

import pytest

from dualarm.cli import main

GOOD = ["--master", "rtde://127.0.0.2", "--slave", "rtde://127.0.0.1"]


@pytest.mark.parametrize(
    "extra, option, text",
    [
        (["--stale-ms", "nan"], "--stale-ms", "finite"),
        (["--stale-ms", "1"], "--stale-ms", ">= 4 ms"),
        (["--rt-priority", "150"], "--rt-priority", "0 (none) to 99"),
        (["--master", "rtde://:::"], "--master", "no port"),
        (["--slave", "rtde://256.1.1.1"], "--slave", "not an IPv4 address"),
        (["--slave", "tcp://127.0.0.1"], "--slave", "rtde://HOST or inprocess"),
    ],
)
def test_bad_drive_arguments(tmp_path, capsys, extra, option, text):
    out = tmp_path / "out"
    rc = main(["drive", "seam-line", *GOOD, *extra, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("dualarm: error: ") and option in err[0] and text in err[0]
    assert not out.exists()


def test_a_laser_faster_than_the_interface_is_named(tmp_path, capsys):
    rc = main(["drive", "paper", *GOOD, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "sensor.rate_hz" in err[0] and "500 Hz" in err[0], err
