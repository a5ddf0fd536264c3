"""Every file in sweeps/ is validated whole and runs (reduced: its first run, with --max-runs 1)."""

from __future__ import annotations

from pathlib import Path

import pytest

from dualarm.cli import main
from dualarm.study import load_sweep

SWEEPS = sorted((Path(__file__).resolve().parents[2] / "sweeps").glob("*.toml"))


def test_the_issue_s_three_sweeps_are_there():
    assert {p.stem for p in SWEEPS} >= {"latency", "vibration", "calibration"}


@pytest.mark.parametrize("path", SWEEPS, ids=[p.stem for p in SWEEPS])
def test_sweep_file_runs(path, tmp_path, capsys):
    spec = load_sweep(path)
    out = tmp_path / path.stem
    rc = main(["sweep", str(path), "--out", str(out), "--workers", "0", "--max-runs", "1", "--quiet"])
    text = capsys.readouterr()
    assert rc == 0, text.err
    assert f"1 of {spec.n_runs} runs" in text.out
    import pyarrow.parquet as pq

    t = pq.read_table(out / "runs.parquet")
    assert t.num_rows == len(spec.controllers) and t["status"].to_pylist() == ["ok"] * len(spec.controllers)
    assert all(v is not None for v in t["relative_position_error_mm.max"].to_pylist())
