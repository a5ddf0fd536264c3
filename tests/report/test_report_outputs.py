"""Figures and the time-series CSV from a small hand-built SimResult (no simulation)."""

from __future__ import annotations

import struct
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from dualarm.report.figures import (
    fig4_arms,
    fig6_dmc_vs_pid,
    write_figures,
)
from dualarm.report.timeseries import read_timeseries, write_timeseries
from dualarm.sim.result import ControllerRun, SimResult

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
UNIT = 0.1
T = 0.002
K = 600  # 1.2 s at 2 ms: covers fig. 6's 1 s window


class FakeArm:
    """A planar-ish 6-joint chain: link_points(q) -> (8, 3) world points."""

    def __init__(self, base_xyz, sign):
        self.base = np.asarray(base_xyz, dtype=float)
        self.sign = sign

    def link_points(self, q):
        q = np.asarray(q, dtype=float)
        pts = [self.base, self.base + [0, 0, 0.6]]
        p = pts[-1].copy()
        ang = 0.0
        for j in range(6):
            ang += q[j] * 0.3
            p = p + 0.12 * np.array([self.sign * np.cos(ang), 0.05 * j, np.sin(ang)])
            pts.append(p.copy())
        return np.array(pts)


def _run(name: str, t: np.ndarray, with_prediction: bool, lag: float, rng) -> ControllerRun:
    n = len(t)
    ref = np.column_stack([np.sin(2 * np.pi * t / t[-1]), np.full(n, -0.8), np.full(n, 0.8)]) * UNIT
    approach = 1.0 - np.exp(-t / lag)
    actual = ref * approach[:, None]
    actual[:, 0] = np.sin(2 * np.pi * (t - lag) / t[-1]) * UNIT * approach
    predicted = np.full((n, 3), np.nan)
    snaps = {}
    if with_prediction:
        predicted[1:] = actual[1:] + 1e-6 * rng.standard_normal((n - 1, 3))
        predicted[0] = actual[0]
        predicted[5] = np.nan  # a hole in the prediction must survive the CSV
        for k in range(0, n - 20, 150):
            snaps[k] = actual[k + 1 : k + 21] + 1e-4
    q_s = 0.1 * rng.standard_normal((n, 6)) + np.linspace(0, 0.5, n)[:, None]
    q_m = 0.1 * rng.standard_normal((n, 6)) - np.linspace(0, 0.5, n)[:, None]
    command = actual + 1e-3
    return ControllerRun(
        controller=name,
        t_s=t,
        reference=ref,
        planned_reference=ref.copy(),
        actual=actual,
        predicted=predicted,
        command=command,
        master_actual=ref + [0.05, 0.0, 0.0],
        master_planned=ref + [0.05, 0.0, 0.0],
        deviation_estimate=np.zeros((n, 3)),
        q_master=q_m,
        q_slave=q_s,
        step_time_s=np.full(n - 1, 5e-5),
        prediction_snapshots=snaps,
    )


def _result(controllers=("dmc", "pid")) -> SimResult:
    rng = np.random.default_rng(0)
    t = np.arange(K + 1) * T
    runs = {}
    for c in controllers:
        runs[c] = _run(c, t, with_prediction=(c == "dmc"), lag=0.05 if c == "dmc" else 0.08, rng=rng)
    T_w_task = np.eye(4)
    T_w_task[:3, 3] = [0.6, -0.15, 0.65]
    cell = SimpleNamespace(master=FakeArm([0, 0, 0], 1.0), slave=FakeArm([1.2, -0.3, 0], -1.0), T_w_task=T_w_task)
    scenario = SimpleNamespace(name="synthetic", run=SimpleNamespace(transient_s=0.3, controllers=list(controllers)))
    return SimResult(
        scenario=scenario,
        runs=runs,
        metrics={},
        step_response=np.zeros((10, 3, 3)),
        unit_m=UNIT,
        period_s=T,
        cell=cell,
    )


@pytest.fixture(scope="module")
def result():
    return _result()


def _png_size(path: Path) -> tuple[int, int]:
    data = Path(path).read_bytes()
    assert data[:8] == PNG_MAGIC, f"{path} is not a PNG"
    assert data[12:16] == b"IHDR"
    w, h = struct.unpack(">II", data[16:24])
    return w, h


def _check_png(path: Path, min_w=400, min_h=300, max_side=4000) -> None:
    path = Path(path)
    assert path.is_file() and path.stat().st_size > 5_000
    w, h = _png_size(path)
    assert min_w <= w <= max_side and min_h <= h <= max_side, (w, h)


def test_write_figures_all(result, tmp_path):
    out = write_figures(result, tmp_path / "figs")
    assert set(out) == {"fig4_arms", "fig5_prediction", "fig6_dmc_vs_pid", "fig7_error", "fig8_limits"}
    names = {p.name for p in out.values()}
    assert names == {"fig4_arms.png", "fig5_prediction.png", "fig6_dmc_vs_pid.png", "fig7_error.png", "fig8_limits.png"}
    for p in out.values():
        assert p.parent == tmp_path / "figs"
        _check_png(p)


def test_figures_without_pid_or_cell(result, tmp_path):
    import dataclasses

    res = _result(controllers=("dmc",))
    p6 = fig6_dmc_vs_pid(res, tmp_path / "f6.png")
    # no cell: the arms are skipped, the end paths are still drawn
    p4 = fig4_arms(dataclasses.replace(res, cell=None), tmp_path / "a" / "f4.png", instants_s=[0.0, 0.6])
    for p, name in ((p4, "f4.png"), (p6, "f6.png")):
        assert isinstance(p, Path) and p.name == name
        _check_png(p)


def _expected_header(controllers):
    cols = ["t_s"]
    for c in controllers:
        for what in ("ref", "actual", "predicted", "command", "master"):
            cols += [f"{c}_{what}_{a}_m" for a in "xyz"]
        cols += [f"{c}_q_slave_{j}_rad" for j in range(1, 7)]
        cols += [f"{c}_q_master_{j}_rad" for j in range(1, 7)]
    return cols


def test_timeseries_round_trip(result, tmp_path):
    path = write_timeseries(result, tmp_path / "ts" / "timeseries.csv")
    assert Path(path).is_file()
    header = Path(path).read_text().splitlines()[0].split(",")
    assert header == _expected_header(["dmc", "pid"])
    data = read_timeseries(path)
    assert list(data) == header
    n = K + 1
    assert all(v.shape == (n,) for v in data.values())
    np.testing.assert_allclose(data["t_s"], result["dmc"].t_s, rtol=1e-8, atol=1e-15)
    for c, run in result.runs.items():
        for what, arr in (
            ("ref", run.reference),
            ("actual", run.actual),
            ("predicted", run.predicted),
            ("command", run.command),
            ("master", run.master_actual),
        ):
            got = np.column_stack([data[f"{c}_{what}_{a}_m"] for a in "xyz"])
            np.testing.assert_allclose(got, arr, rtol=1e-8, atol=0, equal_nan=True)
        for what, arr in (("q_slave", run.q_slave), ("q_master", run.q_master)):
            got = np.column_stack([data[f"{c}_{what}_{j}_rad"] for j in range(1, 7)])
            np.testing.assert_allclose(got, arr, rtol=1e-8, atol=0)
    # NaN predictions: the hole in DMC's, all of PID's
    assert np.isnan(data["dmc_predicted_x_m"][5]) and np.isfinite(data["dmc_predicted_x_m"][6])
    assert all(np.isnan(data[f"pid_predicted_{a}_m"]).all() for a in "xyz")
    # NaN is written as an empty cell, not as the text "nan"
    assert "nan" not in Path(path).read_text().lower()


# --------------------------------------------------------------------------- seams and pose runs


def _random_rotations(rng, n, max_angle_rad):
    from scipy.spatial.transform import Rotation

    axes = rng.standard_normal((n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    ang = rng.uniform(0.0, max_angle_rad, n)
    return Rotation.from_rotvec(axes * ang[:, None]).as_matrix()


def _seam_result(controllers=("qdmc:pose", "qdmc:position"), name="seam-line", samples=K) -> SimResult:
    """A seam-like result: arc length, torch orientations, pose and position runs (no simulation)."""
    import dataclasses

    from scipy.spatial.transform import Rotation

    from dualarm.coordination.frames import rotation_angle

    rng = np.random.default_rng(7)
    t = np.arange(samples + 1) * T
    R_task = Rotation.from_euler("xyz", [20.0, -35.0, 110.0], degrees=True).as_matrix()
    R_home = Rotation.from_euler("xyz", [170.0, 10.0, -60.0], degrees=True).as_matrix()
    runs = {}
    for c in controllers:
        r = _run(c, t, with_prediction=c.startswith("qdmc:pose"), lag=0.05, rng=rng)
        # noise on the position: a long noisy run as fig. 8 sees it
        r.actual = r.actual + 2e-5 * rng.standard_normal(r.actual.shape)
        R_des = _random_rotations(rng, len(t), 0.6) @ R_home
        R_act = _random_rotations(rng, len(t), 0.02) @ R_des
        runs[c] = dataclasses.replace(
            r,
            outputs="pose" if c.endswith("pose") else "position",
            R_actual=R_act,
            R_desired=R_des,
            orientation_error_rad=rotation_angle(R_act, R_des),
            q_slave_command=r.q_slave + 1e-4 * rng.standard_normal(r.q_slave.shape),
        )
    T_w_task = np.eye(4)
    T_w_task[:3, :3] = R_task
    T_w_task[:3, 3] = [0.6, -0.15, 0.65]
    s = 0.02 * t - 0.01 * (1 - np.exp(-t / 0.05)) * 0.05  # any increasing time law (m)
    cell = SimpleNamespace(
        master=FakeArm([0, 0, 0], 1.0), slave=FakeArm([1.2, -0.3, 0], -1.0), T_w_task=T_w_task, R_home=R_home, seam_s_m=s
    )
    scenario = SimpleNamespace(name=name, run=SimpleNamespace(transient_s=0.104721, controllers=list(controllers)))
    return SimResult(
        scenario=scenario, runs=runs, metrics={}, step_response=np.zeros((10, 3, 3)), unit_m=1e-3, period_s=T, cell=cell,
        transient_s=0.104721,
    )


@pytest.fixture(scope="module")
def seam_result():
    return _seam_result()


def test_timeseries_seam_columns(seam_result, tmp_path):
    """Arc length, torch-to-seam error, orientation error and both orientations; no ':' in any name."""
    from scipy.spatial.transform import Rotation

    res = seam_result
    path = write_timeseries(res, tmp_path / "timeseries.csv")
    header = Path(path).read_text().splitlines()[0].split(",")
    assert not any(":" in h for h in header), [h for h in header if ":" in h]
    assert header[:2] == ["t_s", "arc_length_mm"]
    data = read_timeseries(path)
    np.testing.assert_allclose(data["arc_length_mm"], res.cell.seam_s_m * 1e3, rtol=1e-8, atol=1e-12)
    R_task = res.cell.T_w_task[:3, :3]
    for c, pre in (("qdmc:pose", "qdmc_pose"), ("qdmc:position", "qdmc_position")):
        run = res[c]
        expected = ["seam_error_mm", "orientation_error_deg"] + [f"rot_{w}_{a}_deg" for w in ("desired", "actual") for a in "xyz"]
        for col in expected:
            assert f"{pre}_{col}" in data, col
        # torch-to-seam error: the distance of actual from desired, recomputed from the position columns
        ref = np.column_stack([data[f"{pre}_ref_{a}_m"] for a in "xyz"])
        act = np.column_stack([data[f"{pre}_actual_{a}_m"] for a in "xyz"])
        # (positions of ~0.1 m written with 9 digits: their difference is good to ~1e-9 m = 1e-6 mm)
        np.testing.assert_allclose(data[f"{pre}_seam_error_mm"], np.linalg.norm(ref - act, axis=1) * 1e3, rtol=0, atol=1e-6)
        np.testing.assert_allclose(data[f"{pre}_seam_error_mm"], np.linalg.norm(run.error, axis=1) * 1e3, rtol=1e-8, atol=1e-12)
        assert data[f"{pre}_seam_error_mm"].max() > 1.0  # the fake run lags by millimetres: not a column of zeros
        # the rotation vectors: scipy's, of R_task^T (R R_home^T) R_task, in degrees
        for what, Rs in (("desired", run.R_desired), ("actual", run.R_actual)):
            rv = np.column_stack([data[f"{pre}_rot_{what}_{a}_deg"] for a in "xyz"])
            want = Rotation.from_matrix(R_task.T @ Rs @ res.cell.R_home.T @ R_task).as_rotvec(degrees=True)
            np.testing.assert_allclose(rv, want, rtol=0, atol=1e-6)
        # the orientation error column is the angle between the two orientations the file gives
        Ra = Rotation.from_rotvec(np.column_stack([data[f"{pre}_rot_actual_{a}_deg"] for a in "xyz"]), degrees=True)
        Rd = Rotation.from_rotvec(np.column_stack([data[f"{pre}_rot_desired_{a}_deg"] for a in "xyz"]), degrees=True)
        np.testing.assert_allclose(data[f"{pre}_orientation_error_deg"], (Ra.inv() * Rd).magnitude() * 180 / np.pi, rtol=0, atol=1e-5)
        assert data[f"{pre}_orientation_error_deg"].max() > 0.5


def test_timeseries_paper_path_has_no_seam_columns(result, tmp_path):
    data = read_timeseries(write_timeseries(result, tmp_path / "ts.csv"))
    assert "arc_length_mm" not in data and not any(k.endswith("_seam_error_mm") for k in data)


def test_timeseries_pads_a_run_that_stopped_early(tmp_path):
    import dataclasses

    res = _result()
    m = 200
    short = res["pid"]
    cut = {f.name: getattr(short, f.name)[:m] for f in dataclasses.fields(short)
           if isinstance(getattr(short, f.name), np.ndarray) and len(getattr(short, f.name)) == K + 1}
    res.runs["pid"] = dataclasses.replace(short, **cut)
    data = read_timeseries(write_timeseries(res, tmp_path / "ts.csv"))
    assert len(data["t_s"]) == K + 1
    np.testing.assert_allclose(data["pid_actual_x_m"][:m], short.actual[:m, 0], rtol=1e-8)
    assert np.isnan(data["pid_actual_x_m"][m:]).all() and np.isfinite(data["dmc_actual_x_m"]).all()


def test_timeseries_refuses_clashing_names(tmp_path):
    res = _result(controllers=("dmc",))
    res.runs["dmc:x"], res.runs["dmc_x"] = res.runs["dmc"], res.runs["dmc"]
    with pytest.raises(ValueError, match="clashing"):
        write_timeseries(res, tmp_path / "ts.csv")


def test_real_seam_run_timeseries_matches_its_metrics(tmp_path):
    """A 10 mm seam: the error column's max is the metric; the arc length ends at the seam's length."""
    from scipy.spatial.transform import Rotation

    from dualarm import load_scenario, simulate

    sc = load_scenario("seam-line")
    sc = sc.model_copy(update={"path": sc.path.model_copy(update={"start_mm": [0.0, -5.0, 0.0], "end_mm": [0.0, 5.0, 0.0]})})
    res = simulate(sc, ["dmc:pose"])
    data = read_timeseries(write_timeseries(res, tmp_path / "ts.csv"))
    assert data["arc_length_mm"][0] == pytest.approx(0.0, abs=1e-9)
    assert data["arc_length_mm"][-1] == pytest.approx(10.0, abs=1e-6)
    assert np.all(np.diff(data["arc_length_mm"]) >= -1e-9)
    m = res.metrics["controllers"]["dmc:pose"]
    after = data["t_s"] >= res.metrics["transient_s"] - 1e-12
    after[0] = False
    e = data["dmc_pose_seam_error_mm"]
    assert e[after].max() == pytest.approx(m["relative_position_error_mm"]["max"], rel=1e-7)
    assert np.degrees(res["dmc:pose"].orientation_error_rad[after]).max() == pytest.approx(m["orientation_error_deg"]["max"], rel=1e-6)
    # the torch starts at home: zero rotation; the error column is the angle between the two orientations
    rv_a = np.column_stack([data[f"dmc_pose_rot_actual_{a}_deg"] for a in "xyz"])
    rv_d = np.column_stack([data[f"dmc_pose_rot_desired_{a}_deg"] for a in "xyz"])
    assert np.abs(rv_a[0]).max() < 1e-6
    ang = (Rotation.from_rotvec(rv_a, degrees=True).inv() * Rotation.from_rotvec(rv_d, degrees=True)).magnitude()
    np.testing.assert_allclose(np.degrees(ang), data["dmc_pose_orientation_error_deg"], rtol=0, atol=1e-5)


# --------------------------------------------------------------------------- figures: titles, legends, envelope


def test_envelope_keeps_the_max_exactly():
    from dualarm.report.figures import ENVELOPE_POINTS, envelope

    rng = np.random.default_rng(3)
    n = 31_417
    t = np.arange(n) * 1e-3
    y = np.abs(rng.standard_normal(n)) * (1 + np.sin(t))
    y[12_345] = 40.0  # a single spike
    te, ye, w = envelope(t, y)
    assert w == -(-n // ENVELOPE_POINTS) and len(ye) <= ENVELOPE_POINTS
    assert ye.max() == y.max() == 40.0
    # every point drawn is a sample of the signal, at its own time
    idx = np.searchsorted(t, te)
    np.testing.assert_array_equal(t[idx], te)
    np.testing.assert_array_equal(y[idx], ye)
    # and it is the largest of its block: nothing above the envelope
    for b in range(len(ye)):
        assert y[b * w : (b + 1) * w].max() == ye[b]
    # short signals come back unchanged; NaN is skipped
    t2, y2, w2 = envelope(t[:500], y[:500])
    assert w2 == 1 and np.array_equal(y2, y[:500])
    yn = y.copy()
    yn[: w * 3] = np.nan
    yn[1] = 1.5
    _, ye_n, _ = envelope(t, yn)
    assert ye_n[0] == 1.5 and np.isnan(ye_n[1]) and np.nanmax(ye_n) == 40.0
    with pytest.raises(ValueError, match="samples"):
        envelope(t[:10], y[:11])


def _texts(fig):
    out = [fig.get_suptitle()]
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is not None:
            out += [tx.get_text() for tx in leg.get_texts()]
    return out


def test_fig8_and_fig9_titles_and_envelope():
    from dualarm.report.figures import ENVELOPE_POINTS, draw_figure

    res = _seam_result(controllers=("dmc",), samples=12_000)
    f8 = draw_figure("fig8_limits", res)
    f9 = draw_figure("fig9_seam_error", res)
    assert f8.get_suptitle().startswith("Fig. 8 ")
    assert f9.get_suptitle().startswith("Fig. 9 ")
    assert f9.get_suptitle().lower().count("seam") == 1, f9.get_suptitle()
    assert "seam (weld)" in draw_figure("fig9_seam_error", _seam_result(controllers=("dmc",), name="weld")).get_suptitle()
    # fig. 8 on a long noisy run: a readable number of points that keeps the peak exactly
    run = res["dmc"]
    v = np.abs(np.diff(run.command[:-1], axis=0)).max(axis=1) / T
    line = f8.axes[0].lines[0]
    assert len(line.get_ydata()) <= ENVELOPE_POINTS
    assert np.max(line.get_ydata()) == max(v.max(), 1e-3)
    assert "max per" in line.get_label()
    e = np.linalg.norm(run.reference - run.actual, axis=1) * 1e3
    assert np.max(f9.axes[0].lines[0].get_ydata()) == e.max()


def test_legends_round_their_numbers(seam_result):
    import re

    from dualarm.report.figures import DRAW

    long_number = re.compile(r"\d\.\d{4,}|\d{5,}")
    for name, draw in DRAW.items():
        fig = draw(seam_result)
        for text in _texts(fig):
            assert not long_number.search(text), (name, text)
    # the transient end 0.104721 s appears as 0.105
    from dualarm.report.figures import draw_fig5_prediction

    assert any("0.105 s" in tx for tx in _texts(draw_fig5_prediction(seam_result)))


def test_fig6_shows_every_controller_and_the_orientation_of_pose_runs(seam_result, result):
    from dualarm.report.figures import draw_fig6_dmc_vs_pid

    fig = draw_fig6_dmc_vs_pid(seam_result)
    labels = [ln.get_label() for ln in fig.axes[0].lines]
    assert "QDMC:POSE" in labels and "QDMC:POSITION" in labels
    assert "QDMC:POSE vs QDMC:POSITION" in fig.get_suptitle()
    assert len(fig.axes) == 4  # x, y, z and the orientation error (mm units: no secondary axes)
    rot = {ln.get_label(): ln.get_ydata() for ln in fig.axes[3].lines}
    n = len(rot["QDMC:POSITION"])
    np.testing.assert_allclose(rot["QDMC:POSITION"], np.degrees(seam_result["qdmc:position"].orientation_error_rad[:n]))
    # the paper's pair keeps its title and its three panels
    f = draw_fig6_dmc_vs_pid(result)
    assert f.get_suptitle().startswith("Fig. 6  DMC vs PID") and len(f.axes) == 3


def test_fig7_zoom_and_mm_axis_only_where_they_add_something(seam_result, result):
    from dualarm.report.figures import draw_fig7_error

    def secondary(fig):
        return sum(len(ax.child_axes) for ax in fig.axes)

    steady = _seam_result(controllers=("dmc",))
    for r in steady.runs.values():  # an error that is the same after the start ramp as before it
        r.actual = r.reference + 1e-5 * np.random.default_rng(1).standard_normal(r.reference.shape)
    f = draw_fig7_error(steady)
    assert len(f.axes) == 3 and secondary(f) == 0
    # a seam with a large start transient: the zoom shows something, still no mm twin (mm already)
    f = draw_fig7_error(seam_result)
    assert len(f.axes) == 6 and secondary(f) == 0
    # the paper path: zoom with the band, and the mm axis beside paper units
    f = draw_fig7_error(result)
    assert len(f.axes) == 6 and secondary(f) == 3


def test_seam_summary_in_mm_without_settling_time(tmp_path):
    """The seam's table: mm columns only, no overshoot or settling time (a seam has no step); the paper's keeps them."""
    from rich.console import Console

    from dualarm import load_scenario, simulate
    from dualarm.report.summary import summary_table

    def text(metrics):
        con = Console(width=160, record=True, file=open(tmp_path / "null.txt", "w"))
        con.print(summary_table(metrics))
        return con.export_text()

    sc = load_scenario("seam-line")
    sc = sc.model_copy(update={"path": sc.path.model_copy(update={"start_mm": [0.0, -2.0, 0.0], "end_mm": [0.0, 2.0, 0.0]})})
    m = simulate(sc, ["dmc"]).metrics
    seam = text(m)
    assert [c.header for c in summary_table(m).columns] == ["ctrl", "axis", "RMS (mm)", "max (mm)"]
    assert "settle" not in seam and "overshoot" not in seam and "unit" not in seam
    rel = m["controllers"]["dmc"]["relative_position_error_mm"]["max"]
    assert f"{rel:.4f}" in seam  # the torch-to-seam max, in mm
    paper = load_scenario("paper")
    paper = paper.model_copy(update={"timing": paper.timing.model_copy(update={"samples": 400})})
    cols = [c.header for c in summary_table(simulate(paper, ["dmc"]).metrics).columns]
    assert "settle (s)" in cols and "max (mm)" in cols


def test_preset_descriptions_name_the_controllers_they_run():
    """What `dualarm presets` prints says which controllers the preset runs (and on pose or position)."""
    from dualarm import load_scenario
    from dualarm.task.scenario import parse_controller, preset_names

    for name in preset_names():
        sc = load_scenario(name)
        desc = sc.description
        words = desc.replace(",", " ").replace(";", " ").split()
        kinds = {parse_controller(c)[0] for c in sc.run.controllers}
        for kind in ("dmc", "qdmc", "pid"):
            assert (kind.upper() in words) == (kind in kinds), (name, kind, desc)
        outputs = {parse_controller(c)[1] or (sc.dmc.outputs if parse_controller(c)[0] != "pid" else "position")
                   for c in sc.run.controllers}
        if "pose" in outputs:
            assert "pose" in desc, (name, desc)
        if outputs == {"pose", "position"}:
            assert "position" in desc, (name, desc)
