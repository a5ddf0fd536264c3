"""``dualarm drive`` and ``emulate-robot`` arguments: refused with one line naming the option and exit 2, before anything connects or listens."""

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


def test_a_laser_between_the_interface_samples_is_named(tmp_path, capsys):
    """A 0.5 ms plant and a 200 Hz laser: every other frame between two 2 ms cycles, where drive reads no joints."""
    f = tmp_path / "s.toml"
    f.write_text('extends = "seam-line"\n[timing]\nperiod_s = 0.002\n[plant]\nperiod_s = 0.0005\n[sensor]\nrate_hz = 200.0\n')
    rc = main(["drive", str(f), *GOOD, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "sensor.rate_hz" in err[0] and "falls between them" in err[0], err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "args, option, text",
    [
        (["--scenario", "seam-line", "--model", "UR10"], "--model", "from --scenario"),
        (["--scenario", "seam-line", "--home-deg", "0,0,0,0,0,0"], "--home-deg", "from --scenario"),
        (["--model", "XYZ", "--home-deg", "0,0,0,0,0,0"], "--model", "unknown model"),
    ],
)
def test_emulator_options_that_contradict_each_other_are_refused(capsys, args, option, text):
    rc = main(["emulate-robot", "--host", "127.0.0.9", *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and option in err[0] and text in err[0], err
