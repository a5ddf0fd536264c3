"""Regenerate tests/data/golden_paper_metrics.json: the `paper` preset's metrics, without timings.

Run from anywhere:  python tests/data/regenerate_golden.py
Only regenerate after a deliberate change of the results, and say so in the commit.
"""

from __future__ import annotations

import json
from pathlib import Path

from dualarm import load_scenario, simulate
from dualarm.report.metrics import without_timing


if __name__ == "__main__":
    m = without_timing(simulate(load_scenario("paper")).metrics)
    path = Path(__file__).with_name("golden_paper_metrics.json")
    path.write_text(json.dumps(m, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    print(f"wrote {path}")
