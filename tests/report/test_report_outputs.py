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
