"""The latency x vibration grid of README "Latency compensation": seam-line, 6D DMC, torch-to-seam RMS (mm).

Runs ``seam-line`` (0.2 mm vibration along the normal, 1 kHz laser, 0.02 mm
noise) for every laser latency and vibration frequency of the grid, with the
estimator given (default: the scenario's default, the Kalman bank), plus the
two other targets (a 100 Hz laser; a two-tone vibration with drift),
and prints markdown tables (error, no-tracking error, ratio).

    PYTHONPATH=src .venv/bin/python bench/latency_grid.py [--estimator kalman|polynomial|hold] [--seam-mm 200]
"""

from __future__ import annotations

import argparse
import time

from dualarm import load_scenario, simulate
from dualarm.task.scenario import scenario_from_dict

LATENCIES_MS = (5.0, 20.0, 50.0)
FREQUENCIES_HZ = (1.0, 2.0, 3.0, 5.0)


def scenario(sensor: dict, disturbance: dict, estimator: str | None, seam_mm: float):
    d = load_scenario("seam-line").model_dump()
    s = {k: v for k, v in d["sensor"].items() if not k.startswith("kalman_") and k not in ("estimator", "deviation_filter_hz", "deviation_filter_order")}
    if estimator == "polynomial":  # the tracker the seam presets used before the Kalman bank
        s.update(estimator="polynomial", deviation_filter_hz=20.0, deviation_filter_order=2)
    elif estimator is not None:
        s["estimator"] = estimator
    s.update(sensor)
    d["sensor"] = s
    d["disturbance"].update(disturbance)
    d["path"]["start_mm"], d["path"]["end_mm"] = [0.0, -seam_mm / 2, 0.0], [0.0, seam_mm / 2, 0.0]
    return scenario_from_dict(d, "latency grid")


def measure(sensor: dict, disturbance: dict, estimator: str | None, seam_mm: float) -> tuple[float, float, float]:
    """(torch-to-seam RMS mm, no-tracking RMS mm, max command speed / seam speed)."""
    sc = scenario(sensor, disturbance, estimator, seam_mm)
    m = simulate(sc).metrics
    c = m["controllers"]["dmc"]
    return c["relative_position_error_mm"]["rms"], c["no_tracking_mm"]["rms"], c["limits"]["command_speed_max_m_s"] / (sc.path.speed_mm_s * 1e-3)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimator", default=None, choices=["kalman", "polynomial", "hold"])
    ap.add_argument("--seam-mm", type=float, default=200.0)
    ap.add_argument("--only-grid", action="store_true")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows, no_track = [], None
    for lat in LATENCIES_MS:
        cells = []
        for f in FREQUENCIES_HZ:
            e, n0, _ = measure({"latency_ms": lat}, {"vibration_frequency_hz": f}, a.estimator, a.seam_mm)
            no_track = n0
            cells.append(e)
            print(f"  latency {lat:g} ms, {f:g} Hz: {e:.3f} mm (no tracking {n0:.3f})", flush=True)
        rows.append(cells)
    print(f"\nestimator {a.estimator or 'default'}, seam {a.seam_mm:g} mm; no tracking {no_track:.3f} mm RMS\n")
    print("| latency \\ vibration | " + " | ".join(f"{f:g} Hz" for f in FREQUENCIES_HZ) + " |")
    print("|---|" + "---|" * len(FREQUENCIES_HZ))
    for lat, cells in zip(LATENCIES_MS, rows):
        print(f"| {lat:g} ms | " + " | ".join(f"{e:.3f} ({e / no_track:.2f})" for e in cells) + " |")
    if not a.only_grid:
        e, n0, v = measure({"latency_ms": 20.0, "rate_hz": 100.0, "noise_std_mm": 0.05}, {"vibration_frequency_hz": 3.0}, a.estimator, a.seam_mm)
        print(f"\n100 Hz laser, 20 ms, 0.05 mm noise, 0.2 mm at 3 Hz: {e:.3f} mm (no tracking {n0:.3f}), command speed max {v:.2f} x the seam's")
        two = {"vibration_amplitude_mm": 0.15, "vibration_frequency_hz": 2.0,
               "vibrations": [{"frequency_hz": 7.0, "amplitude_mm": 0.1, "direction": [0.0, 0.0, 1.0]}],
               "drift_std_mm": 0.05, "drift_time_constant_s": 2.0}
        e, n0, v = measure({"latency_ms": 20.0}, two, a.estimator, a.seam_mm)
        print(f"two-tone 0.15 mm at 2 Hz + 0.1 mm at 7 Hz + 0.05 mm drift, 20 ms: {e:.3f} mm (no tracking {n0:.3f}, ratio {e / n0:.2f})")
    print(f"\n({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
