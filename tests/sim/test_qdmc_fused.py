"""QDMC in the fused loop, joint-speed limits included: equal to the stepwise loop; the move matrix; the deadline monitor."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.sim.cell import build_cell
from dualarm.sim.closed_loop import fusable, joint_move_matrix, make_controller

CONTROLLERS = ["qdmc:pose", "qdmc:position"]


@pytest.fixture(scope="module")
def both():
    sc = load_scenario("paper-orientation")
    return sc, {e: simulate(sc, CONTROLLERS, engine=e) for e in ("fused", "stepwise")}


def test_fused_qdmc_equals_stepwise(both):
    """Every recorded array to 1e-12 (m, rad), the predictions and snapshots too; the QP's path (iterations, solves) identical.

    Not bit for bit, unlike DMC and PID: the QP kernels are compiled with fastmath's reassociation and contraction
    (``control/_qp_factor._FM``), and whether LLVM inlines them into the fused loop depends on whether numba
    compiled them in the same process or loaded them from its cache, which moves the last bit (measured 7.8e-16
    with a warm cache, 0 on a fresh one).
    """
    _, res = both
    tol = {"rtol": 0.0, "atol": 1e-12}
    for c in CONTROLLERS:
        a, b = res["fused"].runs[c], res["stepwise"].runs[c]
        for f in ("actual", "command_full", "q_slave", "q_slave_command", "predicted", "orientation_error_rad"):
            np.testing.assert_allclose(getattr(a, f), getattr(b, f), err_msg=f"{c}: {f}", **tol)
        assert a.prediction_snapshots.keys() == b.prediction_snapshots.keys() and len(a.prediction_snapshots) == 20
        for k in a.prediction_snapshots:
            np.testing.assert_allclose(a.prediction_snapshots[k], b.prediction_snapshots[k], **tol)
        assert a.controller_stats == b.controller_stats
        st = a.controller_stats
        assert st["qp_solver"] == "dual" and st["qp_fallbacks"] == 0 and st["qp_solves"] == 2000
        it = st["qp_iterations"]
        assert sum(it["histogram"].values()) == 2000 and it["max"] >= it["max_after_first"] >= it["p99"] >= it["median"] >= 1


def test_joint_limits_hold_and_bind(both):
    """The joint-speed limit (0.9 x 3 rad/s) is never exceeded, and it binds: the QP takes more than one iteration at times."""
    _, res = both
    m = res["fused"].metrics["controllers"]
    for c in CONTROLLERS:
        assert m[c]["limits"]["joint_speed_violations"] == 0, c
        assert m[c]["limits"]["speed_violations"] == 0, c
        assert m[c]["limits"]["qp_iterations"]["max_after_first"] > 1


def test_deadline_monitor(both):
    """over_period_fraction is the share of steps longer than timing.period_s, for every controller."""
    sc, res = both
    r = res["stepwise"]
    for c, run in r.runs.items():
        frac = r.metrics["controllers"][c]["step_time_us"]["over_period_fraction"]
        assert frac == pytest.approx(float(np.mean(run.step_time_s > sc.timing.period_s)), abs=0)
        assert r.metrics["controllers"][c]["step_time_us"]["max_after_first"] == pytest.approx(run.step_time_s[1:].max() * 1e6)


def test_move_matrix_kernel_against_numpy():
    """J(q)^-1 B from the compiled elimination against the toolbox's Jacobian and LAPACK, at postures along a path."""
    cell = build_cell(load_scenario("paper-orientation"))
    Rt = cell.T_w_task[:3, :3]
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = np.asarray(cell.q_slave_home) + rng.uniform(-0.3, 0.3, 6)
        for ny in (3, 6):
            B = np.zeros((6, ny))
            B[:3, :3] = Rt
            if ny == 6:
                B[3:, 3:] = Rt
            ref = np.linalg.solve(cell.slave.jacobian(q), B)
            np.testing.assert_allclose(joint_move_matrix(cell, q, ny), ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_qdmc_is_fusable():
    sc = load_scenario("paper-orientation")
    cell = build_cell(sc)
    a = np.zeros((300, 3, 3))
    for i in range(3):
        a[:, i, i] = 1 - np.exp(-np.arange(1, 301) / 30)
    q = make_controller("qdmc:position", cell, a)
    assert q.solver == "dual" and q._G is not None and fusable(q)
