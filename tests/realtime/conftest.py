"""Shared by the real-time tests: a pair of emulated UR5 (``dualarm emulate-robot``) in their own processes.

Loopback only: each test process takes loopback addresses of its own (ur_rtde
takes no port, so processes running at once must not share one).  The pair
starts where the multi-rate short-seam scenario starts (ur5-rtde-multirate: 2 ms controller, 1 ms plant, 50 Hz laser); a test that kills one asks the
pair for it again and it is restarted.  Torn down at the end of the session.
"""

from __future__ import annotations

import os
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "ur5-rtde-multirate.toml"


def env() -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT / "src") + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


def loopback(i: int) -> str:
    """Loopback address i of this process."""
    h = zlib.crc32(f"dualarm-{os.getpid()}".encode())
    return f"127.{10 + h % 200}.{(h >> 8) % 250}.{1 + i}"


class URPair:
    """Emulated master (``master_host``) and slave (``slave_host``) of :data:`SCENARIO`."""

    scenario = SCENARIO
    env = staticmethod(env)

    def __init__(self):
        self.master_host, self.slave_host = loopback(1), loopback(0)
        self.procs: dict[str, subprocess.Popen] = {}

    def _spawn(self, host: str, arm: str) -> None:
        self.procs[host] = subprocess.Popen(
            [sys.executable, "-m", "dualarm.cli", "emulate-robot", "--host", host, "--scenario", str(SCENARIO), "--arm", arm],
            env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def ensure(self, *arms: str) -> URPair:
        """The emulators of ``arms`` (default both) up: started at once, then each waited for (its ready line comes once its ports
        are bound).  A test that needs one arm asks for it alone: a start is ~10 s on a loaded machine (the toolbox's import)."""
        want = arms or ("master", "slave")
        todo = [(h, a) for h, a in ((self.master_host, "master"), (self.slave_host, "slave"))
                if a in want and (h not in self.procs or self.procs[h].poll() is not None)]
        for h, a in todo:
            self._spawn(h, a)
        for h, _ in todo:
            p = self.procs[h]
            line = p.stdout.readline()
            assert "emulated" in line, (line, p.poll(), p.stderr.read() if p.poll() is not None else "")
        return self

    def kill(self, host: str) -> None:
        """SIGKILL: the robot's connection is lost as with a cut cable or a dead controller."""
        self.procs[host].kill()

    def stop(self, host: str, timeout_s: float = 10.0) -> tuple[int, str]:
        """SIGTERM, then its exit code and what it printed."""
        p = self.procs.pop(host)
        p.terminate()
        out, _ = p.communicate(timeout=timeout_s)
        return p.returncode, out

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.terminate()
        for p in self.procs.values():
            try:
                p.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate(timeout=10)
        self.procs.clear()


@pytest.fixture(scope="session")
def ur_pair():
    pair = URPair()
    try:
        yield pair
    finally:
        pair.close()
