"""The interactive HTML report of a run (and of a sweep): one self-contained file, offline, no server.

``write_report(DIR)`` writes ``DIR/report.html`` for a run directory, or for a
sweep directory (:mod:`dualarm.report.html_sweep`).  The page carries
plotly's JavaScript inline (the partial bundle that holds what the page
draws: ``gl3d`` for a run's 3D cell and time plots, ``cartesian`` for a
sweep's heatmaps and histograms; about a third of the full bundle each), its
own script and style, and its data as JSON.

Safety: every string that comes from a user (scenario name, description,
file names, error and warning messages) is escaped with :func:`html.escape`
where it enters the page, the data JSON is made safe to sit inside a
``<script>`` element (``<``, ``>`` and ``&`` as ``\\u`` escapes), and a
Content-Security-Policy lets only the page's own scripts run (a nonce) and
no request leave the page, so a scenario cannot inject script or markup into
a report that someone else opens.
"""

from __future__ import annotations

import html
import json
import os
import secrets
import tempfile
from pathlib import Path

import numpy as np

from dualarm.errors import ConfigError

ASSETS = Path(__file__).with_name("html_assets")
#: plotly.js version of the inlined partial bundles (the same as the pinned plotly package's full bundle)
PLOTLY_JS_VERSION = "4.1.1"
BUNDLES = {"gl3d": "plotly-gl3d.min.js", "cartesian": "plotly-cartesian.min.js"}
REPORT_FILE = "report.html"


def esc(value) -> str:
    """HTML-escaped text of ``value`` (quotes too: safe in text and in attribute values)."""
    return html.escape(str(value), quote=True)


def json_script(obj) -> str:
    """JSON that can sit inside ``<script type="application/json">``: no ``</script>``, no ``<!--``, no U+2028."""
    text = json.dumps(obj, separators=(",", ":"), allow_nan=False)
    return (text.replace("&", "\\u0026").replace("<", "\\u003c").replace(">", "\\u003e")
            .replace("\u2028", "\\u2028").replace("\u2029", "\\u2029"))


def plotly_bundle(kind: str) -> str:
    """The minified plotly.js partial bundle ``kind`` (``gl3d`` or ``cartesian``); the full one if it is absent."""
    p = ASSETS / BUNDLES[kind]
    if p.is_file():
        return p.read_text(encoding="utf-8")
    from plotly.offline import get_plotlyjs  # the pinned package's full bundle (three times larger)

    return get_plotlyjs()


def _asset(name: str) -> str:
    return (ASSETS / name).read_text(encoding="utf-8")


def page(title: str, header: str, body: str, data, script: str, bundle: str) -> str:
    """A whole report page: ``title`` is escaped here; ``header`` and ``body`` are HTML already escaped."""
    js = plotly_bundle(bundle)
    for code in (js, script):
        if "</script" in code.lower():
            raise ValueError("an inlined script contains '</script': it would end its element early")
    nonce = secrets.token_urlsafe(16)
    csp = (f"default-src 'none'; script-src 'nonce-{nonce}'; style-src 'unsafe-inline'; "
           "img-src data: blob:; font-src data:; worker-src blob:; connect-src 'none'; base-uri 'none'; form-action 'none'")
    return "\n".join([
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        f'<meta http-equiv="Content-Security-Policy" content="{csp}">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{esc(title)}</title>",
        f"<style>{_asset('report.css')}</style>",
        "</head>",
        "<body>",
        header,
        body,
        f'<script type="application/json" id="report-data">{json_script(data)}</script>',
        f'<script nonce="{nonce}">{js}</script>',
        f'<script nonce="{nonce}">{script}</script>',
        "</body>",
        "</html>",
        "",
    ])


def rich_table_html(table) -> str:
    """A :class:`rich.table.Table` (the CLI's summary) as an HTML table, every cell escaped."""
    cols = table.columns
    cells = [list(c.cells) for c in cols]
    nrows = max((len(c) for c in cells), default=0)
    sections = {i for i, r in enumerate(table.rows) if r.end_section}
    out = []
    if table.title:
        out.append(f'<p class="caption">{esc(table.title)}</p>')
    out.append("<table><thead><tr>")
    for c in cols:
        cls = ' class="num"' if c.justify == "right" else ""
        out.append(f"<th{cls}>{esc(c.header)}</th>")
    out.append("</tr></thead><tbody>")
    for i in range(nrows):
        cls = ' class="section"' if i - 1 in sections else ""
        out.append(f"<tr{cls}>")
        for c, col in zip(cells, cols):
            v = c[i] if i < len(c) else ""
            num = ' class="num"' if col.justify == "right" else ""
            out.append(f"<td{num}>{esc(v)}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _kv(rows) -> str:
    return '<table class="kv">' + "".join(f"<tr><td>{esc(k)}</td><td>{esc(v)}</td></tr>" for k, v in rows) + "</table>"


def _status_html(metrics: dict) -> str:
    warnings = [w for w in metrics.get("warnings", []) if isinstance(w, str)]
    parts = []
    if metrics.get("status") == "failed":
        parts.append(f'<div class="banner failed"><b>The run failed.</b> {esc(metrics.get("error", ""))}</div>')
    elif warnings:
        parts.append(f'<div class="banner warn"><b>{len(warnings)} warning(s)</b>: see below.</div>')
    else:
        parts.append('<div class="banner ok">The run completed with no warning.</div>')
    return "".join(parts)


def _events_html(evs) -> str:
    if not evs:
        return '<p class="note">No timed events.</p>'
    items = "".join(
        f'<li class="{esc(e["kind"])}"><button type="button" data-t="{e["t"]:.6f}" title="show this instant">'
        f't = {e["t"]:.3f} s</button><span>{esc(e["text"])}</span></li>'
        for e in evs
    )
    return f'<ul class="events">{items}</ul>'


def run_report_html(path, cell=None) -> str:
    """The HTML text of the report of the run directory ``path``.

    ``cell``: the run's :class:`~dualarm.sim.cell.Cell` where the caller has it
    (``dualarm run --report``); else it is rebuilt from ``scenario.json``.
    """
    from dualarm.report.html_data import animation_indices, build_cell_of, read_run_dir, scene_data
    from dualarm.report.html_plots import claims_rows, events, settings_rows, time_plots
    from dualarm.report.summary import summary_table

    run = read_run_dir(path)
    m, sc = run.metrics, run.scenario
    cell = build_cell_of(run) if cell is None else cell
    frames = animation_indices(run.t)
    scene = scene_data(run, cell, frames)
    series, plots, plot_note = time_plots(run)
    name = sc.get("name") or m.get("scenario") or Path(path).name
    try:
        table = rich_table_html(summary_table(m))
    except (KeyError, TypeError, ValueError) as exc:
        table = f'<p class="note">summary not available ({esc(type(exc).__name__)})</p>'
    claims = claims_rows(m)
    warnings = [w for w in m.get("warnings", []) if isinstance(w, str)]
    made = run.marker.get("command")
    header = (
        f'<header><h1><span class="kind">dualarm run report:</span> {esc(name)}</h1>'
        f'<p class="desc">{esc(sc.get("description", ""))}</p>'
        + (f"<p>made by <code>{esc(made)}</code>" + (f' on {esc(run.marker.get("time_utc", ""))}' if run.marker.get("time_utc") else "")
           + f' (dualarm {esc(run.marker.get("version", "?"))})</p>' if made else "")
        + "</header>"
    )
    n_frames = len(frames)
    duration = float(run.t[-1] - run.t[0]) if len(run.t) else 0.0
    speeds = "".join(f'<option value="{v}"{" selected" if v == _default_speed(duration) else ""}>{v}\u00d7</option>'
                     for v in (0.01, 0.05, 0.1, 0.25, 0.5, 1, 2))
    plots_html = "".join(f'<div class="card"><div id="{esc(p["id"])}" class="plot"></div></div>' for p in plots)
    main = (
        '<main><section>'
        '<div class="card"><h2>The cell</h2>'
        '<div id="scene" class="plot"></div>'
        '<div class="controls">'
        '<button id="play" type="button">\u25b6 play</button>'
        f'<label>speed <select id="speed">{speeds}</select></label>'
        '<label>run <select id="run"></select></label>'
        '<label>view <select id="view"><option value="cell">cell</option>'
        '<option value="close-up">close-up</option></select></label>'
        '<input id="slider" type="range" min="0" max="0" step="1" value="0" aria-label="time">'
        '<span id="time"></span></div>'
        f'<p class="note">{n_frames} frames ({n_frames / max(duration, 1e-9):.0f} per simulated second) over {duration:.3g} s; '
        'drag to turn the camera, scroll to zoom; click a plot to move the time there. '
        'Links from the DH chain; the torch along the slave tool\'s approach axis; green: the laser from its mount '
        'to the master\'s end.</p></div>'
        f"{plots_html}"
        f'<p class="note">Time plots: {esc(plot_note)}. Zooming the time axis of one plot zooms them all.</p>'
        "</section><aside>"
        f'<div class="card"><h2>Status</h2>{_status_html(m)}'
        + ("<ul class=\"warnings\">" + "".join(f"<li>{esc(w)}</li>" for w in warnings) + "</ul>" if warnings else "")
        + "</div>"
        f'<div class="card"><h2>Events</h2>{_events_html(events(run))}</div>'
        f'<div class="card summary"><h2>Summary</h2>{table}</div>'
        + (
            '<div class="card"><h2>The paper\'s claims, our numbers</h2><table><tbody>'
            + "".join(f'<tr><td>{esc(c)}<br><span class="note">ours: {esc(v)}</span></td>'
                      f'<td class="num {"ok" if ok else "bad"}">{"holds" if ok else "fails"}</td></tr>' for c, v, ok in claims)
            + "</tbody></table></div>"
            if claims else ""
        )
        + f'<div class="card"><h2>Scenario</h2>{_kv(settings_rows(sc, m, _seam_length_mm(run)))}'
        '<p class="note">Every setting: <code>scenario.json</code> beside this file.</p></div>'
        "</aside></main>"
        f'<footer>dualarm report; plotly.js {PLOTLY_JS_VERSION} inlined (MIT licence), works offline.</footer>'
    )
    data = {"scene": scene, "series": series, "plots": plots}
    return page(f"{name}: dualarm run report", header, main, data, _asset("run.js"), "gl3d")


def _seam_length_mm(run) -> float | None:
    s = run.series.get("arc_length_mm")
    if s is None or not np.isfinite(s).any():
        return None
    return float(np.nanmax(s))


def _default_speed(duration_s: float) -> float:
    """A short run is shown slowed down so that the eye can follow it (about 8 s of playback)."""
    for v in (1, 0.5, 0.25, 0.1, 0.05):
        if duration_s / v >= 6.0:
            return v
    return 0.05


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file beside it (a reader never sees half a file)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def is_sweep_dir(path) -> bool:
    p = Path(path)
    return (p / "summary.json").is_file() and ((p / "runs.csv").is_file() or (p / "runs.parquet").is_file())


def write_report(path, *, check_marker: bool = True) -> Path:
    """Write ``path/report.html`` for the run or sweep directory ``path``; returns the file's path.

    ``check_marker``: refuse a directory that dualarm did not write (it has no
    ``.dualarm-result``), so that the report never lands among a user's files.
    """
    from dualarm.outdir import MARKER

    p = Path(path)
    if not p.is_dir():
        raise ConfigError(f"{path}: not a directory", "DIR", prefix=False)
    if check_marker and not (p / MARKER).is_file():
        raise ConfigError(f"{path}: not a dualarm result directory (no {MARKER})", "DIR", prefix=False)
    if is_sweep_dir(p):
        from dualarm.report.html_sweep import sweep_report_html

        text = sweep_report_html(p)
    else:
        text = run_report_html(p)
    return write_text_atomic(p / REPORT_FILE, text)


__all__ = ["REPORT_FILE", "esc", "json_script", "run_report_html", "write_report"]
