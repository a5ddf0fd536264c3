"""The run report in a real browser: Debian's Chromium, headless, driven by Playwright.

Skipped (one line in the summary, saying why) where /usr/bin/chromium or
Playwright is missing; `.ci/run` installs Chromium, so CI runs them.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--enable-unsafe-swiftshader", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]

if not Path(CHROMIUM).is_file() or shutil.which(CHROMIUM) is None:
    pytest.skip(f"BROWSER TESTS SKIPPED: {CHROMIUM} not found (apt-get install -y chromium; .ci/run does)",
                allow_module_level=True)
try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - a test extra
    pytest.skip("BROWSER TESTS SKIPPED: playwright is not installed (pip install -e '.[test]')", allow_module_level=True)


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def _open(browser, path: Path):
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    problems: list[str] = []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("request", lambda r: problems.append(f"request: {r.url}") if not r.url.startswith(("file:", "data:", "blob:")) else None)
    page.goto(path.as_uri())
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    return page, problems


def _wait_until(page, expr: str, timeout_s: float = 10.0) -> None:
    """Poll ``expr`` (page.wait_for_function would evaluate a string, which the report's CSP forbids)."""
    import time

    end = time.monotonic() + timeout_s
    while not page.evaluate(expr):
        if time.monotonic() > end:
            raise AssertionError(f"{expr} still false after {timeout_s} s")
        page.wait_for_timeout(50)


def _slave_xyz(page) -> np.ndarray:
    return np.array(page.evaluate("(() => { const d = document.getElementById('scene').data[1]; return [d.x, d.y, d.z]; })()"),
                    dtype=float)


def _cursors(page) -> list[float]:
    return page.evaluate("Array.from(document.querySelectorAll('div.plot[id^=plot-]')).map(d => d.layout.shapes[0].x0)")


def test_report_plays_scrubs_and_draws(browser, short_run_dir, tmp_path):
    page, problems = _open(browser, short_run_dir / "report.html")
    # the 3D cell is drawn with WebGL, every time plot is there
    assert page.evaluate("!!document.querySelector('#scene canvas') && !!document.createElement('canvas').getContext('webgl')")
    assert page.evaluate("document.querySelectorAll('div.plot[id^=plot-] .main-svg').length") >= 4
    assert page.evaluate("dualarmReport.time()") == 0.0
    xyz0 = _slave_xyz(page)

    # play: the animation's time and the slave arm's coordinates advance, the cursor follows.  At the slowest
    # speed, 1/100 of real time (40 s of playback for this 0.4 s run), so that on a loaded machine the pause's
    # click cannot arrive after the animation has ended (a click then would start it again from 0)
    page.select_option("#speed", "0.01")
    assert page.evaluate("document.getElementById('speed').value") == "0.01"
    page.click("#play")
    _wait_until(page, "dualarmReport.frame() >= 2", timeout_s=30.0)
    page.click("#play")  # pause
    t1, k1 = page.evaluate("dualarmReport.time()"), page.evaluate("dualarmReport.frame()")
    assert t1 > 0 and not page.evaluate("dualarmReport.playing()")
    assert np.abs(_slave_xyz(page) - xyz0).max() > 1e-4  # metres: the slave moved
    ft = page.evaluate("dualarmReport.frameTime()")
    assert _cursors(page) == pytest.approx([ft] * len(_cursors(page)))

    # the slider moves time, the arm and every plot's cursor
    n = page.evaluate("dualarmReport.frames")
    page.eval_on_selector("#slider", "(s, v) => { s.value = v; s.dispatchEvent(new Event('input')); }", str(n - 1))
    assert page.evaluate("dualarmReport.frame()") == n - 1
    t_end = page.evaluate("dualarmReport.endTime")
    assert t_end == pytest.approx(0.4, abs=1e-9)
    assert _cursors(page) == pytest.approx([t_end] * 4)
    assert page.text_content("#time").startswith("0.400 s")
    page.eval_on_selector("#slider", "(s, v) => { s.value = v; s.dispatchEvent(new Event('input')); }", str(n // 2))
    mid = page.evaluate("dualarmReport.frameTime()")
    assert 0.1 < mid < 0.3 and _cursors(page) == pytest.approx([mid] * 4)

    # an event's button jumps to its instant (the transient's end: 0.3 s)
    page.click("button[data-t='0.300000']")
    assert page.evaluate("dualarmReport.frameTime()") == pytest.approx(0.3, abs=0.005)
    assert _cursors(page)[0] == pytest.approx(0.3, abs=0.005)

    # a screenshot that is not blank: the whole view, and the 3D scene's own pixels
    shot = tmp_path / "report.png"
    page.screenshot(path=str(shot))
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    assert img.shape[:2] == (900, 1400) and img.std() > 25
    box = page.eval_on_selector("#scene", "d => { const r = d.getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; }")
    x, y, w, h = (int(v) for v in box)
    scene = img[y: y + h, x: x + w]
    red = (scene[..., 0] > 150) & (scene[..., 1] < 90) & (scene[..., 2] < 90)  # the slave arm's links
    assert scene.std() > 15 and red.sum() > 300
    assert problems == []


def test_hostile_strings_stay_text(browser, short_run_dir, evil_strings):
    """The <script> in the name and the <img onerror> in the description are shown as text; neither runs."""
    page, problems = _open(browser, short_run_dir / "report.html")
    name, desc = evil_strings
    assert page.evaluate("window.__pwned === undefined")
    assert page.text_content("header h1").endswith(name)
    assert page.text_content("header .desc") == desc
    assert page.title().startswith(name)
    assert page.evaluate("document.querySelectorAll('header img, header script').length") == 0
    assert problems == []


def test_sweep_report_draws_its_plots_and_links_failures(browser, sweep_dir, evil_sweep_strings, tmp_path):
    page, problems = _open(browser, sweep_dir / "report.html")
    name, desc, scenario_name = evil_sweep_strings
    assert page.evaluate("window.__pwned === undefined")
    assert page.text_content("header h1").endswith(name) and page.text_content("header .desc") == desc
    assert scenario_name in page.text_content("main")  # the [set] name, shown as text
    # two curves and a heatmap, each drawn: plotly's SVG with its traces, the heatmap's three panels as images
    assert page.evaluate("dualarmSweep.plots") == 3
    n_lines = page.evaluate("['fig-0', 'fig-1'].map(id => document.querySelectorAll('#' + id + ' .scatterlayer .trace').length)")
    assert n_lines == [9, 9]  # per controller and no tracking: band low, band high, median
    assert page.evaluate("document.querySelectorAll('#fig-2 .hm image').length") == 3
    assert page.evaluate("document.querySelectorAll('#fig-2 .hm image')[0].getAttribute('href').startsWith('data:image/png')")
    # a cell's failure count jumps to the first failed run's message
    page.click("#cell-0-0 a")
    assert page.evaluate("location.hash") == "#fail-0-0"
    assert "no IK solution" in page.text_content("#fail-0-0")
    assert page.evaluate("(() => { const r = document.getElementById('fail-0-0').getBoundingClientRect(); "
                         "return r.top >= 0 && r.bottom <= innerHeight; })()")
    page.evaluate("window.scrollTo(0, 0)")
    shot = tmp_path / "sweep.png"
    page.screenshot(path=str(shot))
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    assert img.shape[:2] == (900, 1400) and img.std() > 25
    box = page.eval_on_selector("#fig-0", "d => { const r = d.getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; }")
    x, y, w, h = (int(v) for v in box)
    fig = img[y: y + h, x: x + w]
    blue = (fig[..., 2] > 150) & (fig[..., 0] < 80) & (fig[..., 1] > 90) & (fig[..., 1] < 150)  # DMC's line (#1f77b4)
    orange = (fig[..., 0] > 220) & (fig[..., 1] > 100) & (fig[..., 1] < 150) & (fig[..., 2] < 60)  # PID's (#ff7f0e)
    assert blue.sum() > 100 and orange.sum() > 100
    assert problems == []


def test_faults_timeline_is_drawn_and_follows_the_slider(browser, faults_run_dir, tmp_path):
    page, problems = _open(browser, faults_run_dir / "report.html")
    # the timeline: fault windows and each run's hold and stop windows as filled shapes
    assert page.evaluate("document.querySelectorAll('#plot-faults .scatterlayer .trace').length") == 7
    assert page.evaluate("document.querySelectorAll('#plot-faults .scatterlayer path.js-fill').length") >= 6
    n = page.evaluate("dualarmReport.frames")
    page.eval_on_selector("#slider", "(s, v) => { s.value = v; s.dispatchEvent(new Event('input')); }", str(n // 2))
    mid = page.evaluate("dualarmReport.frameTime()")
    assert _cursors(page) == pytest.approx([mid] * 5)  # the timeline's cursor too
    page.eval_on_selector("#plot-faults", "d => d.scrollIntoView({block: 'center'})")
    shot = tmp_path / "faults.png"
    page.screenshot(path=str(shot))
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    box = page.eval_on_selector("#plot-faults", "d => { const r = d.getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; }")
    x, y, w, h = (int(v) for v in box)
    tl = img[y: y + h, x: x + w]
    amber = (tl[..., 0] > 230) & (tl[..., 1] > 190) & (tl[..., 1] < 225) & (tl[..., 2] < 150)  # hold (#f5c242 at 0.55)
    red = (tl[..., 0] > 220) & (tl[..., 1] < 150) & (tl[..., 2] < 150)  # protective stop (#e05050)
    blue = (tl[..., 2] > 180) & (tl[..., 0] < 160) & (tl[..., 1] < 180)  # fault windows (#4060c0)
    assert amber.sum() > 50 and red.sum() > 50 and blue.sum() > 50
    assert problems == []
