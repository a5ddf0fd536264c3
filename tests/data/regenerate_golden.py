"""Regenerate the golden metrics: tests/data/golden/<preset>.json for every preset, and tests/data/golden_paper_metrics.json.

Run from anywhere:  python tests/data/regenerate_golden.py [PRESET ...]
Only regenerate after a deliberate change of the results, and say so in the commit.

For every preset the script runs ``simulate`` twice with the default engine
(run-to-run variation) and, where the preset has a controller that the
default engine compiles (DMC, PID), once more with ``engine="python"`` (the
compiled loop against the Python loop, the largest legitimate difference we
know: the same arithmetic in another order).  It records what it measured in
the file and refuses to write a file whose band is not at least ``MARGIN``
times the largest measured difference, or when a discrete value (a count,
a settling time, a flag) differs between the runs.

The band (checked by tests/sim/conftest.py): a float passes when
``|actual - golden| <= max(BAND_REL * |golden|, BAND_ABS)``; everything else
must be equal.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dualarm import load_scenario, simulate
from dualarm.report.metrics import without_timing
from dualarm.task.scenario import parse_controller, preset_names

HERE = Path(__file__).resolve().parent
GOLDEN_DIR = HERE / "golden"
#: relative band: the refactor's contract in issue 10 ("the golden metrics hold to 1e-9"), the same as
#: golden_paper_metrics.json has always been held to
BAND_REL = 1e-9
#: absolute floor for values near zero (overshoots ~1e-6, one-step prediction errors ~1e-5 mm): the compiled
#: and Python loops differ there by up to ~3e-14 (measured, see each file's "measured"), 30x below this floor
BAND_ABS = 1e-12
#: the band must be at least this many times the largest difference measured between runs and engines
MARGIN = 10.0


def flatten(d, prefix=""):
    """(dotted key, leaf) pairs of a nested dict."""
    if isinstance(d, dict):
        for k, v in d.items():
            yield from flatten(v, f"{prefix}.{k}" if prefix else k)
    else:
        yield prefix, d


def compare(a: dict, b: dict) -> dict:
    """Largest differences between two metrics dicts: floats (abs, rel, and the band's margin) and discrete values."""
    fa, fb = dict(flatten(a)), dict(flatten(b))
    out = {"max_abs": 0.0, "max_rel": 0.0, "worst_key": None, "min_margin": None, "discrete_differences": []}
    if fa.keys() != fb.keys():
        out["discrete_differences"].append(f"keys differ: {sorted(set(fa) ^ set(fb))}")
        return out
    margins = []
    for k in sorted(fa):
        x, y = fa[k], fb[k]
        if isinstance(x, float) and isinstance(y, float):
            d = abs(x - y)
            if d > 0:
                rel = d / max(abs(y), 1e-300)
                if d > out["max_abs"]:
                    out["max_abs"] = d
                if rel > out["max_rel"]:
                    out["max_rel"], out["worst_key"] = rel, k
                margins.append(max(BAND_REL * abs(y), BAND_ABS) / d)
        elif x != y:
            out["discrete_differences"].append(f"{k}: {x!r} != {y!r}")
    out["min_margin"] = min(margins) if margins else None  # None: bit-identical
    return out


def compiled_by_default(scenario) -> bool:
    """True when the default engine compiles at least one of the preset's controllers (QDMC runs in Python)."""
    return any(parse_controller(nm)[0] != "qdmc" for nm in scenario.run.controllers)


def measure(preset: str) -> tuple[dict, dict]:
    sc = load_scenario(preset)
    first = without_timing(simulate(sc).metrics)
    again = without_timing(simulate(sc).metrics)
    measured = {"run_to_run": compare(again, first)}
    if compiled_by_default(sc):
        measured["engines"] = {"compared": "auto (compiled) against python", **compare(without_timing(simulate(sc, engine="python").metrics), first)}
    return first, measured


def check(preset: str, measured: dict) -> list[str]:
    bad = []
    for what, m in measured.items():
        if m["discrete_differences"]:
            bad.append(f"{preset}: {what}: discrete values differ: {m['discrete_differences'][:5]}")
        if m["min_margin"] is not None and m["min_margin"] < MARGIN:
            bad.append(f"{preset}: {what}: the band is only {m['min_margin']:.3g} x the measured difference (at {m['worst_key']})")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("presets", nargs="*", help="presets to regenerate (default: all)")
    args = ap.parse_args(argv)
    names = args.presets or preset_names()
    unknown = sorted(set(names) - set(preset_names()))
    if unknown:
        print(f"unknown presets: {', '.join(unknown)}", file=sys.stderr)
        return 2
    GOLDEN_DIR.mkdir(exist_ok=True)
    problems = []
    for name in names:
        metrics, measured = measure(name)
        bad = check(name, measured)
        if bad:
            problems += bad
            continue
        doc = {
            "preset": name,
            "regenerate": "python tests/data/regenerate_golden.py " + name,
            "band": {
                "rel": BAND_REL,
                "abs": BAND_ABS,
                "rule": "a float passes when |actual - golden| <= max(rel * |golden|, abs); all else equal",
                "margin_required": MARGIN,
            },
            "measured": measured,
            "metrics": metrics,
        }
        path = GOLDEN_DIR / f"{name}.json"
        path.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        summary = ", ".join(
            f"{w}: max abs {m['max_abs']:.2g}, max rel {m['max_rel']:.2g}, margin {'inf' if m['min_margin'] is None else format(m['min_margin'], '.3g')}"
            for w, m in measured.items()
        )
        print(f"wrote {path.relative_to(HERE.parent.parent)} ({summary})")
        if name == "paper":
            old = HERE / "golden_paper_metrics.json"
            old.write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n", encoding="utf-8")
            print(f"wrote {old.relative_to(HERE.parent.parent)}")
    for p in problems:
        print(p, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
