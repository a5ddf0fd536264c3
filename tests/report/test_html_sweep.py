"""The HTML report of a sweep, without a browser: its plots against the table, the cells, the failed runs, escaping."""

from __future__ import annotations

import html
import json
import re
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest

from dualarm.cli import main
from dualarm.report.html_sweep import sweep_report_html


def _data(text: str) -> dict:
    blob = re.search(r'<script type="application/json" id="report-data">(.*?)</script>', text, re.DOTALL).group(1)
    return json.loads(blob)


def _rows(out):
    return pcsv.read_csv(out / "runs.csv").to_pydict()  # the CSV: read independently of the report's Parquet


def test_plots_are_the_table_s_percentiles(sweep_dir):
    text = (sweep_dir / "report.html").read_text(encoding="utf-8")
    plots = _data(text)["plots"]
    assert [p["id"] for p in plots] == ["fig-0", "fig-1", "fig-2"]  # one curve per grid axis, then the heatmap
    d = _rows(sweep_dir)
    ok = np.array(d["status"]) == "ok"
    ctrl = np.array(d["controller"])
    rms = np.array([np.nan if v is None else v for v in d["relative_position_error_mm.rms"]], dtype=float)
    for fig, axis in zip(plots[:2], ("sensor.latency_ms", "dmc.alpha")):
        assert fig["layout"]["xaxis"]["title"]["text"] == axis
        medians = {t["name"]: t for t in fig["data"] if t.get("name", "").endswith("(median)")}
        assert set(medians) == {"dmc (median)", "pid (median)", "no tracking (plan only) (median)"}
        col = np.array(d[axis], dtype=float)
        for c in ("dmc", "pid"):
            tr = medians[f"{c} (median)"]
            for j, x in enumerate(tr["x"]):
                v = rms[ok & (ctrl == c) & (col == x)]
                if v.size:
                    p5, p50, p95 = np.percentile(v, [5, 50, 95])
                    assert tr["y"][j] == pytest.approx(p50, rel=1e-12)
                    assert tr["customdata"][j] == pytest.approx([p5, p95], rel=1e-12)
                else:
                    assert tr["y"][j] is None  # every run of the value failed: a gap, not a zero
        bands = [t for t in fig["data"] if t.get("fill") == "tonexty"]
        assert len(bands) == 3  # p5-p95 bands: 2 runs a cell
    # the heatmap: a panel per controller and the no-tracking one, each cell the median of summary.json
    hm = plots[2]["data"]
    assert [t["type"] for t in hm] == ["heatmap"] * 3
    s = json.loads((sweep_dir / "summary.json").read_text())
    for panel, c in zip(hm[:2], ("dmc", "pid")):
        for e in (e for e in s["cells"] if e["controller"] == c):
            i = panel["y"].index(f'{e["values"]["dmc.alpha"]:g}')
            j = panel["x"].index(f'{e["values"]["sensor.latency_ms"]:g}')
            p50 = e["metrics"]["relative_position_error_mm.rms"]["p50"]
            assert panel["z"][i][j] == (None if p50 is None else pytest.approx(p50, rel=1e-12))
            assert panel["text"][i][j] == ("failed" if p50 is None else f"{p50:.3g}")


def test_cells_and_failed_runs_link_each_other(sweep_dir):
    text = (sweep_dir / "report.html").read_text(encoding="utf-8")
    d = _rows(sweep_dir)
    failed = [(r, c, e) for r, c, s, e in zip(d["run"], d["controller"], d["status"], d["error"]) if s != "ok"]
    assert [(r, c) for r, c, _ in failed] == [(0, "dmc"), (1, "dmc"), (4, "dmc"), (5, "dmc")]
    for r, _, e in failed:
        li = re.search(rf'<li id="fail-{r}-0"><a href="#cell-{r // 2}-0">run {r}</a>(.*?)</li>', text, re.DOTALL)
        assert li and html.escape(e, quote=True) in li.group(1)
    # a cell's failure count links to its first failed run; the cell rows exist for every cell and controller
    assert re.search(r'<tr id="cell-0-0"[^>]*>.*?<a href="#fail-0-0">2</a>', text)
    assert re.search(r'<tr id="cell-2-0"[^>]*>.*?<a href="#fail-4-0">2</a>', text)
    assert len(re.findall(r'<tr id="cell-\d-\d"', text)) == 8
    assert "<b>4 of 8 runs failed</b> (4 rows)" in text  # runs 0, 1, 4, 5: the DMC's rows only


def test_user_strings_escaped_in_page_and_plots(sweep_dir, tmp_path, evil_sweep_strings):
    """File name, description, [set] values, grid values, controller names and error messages: escaped everywhere."""
    d = tmp_path / "copy"
    shutil.copytree(sweep_dir, d)
    evil = '<img src=x onerror="alert(1)">'
    t = pq.read_table(d / "runs.parquet")
    err = [None if e is None else f"dmc: {evil}" for e in t["error"].to_pylist()]
    t = t.set_column(t.column_names.index("error"), "error", pa.array(err, type=pa.string()))
    pq.write_table(t, d / "runs.parquet")
    s = json.loads((d / "summary.json").read_text())
    s["grid"]["sensor.latency_ms"] = [evil, 20]  # as if a grid axis held strings
    s["cells"][0]["values"]["sensor.latency_ms"] = evil
    (d / "summary.json").write_text(json.dumps(s))
    text = sweep_report_html(d)
    for raw in (evil, *evil_sweep_strings):
        assert raw not in text, raw
        assert html.escape(raw, quote=True) in text, raw
    assert text.count(html.escape(f"dmc: {evil}", quote=True)) == 4  # the 4 failed rows' messages
    markup = re.sub(r"<script[^>]*>.*?</script>", "", text, flags=re.DOTALL)
    assert re.search(r"<[^>]*\sonerror\s*=", markup) is None
    assert len(re.findall(r"<script[^>]*>", text)) == 3  # data, plotly, the page's own
    assert "connect-src 'none'" in text


def test_report_command_and_a_monte_carlo_histogram(tmp_path, capsys):
    f = tmp_path / "mc.toml"
    f.write_text('scenario = "paper"\ncontrollers = ["dmc"]\nruns = 5\n[set]\n"timing.samples" = 200\n"run.transient_s" = 0.1\n'
                 '[random]\n"sensor.noise_std_mm" = { uniform = [0.0, 0.05] }\n', encoding="utf-8")
    out = tmp_path / "mc"
    assert main(["sweep", str(f), "--out", str(out), "--workers", "0", "--quiet", "--no-figures"]) == 0
    assert not (out / "report.html").exists()
    assert main(["report", str(out)]) == 0 and "report written to" in capsys.readouterr().out
    plots = _data((out / "report.html").read_text(encoding="utf-8"))["plots"]
    assert len(plots) == 1  # no grid: the histogram only
    d = _rows(out)
    for tr in plots[0]["data"]:
        counts = tr["y"][:-1]
        col = "no_tracking.rms_mm" if tr["name"].startswith("no tracking") else "relative_position_error_mm.rms"
        v = np.array(d[col], dtype=float)
        assert sum(counts) == 5 and tr["x"][0] <= v.min() and tr["x"][-1] >= v.max()
        assert tr["name"].endswith(f"median {np.median(v):.3g}, p95 {np.percentile(v, 95):.3g}")
    assert main(["report", str(out), "--video"]) == 2 and "a video shows one run" in capsys.readouterr().err
