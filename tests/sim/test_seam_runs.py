"""Seams: latency robustness, the disturbance model, the reach check, and bad seam input."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.cli import main
from dualarm.sim.cell import build_cell


def _file(tmp_path, body: str, name="s.toml"):
    p = tmp_path / name
    p.write_text(body)
    return p


def test_latency_50ms_stays_stable_and_accurate(tmp_path):
    p = _file(tmp_path, 'extends = "seam-line"\nname = "lat50"\n[sensor]\nlatency_ms = 50.0\n[timing]\ndwell_s = 0.0\n')
    m = simulate(load_scenario(p)).metrics["controllers"]["dmc"]
    assert m["relative_position_error_mm"]["rms"] <= 0.1
    assert m["relative_position_error_mm"]["max"] <= 0.3


def test_disturbance_is_the_configured_vibration_and_a_seeded_drift(tmp_path):
    p = _file(
        tmp_path,
        'extends = "seam-line"\nname = "d"\n[disturbance]\nvibration_amplitude_mm = 0.2\nvibration_frequency_hz = 2.0\n'
        "drift_std_mm = 0.05\ndrift_time_constant_s = 1.0\n",
    )
    sc = load_scenario(p)
    a, b = build_cell(sc), build_cell(sc)
    np.testing.assert_array_equal(a.disturbance_w, b.disturbance_w)
    # along the workpiece normal: vibration + drift; across it: drift only
    R = a.master.fk(a.master.q_nominal)[:3, :3]
    d = a.disturbance_w @ R  # workpiece axes
    t = np.arange(len(d)) * a.period_s
    vib = 0.2e-3 * np.sin(2 * np.pi * 2.0 * t)
    drift_z = d[:, 2] - vib
    for drift in (d[:, 0], d[:, 1], drift_z):
        assert 0.01e-3 < np.std(drift) < 0.15e-3  # about the configured 0.05 mm
    assert np.std(np.diff(drift_z)) < 0.01e-3  # slow: no sample-to-sample jumps


def test_zero_disturbance_leaves_the_master_on_plan():
    sc = load_scenario("seam-line")
    cell = build_cell(sc.model_copy(update={"disturbance": type(sc.disturbance)()}))
    assert not cell.disturbance_w.any()


def test_reach_check_names_the_first_failing_sample(tmp_path, capsys):
    p = _file(tmp_path, 'extends = "seam-line"\nname = "far"\n[path]\nkind = "line"\nstart_mm = [0.0, 0.0, 0.0]\nend_mm = [0.0, 2000.0, 0.0]\n')
    rc = main(["validate", str(p)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "path:" in err[0] and "sample" in err[0] and "t=" in err[0]


def _bad_run(tmp_path, capsys, body, needle, csv_text=None):
    if csv_text is not None:
        (tmp_path / "seam.csv").write_text(csv_text)
    p = _file(tmp_path, 'extends = "seam-line"\nname = "bad"\n' + body)
    rc = main(["run", str(p), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err
    assert len(err) == 1 and err[0].startswith("dualarm: error:")
    assert needle in err[0], err[0]
    assert not (tmp_path / "out").exists()


CSV_PATH = '[path]\nkind = "csv"\nfile = "seam.csv"\n'


@pytest.mark.parametrize(
    "body, needle, csv_text",
    [
        (CSV_PATH, "column", "x,y\n0,0\n0.1,0\n"),  # missing column
        (CSV_PATH, "row 2", "x,y,z\n0,0,0\n0.01,abc,0\n"),  # not a number
        (CSV_PATH, "row 2", "x,y,z\n0,0,0\nnan,0,0\n"),  # NaN
        (CSV_PATH, "seam.csv", "x,y,z\n"),  # no points
        ('[path]\nkind = "line"\nstart_mm = [0.0, 0.0, 0.0]\nend_mm = [0.0, 0.0, 0.0]\n', "path", None),  # zero length
        ('[path]\nkind = "circle"\ncenter_mm = [0.0, 0.0, 0.0]\nradius_mm = 0.0\n', "radius", None),
        ('[path]\nspeed_mm_s = 0.0\n', "path.speed_mm_s", None),
        ('[path]\nspeed_mm_s = -5.0\n', "path.speed_mm_s", None),
        ('[path]\nspeeed_mm_s = 5.0\n', "path.speeed_mm_s", None),  # unknown key
        ('[path]\nkind = "arc"\ncenter_mm = [0.0, 0.0, 0.0]\nradius_mm = 10.0\n', "sweep_deg", None),  # missing key
        ("[disturbance]\nvibration_direction = [0.0, 0.0, 0.0]\n", "vibration_direction", None),
    ],
)
def test_bad_seam_input(tmp_path, capsys, body, needle, csv_text):
    _bad_run(tmp_path, capsys, body, needle, csv_text)


@pytest.mark.parametrize(
    "path_table",
    [
        '[path]\nkind = "arc"\ncenter_mm = [0.0, 0.0, 0.0]\nradius_mm = 40.0\nstart_angle_deg = -60.0\nsweep_deg = 120.0\n',
        '[path]\nkind = "spline"\npoints_mm = [[0.0, -30.0, 0.0], [10.0, 0.0, 0.0], [0.0, 30.0, 0.0], [-10.0, 50.0, 0.0]]\n',
    ],
    ids=["arc", "spline"],
)
def test_arc_and_spline_seams_build_and_follow_the_seam(tmp_path, path_table):
    sc = load_scenario(_file(tmp_path, 'extends = "seam-line"\nname = "g"\n' + path_table))
    cell = build_cell(sc)
    # the master's planned end traces the seam at the weld speed (mm/s) in its cruise
    p = cell.master_plan[: cell.samples + 1, :3, 3]
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / cell.period_s
    assert v.max() == pytest.approx(sc.path.speed_mm_s * 1e-3, rel=1e-3)
    # the torch keeps its stand-off from the seam point
    torch = cell.master_plan[: cell.samples + 1] @ cell.T_me_st_path[: cell.samples + 1]
    d = np.linalg.norm(torch[:, :3, 3] - p, axis=1)
    np.testing.assert_allclose(d, sc.path.stand_off_mm * 1e-3, atol=1e-9)
