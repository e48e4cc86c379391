"""Sign map of the synchronization function G (eq 3.3) over 10^6 speeds.

    PYTHONPATH=. python bench/bench_sign_map.py [--repeats 7]

Preset "5b, 7c" (Fig. 5b, Fig. 7), speeds uniform in (0, omega_max]. Timed:
  * analysis.desired_is_stable, the sign map as analysis.py exposes it (sgn G from the roots of
    G's numerator and denominator polynomials, cached per parameter set): with a new parameter set
    per call (roots computed) and with a repeated one (roots cached);
  * np.sign(analysis.synchronization_function(...)): G evaluated at every speed, vectorized;
  * baseline: synchronization_function called once per speed from a Python loop (10^4 speeds
    timed, scaled to 10^6).
The maps must agree (desired_is_stable == G > 0) away from the sign changes. Target: <= 50 ms.
"""
from __future__ import annotations

import argparse
import time

import benchlib
import numpy as np

from vibsync_ros.model import analysis
from vibsync_ros.model.parameters import load_preset

SPEEDS = 1_000_000
LOOP_SPEEDS = 10_000
PRESET = "table1_5b_7c"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats (best and median reported)")
    args = parser.parse_args()
    print(f"machine: {benchlib.machine()}; load average {benchlib.load_average()}")
    benchlib.require_fast_matches_reference()
    parameters = load_preset(PRESET)
    grid = np.linspace(parameters.omega_max / SPEEDS, parameters.omega_max, SPEEDS)
    g_map = lambda: np.sign(analysis.synchronization_function(parameters, grid))  # noqa: E731
    signs = g_map()
    best, median, cpu = benchlib.best_and_median(g_map, args.repeats)
    stable = analysis.desired_is_stable(parameters, grid)
    cached_best, cached_median, cached_cpu = benchlib.best_and_median(
        lambda: analysis.desired_is_stable(parameters, grid), args.repeats)
    variants = iter([parameters.replace("conveyor", k_y=parameters.conveyor.k_y * (1.0 + 1e-12 * (i + 1)))
                     for i in range(args.repeats)])
    fresh_best, fresh_median, fresh_cpu = benchlib.best_and_median(
        lambda: analysis.desired_is_stable(next(variants), grid), args.repeats)
    mismatched = grid[stable != (signs > 0)]

    few = grid[:: SPEEDS // LOOP_SPEEDS]
    start = time.perf_counter()
    loop_signs = np.array([np.sign(analysis.synchronization_function(parameters, float(w))) for w in few])
    loop = (time.perf_counter() - start) * SPEEDS / few.size
    if not np.array_equal(loop_signs, signs[:: SPEEDS // LOOP_SPEEDS]):
        raise SystemExit("the per-speed loop and the vectorized call disagree")

    changes = grid[1:][signs[1:] * signs[:-1] < 0]
    near_change = np.abs(mismatched[:, None] - changes[None, :]).min(axis=1) if changes.size else mismatched
    if mismatched.size and near_change.max() > 2 * (grid[1] - grid[0]):
        raise SystemExit(f"desired_is_stable disagrees with G > 0 at {mismatched.size} speeds away from a sign change")
    print(f"\npreset {PRESET}, {SPEEDS:,} speeds in (0, {parameters.omega_max:.2f}] rad/s; "
          f"sign changes near {', '.join(f'{w:.2f}' for w in changes)} rad/s; desired_is_stable == (G > 0) at all "
          f"but {mismatched.size} speeds (next to a sign change)\n")
    print("| method | 10^6 speeds: wall best [ms] | wall median [ms] | CPU best [ms] | "
          "the Python loop is slower by (wall) |")
    print("|---|---|---|---|---|")
    for name, b, m, c in (("desired_is_stable, new parameter set per call (roots computed)", fresh_best, fresh_median,
                           fresh_cpu),
                          ("desired_is_stable, same parameter set (roots cached)", cached_best, cached_median,
                           cached_cpu),
                          ("np.sign(synchronization_function), vectorized", best, median, cpu)):
        print(f"| {name} | {b * 1e3:.1f} | {m * 1e3:.1f} | {c * 1e3:.1f} | {loop / b:,.0f}x |")
    print(f"| Python loop, synchronization_function per speed (10^4 timed, scaled) | {loop * 1e3:,.0f} | | | 1x |")
    print(f"\nsign map of G over 10^6 speeds (desired_is_stable, roots computed): {fresh_best * 1e3:.1f} ms; "
          f"G evaluated everywhere: {best * 1e3:.1f} ms (target <= 50 ms: "
          f"{'met' if min(fresh_best, best) <= 0.05 else 'NOT met'})")


if __name__ == "__main__":
    main()
