"""The preset seam-line-faults (6D DMC) against its golden file and the targets of README "Faults and the safety supervisor"."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm import load_scenario, simulate
from dualarm.coordination.supervisor import PROTECTIVE_STOP


@pytest.fixture(scope="module")
def faults_run():
    return simulate(load_scenario("seam-line-faults"))


def test_seam_line_faults_matches_its_golden_file(check_golden, faults_run):
    check_golden("seam-line-faults", faults_run)


def _fault(metrics, kind, start_s):
    return next(f for f in metrics["controllers"]["dmc"]["supervisor"]["faults"] if f["kind"] == kind and f["start_s"] == start_s)


def test_targets(faults_run):
    m = faults_run.metrics
    run = faults_run["dmc"]
    sc = faults_run.scenario
    T = sc.timing.period_s
    st = run.supervisor_state
    # a 200 ms blackout: no protective stop, worst error <= 0.3 mm, recovery <= 100 ms
    b = _fault(m, "blackout", 1.0)
    assert PROTECTIVE_STOP not in st[int(1.0 / T):int(1.4 / T)]
    assert b["worst_error_mm"] <= 0.3 and b["recovery_s"] <= 0.1
    # 20 % outliers of 5 mm for 1 s: worst error <= 0.2 mm
    assert _fault(m, "outliers", 3.5)["worst_error_mm"] <= 0.2
    # a 2 mm slip: back within 0.05 mm in <= 150 ms, overshoot <= 10 %
    j = _fault(m, "master_jump", 6.0)
    assert j["recovery_s"] <= 0.15 and j["overshoot_fraction"] <= 0.1
    # a 1 s blackout: protective stop within 10 ms of max_data_age_ms, at rest as fast as the limits allow, no limit exceeded
    k0 = int(np.flatnonzero(st == PROTECTIVE_STOP)[0])
    assert abs(k0 * T - (7.0 + sc.supervisor.max_data_age_ms * 1e-3)) <= 0.010
    qd = np.diff(run.q_slave, axis=0) / T
    amax = sc.servo.max_acceleration_rad_s2
    rest = int(np.flatnonzero(np.all(qd[k0:] == 0.0, axis=1))[0])
    assert rest * T <= np.abs(qd[k0 - 1]).max() / amax + T
    lo, hi = faults_run.cell.slave.qlim
    qc = run.q_slave_command
    assert np.isfinite(qc).all() and np.all(qc >= lo) and np.all(qc <= hi)
    # the master stops: the torch-to-seam error stays <= 0.2 mm while both come to rest
    assert _fault(m, "master_stop", 9.3)["worst_error_mm"] <= 0.2
    assert m["controllers"]["dmc"]["supervisor"]["protective_stops"] == 1
