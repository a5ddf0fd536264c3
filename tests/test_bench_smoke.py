"""The benchmark runs (a few steps only; speed is measured by `make bench`, never asserted here)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "bench" / "run.py"


def test_bench_smoke():
    out = subprocess.run([sys.executable, str(BENCH), "--smoke"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    for case in ("DMC.step", "QDMC.step", "PID.step"):
        assert case in out.stdout
