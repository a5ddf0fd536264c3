"""The HTML report and the video, without a browser: escaping, decimation, coordinates, CLI, video frames."""

from __future__ import annotations

import html
import json
import re
import shutil

import numpy as np
import pytest

from dualarm.cli import main
from dualarm.report.html import PLOTLY_JS_VERSION, json_script, plotly_bundle, run_report_html, write_report
from dualarm.report.html_data import animation_indices, build_cell_of, envelope, read_run_dir, scene_data


def _report(d) -> str:
    return (d / "report.html").read_text(encoding="utf-8")


def test_run_report_written_by_run_and_user_strings_escaped(short_run_dir, evil_strings):
    text = _report(short_run_dir)
    assert (short_run_dir / ".dualarm-result").is_file()  # written inside the result, before the move
    # the hostile name and description are there, escaped, and nowhere raw
    for s in evil_strings:
        assert s not in text
        assert html.escape(s, quote=True) in text
    markup = re.sub(r"<script[^>]*>.*?</script>", "", text, flags=re.S)  # the page without its scripts
    assert re.search(r"<[^>]*\sonerror\s*=", markup) is None  # no element carries a handler
    # the only scripts are the page's own three (data, plotly, the page's script), each with the page's nonce
    tags = re.findall(r"<script[^>]*>", text)
    assert len(tags) == 3, tags
    nonce = re.search(r"'nonce-([^']+)'", text).group(1)
    assert tags[0] == '<script type="application/json" id="report-data">'
    assert all(f'nonce="{nonce}"' in t for t in tags[1:])
    assert "connect-src 'none'" in text  # nothing leaves the page: it works offline


def test_messages_in_metrics_are_escaped(short_run_dir, tmp_path):
    """A warning, the run's error and a controller's failure (all from metrics.json) reach the page escaped."""
    d = tmp_path / "run"
    shutil.copytree(short_run_dir, d)
    m = json.loads((d / "metrics.json").read_text())
    evil = '<img src=x onerror="alert(1)">'
    m["warnings"] = [f"laser: {evil}"]
    m["status"], m["error"] = "failed", f"dmc: {evil}"
    m["controllers"]["dmc"]["failure"] = {"error": f"dmc: {evil}", "time_s": 0.2, "sample": 200}
    (d / "metrics.json").write_text(json.dumps(m))
    text = run_report_html(d)
    assert evil not in text
    assert text.count("&lt;img src=x onerror=&quot;alert(1)&quot;&gt;") == 3  # the warning, the banner, the event
    assert "The run failed." in text and 'data-t="0.200000"' in text
    # faults and supervisor transitions from events.json are listed at their instants, escaped
    (d / "events.json").write_text(json.dumps([{"t_s": 0.125, "kind": "fault start", "detail": evil, "controller": "dmc"}]))
    text = run_report_html(d)
    assert 'data-t="0.125000"' in text and "dmc: fault start (&lt;img src=x onerror=&quot;alert(1)&quot;&gt;)" in text


def test_json_script_cannot_close_its_element():
    obj = {"a": "</script><script>alert(1)</script>", "b": "<!-- \u2028 \u2029 &amp;", "c": [1.5, None]}
    text = json_script(obj)
    assert "<" not in text and ">" not in text and "&" not in text and "\u2028" not in text
    assert json.loads(text) == obj


def test_inlined_bundle_is_the_pinned_plotly_version():
    """The partial bundle is the same plotly.js as the pinned plotly package's full one, and a third of its size."""
    from plotly.offline import get_plotlyjs, get_plotlyjs_version

    js = plotly_bundle("gl3d")
    assert get_plotlyjs_version() == PLOTLY_JS_VERSION
    assert f"v{PLOTLY_JS_VERSION}" in js[:200] and "gl3d" in js[:200]
    assert f"v{PLOTLY_JS_VERSION}" in plotly_bundle("cartesian")[:200]
    assert len(js) < 0.45 * len(get_plotlyjs())


def test_animation_frames_per_simulated_second():
    t = np.arange(10001) * 1e-3  # 10 s at 1 kHz
    idx = animation_indices(t)
    assert idx[0] == 0 and idx[-1] == 10000 and np.all(np.diff(idx) > 0)
    rate = (len(idx) - 1) / 10.0
    assert 30 <= rate <= 60
    long = animation_indices(np.arange(2_000_001) * 1e-3)  # 2000 s: capped
    assert len(long) == 3000 and long[-1] == 2_000_000
    assert len(animation_indices(np.arange(5) * 1e-3)) == 2  # a run shorter than a frame: first and last


def test_envelope_keeps_every_peak():
    rng = np.random.default_rng(3)
    y = rng.normal(size=100_000)
    y[[123, 45_678, 99_999]] = [40.0, -35.0, 22.0]
    y[50_000:50_500] = np.nan
    idx = envelope(y, 2000)
    assert len(idx) <= 2000 and np.all(np.diff(idx) > 0)
    assert {123, 45_678, 99_999} <= set(idx.tolist())
    # every bucket's max and min survive: the envelope's extremes per bucket equal the data's
    edges = np.linspace(0, len(y), 1001).astype(int)
    kept = np.zeros(len(y), bool)
    kept[idx] = True
    for a, b in zip(edges[:-1], edges[1:]):
        seg = y[a:b]
        if np.isfinite(seg).any():
            assert np.nanmax(seg) == np.nanmax(y[a:b][kept[a:b]])
            assert np.nanmin(seg) == np.nanmin(y[a:b][kept[a:b]])
    assert np.array_equal(envelope(y[:500], 2000), np.arange(500))


def test_arms_rebuilt_from_scenario_put_the_torch_where_the_run_recorded_it(short_run_dir):
    """The torch tip of every frame (FK of the recorded joints, arms rebuilt from scenario.json)
    is the recorded slave-tool position (task frame in the CSV) taken to the world."""
    run = read_run_dir(short_run_dir)
    cell = build_cell_of(run)
    frames = animation_indices(run.t)
    sc = scene_data(run, cell, frames)
    for name in ("dmc", "pid"):
        tip = np.asarray(sc["runs"][name]["torch"], dtype=float)[:, 3:]
        act = run.vector(name, "actual")[frames]
        np.testing.assert_allclose(tip, cell.task_to_world(act), atol=2e-5)  # 1e-5 m rounding + CSV's 9 digits
        slave = np.asarray(sc["runs"][name]["slave"], dtype=float).reshape(len(frames), -1, 3)
        np.testing.assert_allclose(slave[:, -1], tip, atol=2e-5)  # the slave's last link point is the torch
        assert np.ptp(slave[:, -1], axis=0).max() > 0.05  # the arm moves (the paper's 80 mm steps)
    box = np.asarray(sc["boxes"]["cell"])
    assert np.allclose(np.diff(box, axis=1), np.diff(box, axis=1)[0])  # a cube: equal scales


def test_report_command_and_its_refusals(short_run_dir, tmp_path, capsys):
    d = tmp_path / "run"
    shutil.copytree(short_run_dir, d)
    (d / "report.html").unlink()
    assert main(["report", str(d)]) == 0
    assert (d / "report.html").stat().st_size > 1_000_000
    assert f"report written to {d / 'report.html'}" in capsys.readouterr().out
    # a directory dualarm did not write: refused, nothing written
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("x")
    assert main(["report", str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not a dualarm result directory" in err
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]
    (d / "timeseries.csv").unlink()
    assert main(["report", str(d)]) == 2
    assert "timeseries.csv: missing" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "absent")]) == 2


def test_video_frames_are_1280x720_and_show_the_arms(short_run_dir, tmp_path):
    import imageio_ffmpeg

    from dualarm.report.video import write_video

    d = tmp_path / "run"
    shutil.copytree(short_run_dir, d)
    path = write_video(d, max_frames=6)
    assert path == d / "arms.mp4" and path.stat().st_size > 10_000
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert tuple(meta["size"]) == (1280, 720)
    frames = [np.frombuffer(f, np.uint8).reshape(720, 1280, 3) for f in reader]
    assert len(frames) == 6
    first, last = frames[0].astype(float), frames[-1].astype(float)
    assert first.std() > 20  # not blank: arms, axes, text on white
    # the arms' colours are there (master blue, slave red)
    blue = (first[..., 2] > 120) & (first[..., 0] < 80)
    red = (first[..., 0] > 150) & (first[..., 1] < 90) & (first[..., 2] < 90)
    assert blue.sum() > 500 and red.sum() > 500
    assert np.abs(last - first).mean() > 0.05  # something moved (arms, clock, cursor)
    assert not list(d.glob(".arms.mp4*"))  # the temporary file is gone
    with pytest.raises(Exception, match="not in this run"):
        write_video(d, controller="qdmc", max_frames=2)


def test_report_of_a_seam_run_has_the_seam_error(tmp_path):
    """A seam's report draws the seam and the torch-to-seam error (from the CSV's _seam_error_mm)."""
    toml = tmp_path / "s.toml"
    toml.write_text('extends = "seam-line"\n[path]\nend_mm = [0.0, -90.0, 0.0]\n', encoding="utf-8")
    out = tmp_path / "seam"
    assert main(["run", str(toml), "--out", str(out), "--no-figures", "--quiet"]) == 0
    path = write_report(out)
    text = path.read_text(encoding="utf-8")
    data = json.loads(re.search(r'id="report-data">(.*?)</script>', text, re.S).group(1))
    assert data["scene"]["plan_label"] == "seam"
    ids = [p["id"] for p in data["plots"]]
    assert "plot-error" in ids
    err = next(p for p in data["plots"] if p["id"] == "plot-error")
    ys = np.array(data["series"][err["data"][0]["y"]], dtype=float)
    run = read_run_dir(out)
    np.testing.assert_allclose(ys, np.round(run.column("dmc", "seam_error_mm"), 5))
    assert "Torch-to-seam error" in text and "10 mm long" in text
