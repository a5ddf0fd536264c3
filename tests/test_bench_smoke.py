"""The benchmark runs (a few steps only; speed is measured by `make bench`, never asserted here).

Works with or without the bench extras (cvxpy, osqp, do-mpc, casadi,
control): entries whose library is missing are skipped silently in smoke mode.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parents[1] / "bench"
BENCH = BENCH_DIR / "run.py"


def _mtimes():
    return {p.name: p.stat().st_mtime_ns for p in (BENCH_DIR / "results.json", BENCH_DIR / "RESULTS.md") if p.exists()}


def test_bench_smoke():
    before = _mtimes()
    out = subprocess.run([sys.executable, str(BENCH), "--smoke"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    for case in ("ours DMC.step", "ours QDMC.step", "textbook numpy DMC", "daqp.solve from scratch", "daqp.Model persistent"):
        assert case in out.stdout
    # the equivalence check ran, and the always-available peers agree with ours
    lines = out.stdout.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("Equivalence, unconstrained"))
    section = lines[start + 1 :]
    for peer in ("textbook numpy DMC", "daqp (no constraints)"):
        line = next(ln for ln in section if ln.strip().startswith(peer))
        diff = float(re.search(r"\d\.\d+e[-+]\d+", line).group())
        assert diff < 1e-6, line
    assert _mtimes() == before  # smoke writes nothing
