"""The unmodified ur_rtde client (RTDEReceiveInterface, RTDEControlInterface) against ``dualarm emulate-robot``.

Loopback only, bounded in time, the emulator torn down after.  ur_rtde holds
Python's lock while it waits, so the emulator runs in its own process (as
it would on its own machine).
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np

rtde_control = __import__("rtde_control")
rtde_receive = __import__("rtde_receive")


def test_ur_rtde_streams_servoj_to_the_emulator(ur_pair):
    from dualarm import load_scenario
    from dualarm.sim.cell import build_cell

    q_start = build_cell(load_scenario(ur_pair.scenario).with_overrides({"timing.period_s": 0.002})).q_slave_home
    ur_pair.ensure("slave")  # (the master, killed by the drive tests, is not restarted for this)
    host = ur_pair.slave_host
    recv = rtde_receive.RTDEReceiveInterface(host)
    ctrl = rtde_control.RTDEControlInterface(host)
    try:
        q0 = np.array(recv.getActualQ())
        # where the scenario's slave starts (exactly, on a fresh emulator; an earlier test may have driven it along the short seam)
        np.testing.assert_allclose(q0, q_start, atol=math.radians(5.0))
        assert ctrl.isProgramRunning()  # the uploaded control script "runs"
        target = q0 + np.radians([3.0, -2.0, 2.5, 1.0, -1.5, 2.0])
        ok = 0
        for i in range(500):  # 1 s at 500 Hz: a cosine ramp over 0.4 s, then the target held
            t0 = ctrl.initPeriod()
            s = min(1.0, i / 200)
            q = q0 + (0.5 - 0.5 * math.cos(math.pi * s)) * (target - q0)
            ok += bool(ctrl.servoJ(list(q), 0.5, 0.5, 0.002, 0.03, 300))
            ctrl.waitPeriod(t0)
        assert ok == 500
        q1 = np.array(recv.getActualQ())
        # the joints followed: an 8 Hz, 0.7-damped servo settles well within the 0.6 s the target was held
        np.testing.assert_allclose(q1, target, atol=math.radians(0.05))
        assert np.max(np.abs(q1 - q0)) > math.radians(2.9)
        assert recv.getTimestamp() > 0.9  # the controller's clock ran (s)
        assert ctrl.servoStop()
        ctrl.stopScript()
        assert not ctrl.isProgramRunning()
        assert recv.isConnected()
    finally:
        ctrl.disconnect()
        recv.disconnect()
    code, out = ur_pair.stop(host)  # a clean stop on SIGTERM, with its count of servoJ packages
    assert code == 0
    n = int(out.split("periods")[1].split(",")[1].split()[0])
    assert n >= 500, out  # every servoJ package arrived


def test_emulator_refuses_a_remote_address_without_allow_remote(ur_pair):
    emulators = ur_pair
    r = subprocess.run([sys.executable, "-m", "dualarm.cli", "emulate-robot", "--host", "192.0.2.1"], env=emulators.env(),
                       capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--host" in lines[0] and "--allow-remote" in lines[0], r.stderr
    r = subprocess.run([sys.executable, "-m", "dualarm.cli", "emulate-robot", "--host", "localhost"], env=emulators.env(),
                       capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2 and "not an IP address" in r.stderr
