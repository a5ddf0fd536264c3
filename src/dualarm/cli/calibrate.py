"""Command line: ``dualarm calibrate`` -- the coordination calibration of eq. (2).

Two modes, exactly one per call::

    dualarm calibrate POINTS.csv [--threshold-mm X] [--repeat-mm X] [--bootstrap N] [--seed N] [--json]
                      [--out FILE.toml] [--strict]
    dualarm calibrate --simulate OUT.csv [--points N] [--noise-mm X] [--outliers K] [--outlier-mm X]
                      [--seed N] [--truth-xyz-m X Y Z] [--truth-rpy-deg R P Y] [--json]

The first reads touched point pairs (see :mod:`dualarm.coordination.calibration`
for the file format), fits ``H_mb_sb`` (master base <- slave base) with
outlier rejection and prints a report (or, ``--json``, only a JSON object);
``--out`` writes the ``[frames.master_base_to_slave_base]`` TOML fragment for
a scenario.  Warnings about the data (fewer than 6 distinct points, points
near a line, many outliers) are one line each on stderr (``dualarm: warning:
...``) and, with ``--json``, also under ``"warnings"``; ``--strict`` makes them
exit code 4 (the results are still printed and written).  The second writes a synthetic point file from a known transform
and prints that truth, so the loop can be tried without a robot cell.

A thin shell like the other commands: input errors end with one line
``dualarm: error: ...`` on stderr and exit code 2, and nothing is written
(files are written through a temporary file and ``os.replace``).  Exit codes:
0 done, 2 bad input, 4 warnings under ``--strict``.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
from pathlib import Path

from dualarm.errors import ConfigError, DualArmError

#: default truth of --simulate: the slave 1.2 m along the master's x, facing it (yaw 180 deg) plus a few degrees
DEFAULT_TRUTH_XYZ_M = (1.2, -0.3, 0.02)
DEFAULT_TRUTH_RPY_DEG = (1.5, -2.0, 177.0)

_SIMULATE_ONLY = ("points_n", "noise_mm", "outliers", "outlier_mm", "truth_xyz_m", "truth_rpy_deg")
_CALIBRATE_ONLY = ("threshold_mm", "repeat_mm", "out", "bootstrap", "strict")

#: exit code of a calibration with warnings under --strict
EXIT_WARNINGS = 4
_FLAG = {
    "points_n": "--points",
    "noise_mm": "--noise-mm",
    "outliers": "--outliers",
    "outlier_mm": "--outlier-mm",
    "truth_xyz_m": "--truth-xyz-m",
    "truth_rpy_deg": "--truth-rpy-deg",
    "threshold_mm": "--threshold-mm",
    "out": "--out",
    "bootstrap": "--bootstrap",
    "repeat_mm": "--repeat-mm",
    "strict": "--strict",
}


def _err(message: str, field: str | None = None) -> ConfigError:
    return ConfigError(message, field, prefix=False)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``calibrate`` subcommand to an ``argparse`` subparsers object and return its parser."""
    c = subparsers.add_parser(
        "calibrate",
        help="solve the master-base <- slave-base transform (eq. 2) from points touched by both arms",
        description=(
            "Coordination calibration (eq. 2): from points touched with both robots' tools and recorded in "
            "both base frames (a CSV with columns x_mb,y_mb,z_mb,x_sb,y_sb,z_sb in metres), fit the rigid "
            "transform H_mb_sb (master base <- slave base) with RANSAC outlier rejection and print it with "
            "the per-point residuals and uncertainties (from the distinct points: repeated touches of one point "
            "count once).  Exit codes: 0 done, 2 bad input, 4 warnings under --strict.  With --simulate, write such a CSV from a "
            "known transform instead, to try the loop without a cell."
        ),
    )
    mode = c.add_mutually_exclusive_group(required=True)
    mode.add_argument("points", nargs="?", type=Path, metavar="POINTS.csv", help="point file to calibrate from")
    mode.add_argument("--simulate", type=Path, metavar="OUT.csv", help="write a synthetic point file and print its truth")
    g = c.add_argument_group("calibrating a point file")
    g.add_argument(
        "--threshold-mm",
        type=float,
        metavar="X",
        help="inlier threshold on a point's residual (mm); default max(5 x robust noise estimate, 0.1 mm)",
    )
    g.add_argument(
        "--repeat-mm",
        type=float,
        metavar="X",
        help="rows closer than this in both frames are one point touched again (mm); "
        "default 1 mm, widened to 8 x the noise (at most 5 mm)",
    )
    g.add_argument(
        "--bootstrap",
        type=int,
        metavar="N",
        help="bootstrap resamples over the distinct points, a second uncertainty estimate besides the "
        "covariance (default 200; 0: covariance only)",
    )
    g.add_argument("--out", type=Path, metavar="FILE.toml", help="write the [frames.master_base_to_slave_base] TOML fragment")
    g.add_argument(
        "--strict",
        action="store_true",
        default=None,
        help="exit with code 4 when there are warnings (too few distinct points, points near a line, ...)",
    )
    s = c.add_argument_group("--simulate")
    s.add_argument("--points", dest="points_n", type=int, metavar="N", help="number of points (default 20)")
    s.add_argument("--noise-mm", type=float, metavar="X", help="Gaussian noise per axis on both point sets (mm, default 0.2)")
    s.add_argument("--outliers", type=int, metavar="K", help="rows with a gross error (default 0)")
    s.add_argument("--outlier-mm", type=float, metavar="X", help="size of a gross error (mm, default 20)")
    s.add_argument(
        "--truth-xyz-m",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help=f"true translation of H_mb_sb (m, default {' '.join(map(str, DEFAULT_TRUTH_XYZ_M))})",
    )
    s.add_argument(
        "--truth-rpy-deg",
        type=float,
        nargs=3,
        metavar=("R", "P", "Y"),
        help=f"true roll pitch yaw (deg, Rz(y) Ry(p) Rx(r); default {' '.join(map(str, DEFAULT_TRUTH_RPY_DEG))})",
    )
    c.add_argument("--seed", type=int, default=0, metavar="N", help="random seed (RANSAC/bootstrap, or the simulation); default 0")
    c.add_argument("--json", action="store_true", help="print only a JSON object on stdout")
    return c


# ------------------------------------------------------------------ checks
def _finite(name: str, v, *, positive=False, non_negative=False) -> None:
    vals = v if isinstance(v, (list, tuple)) else [v]
    for x in vals:
        if not math.isfinite(x) or (positive and x <= 0) or (non_negative and x < 0):
            need = "a positive" if positive else "a non-negative" if non_negative else "a finite"
            raise _err(f"{name}: must be {need} number, got {x}", name)


def _check_mode(args) -> None:
    simulate = args.simulate is not None
    wrong = _CALIBRATE_ONLY if simulate else _SIMULATE_ONLY
    for k in wrong:
        if getattr(args, k, None) is not None:
            what = "--simulate" if not simulate else "calibrating a point file"
            raise _err(f"{_FLAG[k]}: only applies to {what}", _FLAG[k])
    if args.seed < 0:
        raise _err(f"--seed: must be a non-negative integer, got {args.seed}", "--seed")


# ------------------------------------------------------------------ report
def escape(text: str) -> str:
    """Text for rich with its square brackets escaped (file names, vectors)."""
    from rich.markup import escape as _escape

    return _escape(text)


def _console():
    from rich.console import Console

    return Console(width=max(100, shutil.get_terminal_size().columns), highlight=False)


def _vec(v, fmt="{:.6f}") -> str:
    return "[" + ", ".join(fmt.format(float(x)) for x in v) + "]"


def _matrix_table(H, title: str):
    from rich.table import Table

    t = Table(title=title, show_header=False)
    for _ in range(4):
        t.add_column(justify="right")
    for row in H:
        t.add_row(*(f"{float(x):+.6f}" for x in row))
    return t


def _print_report(result, source: Path, out: Path | None) -> None:
    from rich.table import Table

    from dualarm.coordination.calibration import result_to_json

    d = result_to_json(result)
    con = _console()
    con.print(escape(f"coordination calibration from {source}: {_rows_line(result)}"))
    con.print(_matrix_table(result.H_mb_sb, "H_mb_sb (master base <- slave base), m"))
    con.print(escape(f"xyz_m   = {_vec(d['translation_m'])}"))
    con.print(escape(f"rpy_deg = {_vec(d['rpy_deg'])}   (roll, pitch, yaw: Rz(yaw) Ry(pitch) Rx(roll))"))

    res = Table(title="residuals |p_mb - H p_sb|")
    res.add_column("row (1-based)", justify="right")
    res.add_column("distinct point", justify="right")
    res.add_column("residual (mm)", justify="right")
    res.add_column("status")
    for i, r in enumerate(result.residuals_m):
        used = bool(result.inlier_mask[i])
        point = "" if result.point_ids is None else str(int(result.point_ids[i]) + 1)
        res.add_row(str(i + 1), point, f"{r * 1e3:.3f}", "used" if used else "[bold red]OUTLIER[/]")
    con.print(res)

    s = Table(title="summary", show_header=False)
    s.add_column()
    s.add_column(justify="right")
    s.add_row("rows used", f"{result.n_inliers} of {result.n_points}")
    s.add_row("distinct points used", f"{result.n_distinct} (repeats within {result.repeat_radius_m * 1e3:.3g} mm count once)")
    if result.outliers:
        s.add_row("outlier rows", ", ".join(str(i + 1) for i in result.outliers))
    if math.isfinite(result.threshold_m):
        s.add_row("inlier threshold", f"{result.threshold_m * 1e3:.3f} mm")
    s.add_row("residual noise estimate (per axis)", f"{result.noise_std_m * 1e3:.3f} mm")
    s.add_row("RMS residual (used points)", f"{result.rms_residual_m * 1e3:.3f} mm")
    tu, ru = result.translation_uncertainty_mm, result.rotation_uncertainty_deg
    s.add_row("point noise bound (per axis, 95 %)", f"{result.point_noise_bound_m * 1e3:.3f} mm")
    s.add_row("translation uncertainty (1 sigma)", "n/a" if tu is None else f"{tu:.3f} mm")
    s.add_row("rotation uncertainty (1 sigma)", "n/a" if ru is None else f"{ru:.4f} deg")
    con.print(s)
    if out is not None:
        con.print(escape(f"TOML fragment written to {out}"), soft_wrap=True)


def _rows_line(result) -> str:
    """'33 rows, 3 distinct points used' (with the rejected rows when there are any)."""
    rejected = f" ({len(result.outliers)} rejected)" if result.outliers else ""
    return f"{result.n_points} rows{rejected}, {result.n_distinct} distinct points used"


def _warn(warnings) -> None:
    """One line per warning on stderr."""
    for w in warnings:
        print(f"dualarm: warning: {' '.join(str(w).splitlines())}", file=sys.stderr)


# ------------------------------------------------------------------ modes
def _calibrate(args) -> int:
    from dualarm.coordination.calibration import (
        _atomic_write_text,
        calibrate,
        read_points_csv,
        result_to_json,
        result_to_toml,
    )

    if args.threshold_mm is not None:
        _finite("--threshold-mm", args.threshold_mm, positive=True)
    n_boot = 200 if args.bootstrap is None else args.bootstrap
    if n_boot < 0:
        raise _err(f"--bootstrap: must be a non-negative integer, got {n_boot}", "--bootstrap")
    if args.repeat_mm is not None:
        _finite("--repeat-mm", args.repeat_mm, non_negative=True)
    if args.out is not None and args.out.resolve() == args.points.resolve():
        raise _err(f"--out: {args.out} is the point file itself", "--out")
    p_mb, p_sb = read_points_csv(args.points)
    try:
        result = calibrate(
            p_sb,
            p_mb,
            outlier_threshold_m=None if args.threshold_mm is None else args.threshold_mm * 1e-3,
            n_bootstrap=n_boot,
            seed=args.seed,
            repeat_radius_m=None if args.repeat_mm is None else args.repeat_mm * 1e-3,
        )
    except ConfigError as exc:
        raise _err(f"{args.points}: {exc}", exc.field) from None
    if args.out is not None:
        _atomic_write_text(args.out, result_to_toml(result))
    if args.json:
        print(json.dumps(result_to_json(result), indent=2))
    else:
        _print_report(result, args.points, args.out)
    _warn(result.warnings)
    if args.strict and result.warnings:
        print(f"dualarm: error: {len(result.warnings)} warning(s) and --strict", file=sys.stderr)
        return EXIT_WARNINGS
    return 0


def _simulate(args) -> int:
    import numpy as np

    from dualarm.coordination.calibration import simulate_points, write_points_csv
    from dualarm.coordination.frames import transform

    n = 20 if args.points_n is None else args.points_n
    noise_mm = 0.2 if args.noise_mm is None else args.noise_mm
    k = 0 if args.outliers is None else args.outliers
    outlier_mm = 20.0 if args.outlier_mm is None else args.outlier_mm
    xyz = list(DEFAULT_TRUTH_XYZ_M if args.truth_xyz_m is None else args.truth_xyz_m)
    rpy_deg = list(DEFAULT_TRUTH_RPY_DEG if args.truth_rpy_deg is None else args.truth_rpy_deg)
    if n < 3:
        raise _err(f"--points: need at least 3, got {n}", "--points")
    if not 0 <= k <= n - 3:
        raise _err(f"--outliers: must be between 0 and --points - 3 = {n - 3}, got {k}", "--outliers")
    _finite("--noise-mm", noise_mm, non_negative=True)
    _finite("--outlier-mm", outlier_mm, positive=True)
    _finite("--truth-xyz-m", xyz)
    _finite("--truth-rpy-deg", rpy_deg)
    H = transform(xyz, np.radians(rpy_deg))
    p_mb, p_sb, rows = simulate_points(
        H, n_points=n, noise_std_m=noise_mm * 1e-3, n_outliers=k, outlier_size_m=outlier_mm * 1e-3, seed=args.seed
    )
    write_points_csv(args.simulate, p_mb, p_sb)
    if args.json:
        print(
            json.dumps(
                {
                    "csv": str(args.simulate),
                    "points": n,
                    "noise_std_m": noise_mm * 1e-3,
                    "outlier_size_m": outlier_mm * 1e-3,
                    "outliers": [int(i) for i in rows],
                    "seed": args.seed,
                    "truth": {
                        "H_mb_sb": H.tolist(),
                        "rotation": H[:3, :3].tolist(),
                        "translation_m": [float(v) for v in xyz],
                        "rpy_deg": [float(v) for v in rpy_deg],
                    },
                },
                indent=2,
            )
        )
        return 0
    con = _console()
    planted = f"; gross errors of {outlier_mm:g} mm in rows {', '.join(str(i + 1) for i in rows)}" if k else ""
    con.print(escape(f"wrote {n} simulated points to {args.simulate} (noise {noise_mm:g} mm per axis on both sets{planted})"))
    con.print(_matrix_table(H, "truth H_mb_sb (master base <- slave base), m"))
    con.print(escape(f"xyz_m   = {_vec(xyz)}"))
    con.print(escape(f"rpy_deg = {_vec(rpy_deg)}   (roll, pitch, yaw: Rz(yaw) Ry(pitch) Rx(roll))"))
    con.print(escape(f"next: dualarm calibrate {args.simulate}"))
    return 0


def run(args) -> int:
    """Run ``dualarm calibrate`` on parsed arguments; input errors -> one stderr line, exit code 2."""
    try:
        _check_mode(args)
        return _simulate(args) if args.simulate is not None else _calibrate(args)
    except DualArmError as exc:
        msg = " ".join(str(exc).splitlines())
        print(f"dualarm: error: {msg}", file=sys.stderr)
        return exc.exit_code


__all__ = ["add_parser", "run"]
