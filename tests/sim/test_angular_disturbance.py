"""The master end's angular vibration ([[disturbance.angular_vibrations]]): the disturbance, what the loop does with it, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dualarm import load_scenario, simulate
from dualarm.cli import main
from dualarm.sim.cell import build_cell

SHORT = {"path.start_mm": [0.0, -5.0, 0.0], "path.end_mm": [0.0, 5.0, 0.0], "timing.dwell_s": 0.0}


def _scenario(angular, **extra):
    over = {**SHORT, "disturbance.vibration_amplitude_mm": 0.0, "disturbance.angular_vibrations": angular, **extra}
    return load_scenario("seam-line").with_overrides(over)


def test_the_rotation_is_the_sum_of_the_tones_world_or_task_axes():
    tones = [{"frequency_hz": 3.0, "amplitude_deg": 0.2, "axis": [2.0, 0.0, 0.0]},
             {"frequency_hz": 7.0, "amplitude_deg": 0.1, "axis": [0.0, 1.0, 1.0], "frame": "task", "phase_deg": 30.0}]
    cell = build_cell(_scenario(tones))
    t = np.arange(cell.samples + 1) * cell.period_s
    u2 = cell.T_w_task[:3, :3] @ (np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0))
    want = (np.radians(0.2) * np.sin(2 * np.pi * 3.0 * t))[:, None] * np.array([1.0, 0.0, 0.0]) \
        + (np.radians(0.1) * np.sin(2 * np.pi * 7.0 * t + np.radians(30.0)))[:, None] * u2
    np.testing.assert_allclose(cell.disturbance_rotvec_w, want, rtol=0, atol=1e-15)
    # none asked for: no rotation at all (the loop's arrays as before)
    assert build_cell(load_scenario("seam-line")).disturbance_rotvec_w is None


@pytest.mark.parametrize("engine", ["fused", "stepwise"])
def test_the_masters_end_turns_about_its_point_and_the_torch_with_it(engine):
    sc = _scenario([{"frequency_hz": 3.0, "amplitude_deg": 0.2, "axis": [1.0, 0.0, 0.0]}])
    res = simulate(sc, ["dmc"], engine=engine, workers=1)
    run, cell = res["dmc"], build_cell(sc)
    m = len(run.t_s)
    # the desired torch orientation is the undisturbed master's turned on the left by the disturbance's rotation (the
    # master's joints follow their feedforward either way), and the plan's to the master servo's ~1e-9 rad
    R_turn = Rotation.from_rotvec(cell.disturbance_rotvec_w[:m]).as_matrix()
    calm = simulate(_scenario([]), ["dmc"], engine=engine, workers=1)["dmc"]
    np.testing.assert_allclose(run.R_desired, R_turn @ calm.R_desired, rtol=0, atol=1e-13)
    np.testing.assert_allclose(run.R_desired, R_turn @ cell.R_slave_tool[:m], rtol=0, atol=1e-8)
    # the no-tracking orientation error is the rotation's angle, |0.2 deg sin(2 pi 3 t)|
    want = np.radians(0.2) * np.abs(np.sin(2 * np.pi * 3.0 * run.t_s))
    np.testing.assert_allclose(run.no_tracking_orientation_rad, want, rtol=0, atol=1e-8)
    mt = res.metrics["controllers"]["dmc"]
    assert mt["no_tracking_orientation_deg"]["max"] == pytest.approx(0.2, abs=1e-3)
    assert mt["orientation_tracked_over_no_tracking"]["rms"] == pytest.approx(
        mt["orientation_error_deg"]["rms"] / mt["no_tracking_orientation_deg"]["rms"], rel=1e-12)
    # the torch point moves with the turned end: the reference less the undisturbed run's is the end-torch lever turned
    lever = np.einsum("kij,kj->ki", cell.master_plan[:m, :3, :3], cell.T_me_st_path[:m, :3, 3])
    moved = np.einsum("kij,kj->ki", R_turn, lever) - lever
    assert np.abs(moved).max() > 3e-5  # 15 mm x 0.2 deg = 52 um
    np.testing.assert_allclose(run.reference - calm.reference, moved @ cell.T_w_task[:3, :3], rtol=0, atol=1e-10)


def test_presets_without_it_report_no_orientation_no_tracking():
    mt = simulate(load_scenario("seam-line").with_overrides(SHORT), ["dmc"], workers=1).metrics["controllers"]["dmc"]
    assert "no_tracking_orientation_deg" not in mt and "orientation_error_deg" in mt


@pytest.mark.parametrize(
    "body, needle",
    [
        ("amplitude_deg = -0.1\naxis = [1.0, 0.0, 0.0]\n", "disturbance.angular_vibrations.0.amplitude_deg"),
        ("amplitude_deg = 0.1\naxis = [0.0, 0.0, 0.0]\n", "disturbance.angular_vibrations.0.axis"),
        ("amplitude_deg = 0.1\nframe = \"tool\"\n", "disturbance.angular_vibrations.0.frame"),
        ("amplitude_deg = 0.1\nfrequency_hz = 0.0\n", "disturbance.angular_vibrations.0.frequency_hz"),
    ],
)
def test_bad_angular_vibration_is_one_line_naming_the_field(tmp_path, capsys, body, needle):
    p = tmp_path / "s.toml"
    body = body if "frequency_hz" in body else body + "frequency_hz = 3.0\n"
    p.write_text('extends = "seam-line"\nname = "bad"\n[[disturbance.angular_vibrations]]\n' + body)
    rc = main(["run", str(p), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("dualarm: error:"), err
    assert needle in err[0], err[0]
    assert not (tmp_path / "out").exists()


def test_the_orientation_bank_tracks_the_turning_end_better_than_holding_and_not_tracking():
    tone = [{"frequency_hz": 3.0, "amplitude_deg": 0.2, "axis": [1.0, 0.0, 0.0]}]
    over = {"path.start_mm": [0.0, -15.0, 0.0], "path.end_mm": [0.0, 15.0, 0.0], "sensor.latency_ms": 20.0}
    m = {}
    for name, bank in (("held", False), ("bank", True)):
        sc = _scenario(tone, **over, **{"sensor.kalman_orientation": bank})
        m[name] = simulate(sc, ["dmc"], workers=1).metrics["controllers"]["dmc"]
    none = m["bank"]["no_tracking_orientation_deg"]["rms"]
    assert none == pytest.approx(m["held"]["no_tracking_orientation_deg"]["rms"], rel=1e-12)
    # held 20 ms late at 3 Hz, the orientation is worse than not tracking; the bank's forecast far better than both
    assert m["held"]["orientation_error_deg"]["rms"] > none
    assert m["bank"]["orientation_error_deg"]["rms"] < 0.3 * none
    # and the torch point, which the turned lever moves: the bank's forecast turns it too
    assert m["bank"]["relative_position_error_mm"]["rms"] < 0.5 * m["held"]["relative_position_error_mm"]["rms"]
