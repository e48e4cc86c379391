"""Dynamic-stability map (stability.py, issue 11 §3): 200 speeds, both synchronous states.

    PYTHONPATH=. python bench/bench_stability_map.py [--repeats 5]

Timed, for the default preset (row 5b, plane: 20 x 20 averaged model) and fig9_d (3D: 32 x 32):
  * stability.stability_map over 200 speeds in (0, omega_max]: static sign, all roots of both states
    with eigenvectors (phase mode), the holding torques (drivability), the Floquet exponents near the
    combination speeds (issue 18), the prediction. Target: <= 1 s;
  * estimator.analysis_tables (what vibsync-sim and the node build at start-up: 2049 speeds of eq 4.2,
    49 speeds of eigenvalues per state);
  * baseline: stability_map called once per speed from a Python loop (20 speeds timed, scaled to 200).
"""
from __future__ import annotations

import argparse
import time

import benchlib
import numpy as np

from vibsync_ros.model import estimator, stability
from vibsync_ros.model.parameters import load_preset

SPEEDS = 200
LOOP_SPEEDS = 20
PRESETS = ("table1_5b_7c", "fig9_d")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats (best and median reported)")
    args = parser.parse_args()
    print(f"machine: {benchlib.machine()}; load average {benchlib.load_average()}")
    benchlib.require_fast_matches_reference()
    print("\n| preset | method | wall best [ms] | wall median [ms] | CPU best [ms] "
          "| the Python loop is slower by (CPU) |")
    print("|---|---|---|---|---|---|")
    summary = []
    for name in PRESETS:
        parameters = load_preset(name)
        grid = np.linspace(parameters.omega_max / SPEEDS, parameters.omega_max, SPEEDS)
        variants = iter([parameters.replace("loads", m_load_common=1e-12 * (i + 1)) for i in range(args.repeats)])
        table = benchlib.best_and_median(lambda: estimator.analysis_tables(next(variants)), args.repeats)
        best, median, cpu = benchlib.best_and_median(lambda: stability.stability_map(parameters, grid), args.repeats)
        few = grid[:: SPEEDS // LOOP_SPEEDS]
        start = time.thread_time()
        for w in few:
            stability.stability_map(parameters, np.array([w]))
        loop = (time.thread_time() - start) * SPEEDS / few.size
        rows = ((f"stability_map, {SPEEDS} speeds, vectorized", best, median, cpu),
                ("estimator.analysis_tables (start-up)", *table))
        for method, b, m, c in rows:
            print(f"| {name} | {method} | {b * 1e3:.1f} | {m * 1e3:.1f} | {c * 1e3:.1f} | {loop / c:.1f}x |")
        print(f"| {name} | stability_map per speed, Python loop ({LOOP_SPEEDS} timed, scaled) | | | "
              f"{loop * 1e3:.0f} | 1x |")
        summary.append((name, best, cpu))
    print()
    for name, best, cpu in summary:
        print(f"{name}: {SPEEDS}-speed stability map {best * 1e3:.0f} ms wall, {cpu * 1e3:.0f} ms CPU "
              f"(target <= 1 s: {'met' if best <= 1.0 else 'NOT met'}); load average {benchlib.load_average()}")


if __name__ == "__main__":
    main()
