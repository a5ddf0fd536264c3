"""The HTML report of a sweep directory: its figures as interactive plots, the table of cells, the failed runs.

Read back from the directory only (``summary.json``, ``runs.parquet`` or
``runs.csv``, ``manifest.json``: JSON, Parquet and CSV, never a pickle), so
the report of a sweep needs neither its sweep file nor its scenario.  The
figures' numbers come from :mod:`dualarm.report.sweep_data`, as the PNG
figures' do.  Every string from the user (file names, the scenario, its
description, varied values, controller names, error messages) is escaped
where it enters the page, in HTML as in the plots' text (plotly reads
entities back as the characters they stand for, and draws no tag of them).
"""

from __future__ import annotations

import json
from pathlib import Path

from dualarm.errors import ConfigError
from dualarm.report.html import PLOTLY_JS_VERSION, _asset, _kv, esc, page
from dualarm.report.sweep_data import (
    NO_TRACKING,
    SweepView,
    banded,
    clean,
    columns,
    curves,
    heatmap,
    histogram,
    label,
    view_of_summary,
)

#: at most this many failed rows are listed one by one (runs.csv has all)
MAX_FAILED_LISTED = 500
_PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf")
_GREY = "#737373"


def read_sweep_dir(path) -> dict:
    """``{summary, manifest, marker, table}`` of a sweep directory; ``table`` is column name -> list.

    A file that cannot be read is one :class:`ConfigError` line naming it.
    """
    p = Path(path)

    def _json(name: str, required: bool = True) -> dict:
        f = p / name
        if not f.is_file() and not required:
            return {}
        try:
            out = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{f}: cannot be read ({type(exc).__name__})", "DIR", prefix=False) from None
        if not isinstance(out, dict):
            raise ConfigError(f"{f}: not a JSON object", "DIR", prefix=False)
        return out

    summary = _json("summary.json")
    manifest = _json("manifest.json", required=False)
    from dualarm.outdir import MARKER

    marker = _json(MARKER, required=False)
    try:
        if (p / "runs.parquet").is_file():
            import pyarrow.parquet as pq

            table = pq.read_table(p / "runs.parquet")
        else:
            import pyarrow.csv as pcsv

            table = pcsv.read_csv(p / "runs.csv")
    except (OSError, ValueError) as exc:  # pyarrow's errors derive from these
        raise ConfigError(f"{p}: its table cannot be read ({type(exc).__name__}: {exc})", "DIR", prefix=False) from None
    return {"summary": summary, "manifest": manifest, "marker": marker, "table": table.to_pydict(),
            "names": table.column_names}


def _rgba(hex_color: str, alpha: float) -> str:
    h = hex_color.lstrip("#")
    return f"rgba({int(h[0:2], 16)}, {int(h[2:4], 16)}, {int(h[4:6], 16)}, {alpha})"


def _colors(view: SweepView) -> dict:
    out = {c: _PALETTE[i % len(_PALETTE)] for i, c in enumerate(view.controllers)}
    out[NO_TRACKING] = _GREY
    return out


def _layout(x_title: str, y_title: str, **extra) -> dict:
    out = {
        "xaxis": {"title": {"text": x_title}, "zeroline": False},
        "yaxis": {"title": {"text": y_title}, "rangemode": "tozero"},
        "margin": {"l": 64, "r": 16, "t": 16, "b": 52}, "height": 380,
        "legend": {"bgcolor": "rgba(255,255,255,0.8)", "font": {"size": 11}},
        "plot_bgcolor": "#fff", "paper_bgcolor": "#fff",
    }
    out.update(extra)
    return out


def curve_figure(view: SweepView, cv: dict, metric: str) -> dict:
    """Plotly figure of one grid axis: per controller the median, its p5-p95 band, and the no-tracking line."""
    colors, band, data = _colors(view), banded(view), []
    unit = "mm" if "_mm" in metric else ""
    for s in cv["series"]:
        color, name = colors[s["name"]], esc(s["name"])
        if band:
            data.append({"type": "scatter", "x": cv["x"], "y": s["p5"], "mode": "lines", "line": {"width": 0, "color": color},
                         "showlegend": False, "hoverinfo": "skip", "legendgroup": name})
            data.append({"type": "scatter", "x": cv["x"], "y": s["p95"], "mode": "lines", "line": {"width": 0, "color": color},
                         "fill": "tonexty", "fillcolor": _rgba(color, 0.16), "showlegend": False, "hoverinfo": "skip",
                         "legendgroup": name})
        data.append({
            "type": "scatter", "x": cv["x"], "y": s["p50"], "mode": "lines+markers", "name": f"{name} (median)",
            "legendgroup": name, "line": {"color": color, "width": 2, "dash": "dash" if s["no_tracking"] else "solid"},
            "marker": {"size": 6}, "customdata": [[a, b] for a, b in zip(s["p5"], s["p95"])],
            "hovertemplate": f"%{{x}}: median %{{y:.4g}} {unit}<br>p5 %{{customdata[0]:.4g}}, p95 %{{customdata[1]:.4g}}",
        })
    return {"data": data, "layout": _layout(esc(cv["axis"]), esc(label(metric)))}


def heatmap_figure(view: SweepView, hm: dict, metric: str) -> dict:
    """Plotly figure of the medians over two grid axes: one panel per controller and the no-tracking panel."""
    n = len(hm["panels"])
    gap = 0.05
    width = (1.0 - gap * (n - 1)) / n
    xs = [f"{a:g}" for a in hm["x"]]
    ys = [f"{b:g}" for b in hm["y"]]
    data, layout_axes, notes = [], {}, []
    for i, panel in enumerate(hm["panels"]):
        ax = "" if i == 0 else str(i + 1)
        z = clean(panel["z"])
        text = [[("failed" if v is None else f"{v:.3g}") for v in row] for row in z]
        data.append({
            "type": "heatmap", "x": xs, "y": ys, "z": z, "text": text, "texttemplate": "%{text}",
            "textfont": {"size": 11}, "coloraxis": "coloraxis", "xaxis": f"x{ax}", "yaxis": f"y{ax}",
            "hovertemplate": f"{esc(hm['x_axis'])} %{{x}}<br>{esc(hm['y_axis'])} %{{y}}<br>median %{{z:.4g}}<extra>{esc(panel['name'])}</extra>",
            "xgap": 1, "ygap": 1,
        })
        lo = i * (width + gap)
        layout_axes[f"xaxis{ax}"] = {"domain": [lo, lo + width], "type": "category", "title": {"text": esc(hm["x_axis"])},
                                     "anchor": f"y{ax}"}
        layout_axes[f"yaxis{ax}"] = {"type": "category", "anchor": f"x{ax}",
                                     "title": {"text": esc(hm["y_axis"]) if i == 0 else ""}}
        if i:
            layout_axes[f"yaxis{ax}"].update(showticklabels=False, ticks="")
        notes.append({"text": f"<b>{esc(panel['name'])}</b>", "xref": f"x{ax} domain", "yref": "paper", "x": 0.5, "y": 1.0,
                      "xanchor": "center", "yanchor": "bottom", "showarrow": False, "font": {"size": 12}})
    layout = _layout("", "", **layout_axes)
    layout.update(
        annotations=notes, height=420, margin={"l": 74, "r": 16, "t": 28, "b": 52},
        coloraxis={"cmin": 0, "cmax": hm["vmax"], "colorscale": "Viridis",
                   "colorbar": {"title": {"text": f"median<br>{esc(label(metric))}", "side": "right"}, "thickness": 14}},
    )
    return {"data": data, "layout": layout}


def histogram_figure(view: SweepView, hist: dict, metric: str) -> dict:
    """Plotly figure of a pure Monte-Carlo: per controller (and no tracking) the runs per bin, shared bins."""
    import numpy as np

    colors, data = _colors(view), []
    edges = hist["edges"]
    for s in hist["series"]:
        counts, _ = np.histogram(s["values"], bins=edges)
        color = colors[s["name"]]
        data.append({
            "type": "scatter", "x": edges.tolist(), "y": counts.tolist() + [int(counts[-1])], "mode": "lines",
            "line": {"shape": "hv", "color": color, "width": 1.5}, "fill": "tozeroy", "fillcolor": _rgba(color, 0.3),
            "name": f"{esc(s['name'])}: median {s['p50']:.3g}, p95 {s['p95']:.3g}",
            "hovertemplate": "from %{x:.4g}: %{y} runs",
        })
    layout = _layout(esc(label(metric)), "runs")
    if hist["log"]:
        layout["xaxis"]["type"] = "log"
    return {"data": data, "layout": layout}


def _value_text(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return v if isinstance(v, str) else json.dumps(v)


def _fmt(v, digits: int = 4) -> str:
    return "" if v is None else f"{v:.{digits}g}"


def _failed_rows(run: dict, view: SweepView) -> list[dict]:
    d, names = run["table"], run["names"]
    if "status" not in d:
        return []
    value_cols = names[3: names.index("status")] if "status" in names else []
    order = {c: i for i, c in enumerate(view.controllers)}
    out = []
    for i, s in enumerate(d["status"]):
        if s == "ok":
            continue
        r = int(d["run"][i])
        c = str(d["controller"][i])
        out.append({"run": r, "controller": c, "k": order.get(c, len(order)), "cell": r // max(1, view.runs),
                    "values": [(k, d[k][i]) for k in value_cols], "error": d.get("error", [None] * len(d["status"]))[i] or ""})
    return out


def _cells_html(summary: dict, view: SweepView, metric: str, twin: str | None, first_fail: dict) -> str:
    keys = list(view.grid)
    head = "".join(f"<th>{esc(k)}</th>" for k in keys)
    unit = label(metric)
    head += ('<th>controller</th><th class="num">runs</th><th class="num">failed</th>'
             '<th class="num">median</th><th class="num">p5</th><th class="num">p95</th><th class="num">mean</th>')
    if twin:
        head += '<th class="num">no tracking, median</th>'
    order = {c: i for i, c in enumerate(view.controllers)}
    rows = []
    for e in summary.get("cells", []):
        ci, c = int(e.get("cell", 0)), str(e.get("controller", ""))
        k = order.get(c, len(order))
        st = (e.get("metrics") or {}).get(metric) or {}
        nt = (e.get("metrics") or {}).get(twin) or {} if twin else {}
        fails = int(e.get("failures", 0))
        anchor = first_fail.get((ci, k))
        fail_cell = f'<a href="#{anchor}">{fails}</a>' if fails and anchor else str(fails)
        cls = ' class="section"' if k == 0 and rows else ""
        vals = e.get("values") or {}
        cells = "".join(f"<td>{esc(_value_text(vals.get(key)))}</td>" for key in keys)
        rows.append(
            f'<tr id="cell-{ci}-{k}"{cls}>{cells}<td>{esc(c)}</td><td class="num">{int(e.get("runs", 0))}</td>'
            f'<td class="num{" bad" if fails else ""}">{fail_cell}</td><td class="num">{_fmt(st.get("p50"))}</td>'
            f'<td class="num">{_fmt(st.get("p5"))}</td><td class="num">{_fmt(st.get("p95"))}</td><td class="num">{_fmt(st.get("mean"))}</td>'
            + (f'<td class="num">{_fmt(nt.get("p50"))}</td>' if twin else "") + "</tr>"
        )
    return (f'<p class="note">{esc(unit)} of the runs that finished, per grid cell and controller '
            "(summary.json has the other metrics).</p>"
            f'<table class="cells"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>')


def _failed_html(failed: list[dict], view: SweepView) -> str:
    if not failed:
        return '<p class="note">No run failed.</p>'
    items = []
    for f in failed[:MAX_FAILED_LISTED]:
        vals = ", ".join(f"{esc(k)} = {esc(_value_text(v))}" for k, v in f["values"])
        items.append(
            f'<li id="fail-{f["run"]}-{f["k"]}"><a href="#cell-{f["cell"]}-{f["k"]}">run {f["run"]}</a> '
            f'<b>{esc(f["controller"])}</b>' + (f' <span class="note">({vals})</span>' if vals else "")
            + f'<br><span class="error">{esc(f["error"])}</span></li>'
        )
    more = len(failed) - MAX_FAILED_LISTED
    tail = f'<p class="note">and {more} more (runs.csv, column error)</p>' if more > 0 else ""
    return f'<ul class="failed">{"".join(items)}</ul>{tail}'


def sweep_report_html(path) -> str:
    """The HTML text of the report of the sweep directory ``path``."""
    run = read_sweep_dir(path)
    s, mf, d = run["summary"], run["manifest"], run["table"]
    view = view_of_summary(s)
    if not view.description and mf.get("description"):
        view.description = str(mf["description"])
    cols = columns(d, view) if view.controllers else None
    plots, cards = [], []  # cards: (title, note, wide), all plain text (escaped below)
    if cols is not None:
        band = " (band: p5 to p95)" if banded(view) else ""
        for cv in curves(view, d, cols):
            plots.append(curve_figure(view, clean(cv), cols.metric))
            fails = ", ".join(f"{c}: {n} failed" for c, n in cv["failed"].items() if n)
            cards.append((f"{label(cols.metric)} against {cv['axis']}{band}",
                          f"Median of the runs that finished at each value; {fails or 'no run failed'}.", False))
        hm = heatmap(view, d, cols)
        if hm is not None:
            plots.append(heatmap_figure(view, hm, cols.metric))
            cards.append((f"median {label(cols.metric)} over {hm['x_axis']} and {hm['y_axis']}",
                          "One colour scale for every panel; 'failed': no run of the cell finished.", True))
        hist = histogram(view, d, cols)
        if hist is not None and hist["series"]:
            plots.append(histogram_figure(view, hist, cols.metric))
            cards.append((f"{label(cols.metric)} over {hist['n_ok']} runs",
                          "Runs per bin" + (" (log axis: the distributions are more than 20x apart)." if hist["log"] else "."),
                          False))
    metric = cols.metric if cols is not None else view.metric
    twin = cols.twin if cols is not None else None
    failed = _failed_rows(run, view)
    first_fail: dict = {}
    for f in failed:
        first_fail.setdefault((f["cell"], f["k"]), f"fail-{f['run']}-{f['k']}")
    total, finished = int(s.get("total_runs", 0)), int(s.get("finished_runs", 0))
    failed_runs = len({f["run"] for f in failed})
    warned = sum(1 for w in d.get("warnings", []) if w)
    if finished < total:
        banner = (f'<div class="banner warn"><b>{finished} of {total} runs finished.</b> Rerun the same '
                  "<code>dualarm sweep</code> command into this directory to run the rest.</div>")
    elif failed:
        banner = f'<div class="banner failed"><b>{failed_runs} of {total} runs failed</b> ({len(failed)} rows): see below.</div>'
    else:
        banner = f'<div class="banner ok">All {total} runs finished; none failed.</div>'
    if warned:
        banner += f'<p class="note">{warned} rows carry warnings (runs.csv, column warnings).</p>'
    name = Path(view.source).name
    made = run["marker"].get("command")
    header = (
        f'<header><h1><span class="kind">dualarm sweep report:</span> {esc(name)}</h1>'
        + (f'<p class="desc">{esc(view.description)}</p>' if view.description else "")
        + f"<p>scenario <code>{esc(view.scenario_ref)}</code>; controllers {esc(', '.join(view.controllers))}; "
        f"{view.runs} run(s) per grid cell, {total} runs</p>"
        + (f"<p>made by <code>{esc(made)}</code>" + (f' on {esc(run["marker"]["time_utc"])}' if run["marker"].get("time_utc") else "")
           + f' (dualarm {esc(run["marker"].get("version", "?"))})</p>' if made else "")
        + "</header>"
    )
    settings = [(f"grid {k}", ", ".join(_value_text(v) for v in vals)) for k, vals in view.grid.items()]
    settings += [(f"random {k}", json.dumps(v)) for k, v in view.random.items()]
    settings += [(f"set {k}", _value_text(v)) for k, v in (mf.get("set") or {}).items()]
    settings += [("seed", str(mf.get("seed", ""))), ("figures' metric", metric)]
    figs = "".join(f'<div class="card{" wide" if wide else ""}"><h2>{esc(t)}</h2><div id="fig-{i}" class="plot"></div>'
                   f'<p class="note">{esc(note)}</p></div>' for i, (t, note, wide) in enumerate(cards))
    if not figs:
        figs = '<div class="card"><p class="note">No figure: no run has finished with the metric.</p></div>'
    body = (
        '<main class="sweep">'
        '<div class="row">'
        f'<div class="card"><h2>Status</h2>{banner}</div>'
        f'<div class="card"><h2>The sweep</h2>{_kv(settings)}</div>'
        '<div class="card"><h2>Files</h2><p class="note">Beside this file: <a href="runs.csv">runs.csv</a> '
        "(one row per run and controller), runs.parquet, <a href=\"summary.json\">summary.json</a>, "
        '<a href="manifest.json">manifest.json</a>.'
        f"{' The band is the 5th to the 95th percentile of the runs at each grid value.' if banded(view) else ''}"
        " No tracking: the error of a slave that follows the master's plan only (what the laser and the "
        "controller remove).</p></div>"
        "</div>"
        f'<div class="figs">{figs}</div>'
        f'<div class="card"><h2>Cells</h2>{_cells_html(s, view, metric, twin, first_fail)}</div>'
        f'<div class="card" id="failed"><h2>Failed runs</h2>{_failed_html(failed, view)}</div>'
        "</main>"
        f'<footer>dualarm report; plotly.js {PLOTLY_JS_VERSION} inlined (MIT licence), works offline.</footer>'
    )
    data = {"plots": [dict(clean(p), id=f"fig-{i}") for i, p in enumerate(plots)]}
    return page(f"{name}: dualarm sweep report", header, body, data, _asset("sweep.js"), "cartesian")


__all__ = ["MAX_FAILED_LISTED", "curve_figure", "heatmap_figure", "histogram_figure", "read_sweep_dir", "sweep_report_html"]
