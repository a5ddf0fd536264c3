"""Faults and the supervisor's states in a run's report: windows from scenario.json and metrics.json, the timeline plot, the shading."""

from __future__ import annotations

import json
import re

import pytest

from dualarm.report.html_data import read_run_dir
from dualarm.report.html_faults import STATE_COLOURS, fault_windows, state_windows


def _plots(d) -> dict:
    text = (d / "report.html").read_text(encoding="utf-8")
    data = json.loads(re.search(r'id="report-data">(.*?)</script>', text, re.DOTALL).group(1))
    return data, {p["id"]: p for p in data["plots"]}


def test_windows_are_the_recorded_transitions_and_the_faults(faults_run_dir):
    run = read_run_dir(faults_run_dir)
    t_end = float(run.t[-1])
    assert fault_windows(run.scenario, t_end) == [{"kind": "blackout", "start": 0.12, "end": pytest.approx(0.22)},
                                                 {"kind": "master_jump", "start": 0.3, "end": 0.3}]
    for name in ("dmc", "pid"):
        tr = run.metrics["controllers"][name]["supervisor"]["transitions"]
        assert [(x["from"], x["to"]) for x in tr] == [("tracking", "hold"), ("hold", "protective_stop"),
                                                     ("protective_stop", "tracking")]
        assert 0.12 < tr[0]["t_s"] < tr[1]["t_s"] < 0.22 < tr[2]["t_s"] < 0.3  # the stop ends after the data is back
        assert state_windows(run.metrics, name, t_end) == [
            {"state": "hold", "start": tr[0]["t_s"], "end": tr[1]["t_s"]},
            {"state": "protective_stop", "start": tr[1]["t_s"], "end": tr[2]["t_s"]},
        ]


def test_timeline_plot_and_error_shading(faults_run_dir):
    data, plots = _plots(faults_run_dir)
    assert list(plots) == ["plot-position", "plot-error", "plot-faults", "plot-orientation", "plot-limits"]
    S, p = data["series"], plots["plot-faults"]
    run = read_run_dir(faults_run_dir)
    t_end = float(run.t[-1])
    boxes = {}
    for tr in p["data"]:
        if tr.get("fill") == "toself":
            xs = [x for x in S[tr["x"]] if x is not None]
            boxes.setdefault((tr["name"], tr["text"]), []).append(sorted(set(xs)))
    hold = {n: state_windows(run.metrics, n, t_end)[0] for n in ("dmc", "pid")}
    stop = {n: state_windows(run.metrics, n, t_end)[1] for n in ("dmc", "pid")}
    assert boxes[("fault window", "blackout, 0.12-0.22 s")] == [[0.12, pytest.approx(0.22)]]
    w = boxes[("fault window", "master jump, 0.3 s")][0]  # an instant, drawn 0.3 % of the run wide around it
    assert w == pytest.approx([0.3 - 0.0015 * t_end, 0.3 + 0.0015 * t_end])
    for n in ("dmc", "pid"):
        assert boxes[("hold", f"{n}: hold")] == [[hold[n]["start"], hold[n]["end"]]]
        assert boxes[("protective stop", f"{n}: protective stop")] == [[stop[n]["start"], stop[n]["end"]]]
    assert p["layout"]["yaxis"]["ticktext"] == ["pid supervisor", "dmc supervisor", "faults"]
    assert p["layout"]["shapes"][0]["name"] == "cursor"  # the cursor follows the animation here too
    # the error plot: the first supervised run's states behind, the fault windows along the top, the slip as a line
    shapes = plots["plot-error"]["layout"]["shapes"]
    amber = [s for s in shapes if s.get("fillcolor", "").startswith("rgba(245, 194, 66")]
    red = [s for s in shapes if s.get("fillcolor", "").startswith("rgba(224, 80, 80")]
    assert [(s["x0"], s["x1"]) for s in amber] == [(hold["dmc"]["start"], hold["dmc"]["end"])]
    assert [(s["x0"], s["x1"]) for s in red] == [(stop["dmc"]["start"], stop["dmc"]["end"])]
    assert any(s["type"] == "rect" and s["x0"] == 0.12 and s["y0"] == 0.94 for s in shapes)
    assert any(s["type"] == "line" and s["x0"] == s["x1"] == 0.3 for s in shapes)
    assert set(STATE_COLOURS) == {"hold", "protective_stop"}


def test_windows_closed_forms():
    sc = {"faults": [{"kind": "master_stop", "start_s": 1.0}, {"kind": "freeze", "start_s": 1.5, "duration_s": 9.0},
                     {"kind": "nan", "start_s": 5.0, "duration_s": 0.1}]}
    assert fault_windows(sc, 2.0) == [{"kind": "master_stop", "start": 1.0, "end": 2.0},
                                      {"kind": "freeze", "start": 1.5, "end": 2.0}]  # cut at the end; the nan never began
    m = {"controllers": {
        "a": {"supervisor": {"transitions": [{"t_s": 0.5, "from": "tracking", "to": "protective_stop"}]}},
        "b": {"supervisor": {"transitions": []}},
        "c": {},
    }}
    assert state_windows(m, "a", 2.0) == [{"state": "protective_stop", "start": 0.5, "end": 2.0}]  # stopped to the end
    assert state_windows(m, "b", 2.0) == [] and state_windows(m, "c", 2.0) is None
