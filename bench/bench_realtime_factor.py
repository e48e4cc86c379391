"""Real-time factor of one conveyor (full 8-DOF model, drive, loads), fast path against its baselines.

    PYTHONPATH=. python bench/bench_realtime_factor.py [--repeats 7]

Scenario: Fig. 4 (Table 1 row "4", dM = 0.5 N m), 10 s from rest, inverter ramping to 157.08 rad/s.
Baselines measured in the same run: (a) scipy solve_ivp DOP853 (rtol 1e-8, atol 1e-10) on the plain
numpy right-hand side integrator.derivative; (b) the reference RK4 stepper (integrator.rk4_step).
Real-time factor = simulated seconds / wall seconds, one core (everything here is single-threaded).
"""
from __future__ import annotations

import argparse
import time

import benchlib
import numpy as np
from scipy.integrate import solve_ivp

from vibsync_ros.model import fast
from vibsync_ros.model.simulation import DEFAULT_DT, wrap_angle

DURATION = 10.0  # [s] simulated


def fast_run(dt: float, repeats: int):
    """Best/median wall time and best CPU time of 10 s on the fast path, stepped as step(n) in one call."""
    sim = benchlib.fig4_simulation("fast", dt)
    steps = round(DURATION / sim.dt)

    def run():
        sim.reset()
        sim.step(steps)

    run()  # warm (compiles on a cold cache)
    return (*benchlib.best_and_median(run, repeats), sim)


def fast_single_steps(seconds: float = 1.0) -> float:
    """Wall time per simulated second when stepping one dt per Python call (the node's pattern) [s]."""
    sim = benchlib.fig4_simulation("fast")
    sim.step(1)
    calls = round(seconds / sim.dt)
    start = time.perf_counter()
    for _ in range(calls):
        sim.step(1)
    return (time.perf_counter() - start) / seconds


def kernel_run(repeats: int) -> float:
    """Best wall time of 10 s through fast.rk4_steps directly (no ConveyorSimulation around it) [s]."""
    sim = benchlib.fig4_simulation("fast")
    work, steps = fast.new_work(), round(DURATION / sim.dt)

    def run():
        y = np.zeros_like(sim.y)
        fast.rk4_steps(y, 0.0, sim.setpoint, sim.rotor_loads, sim.packed, sim.dt, steps, work)

    run()
    return benchlib.best_and_median(run, repeats)[0]


def reference_run():
    sim = benchlib.fig4_simulation("reference")
    start = time.perf_counter()
    sim.step(round(DURATION / sim.dt))
    return time.perf_counter() - start, sim


def scipy_run():
    parameters = benchlib.fig4_parameters()
    sim = benchlib.fig4_simulation("reference")
    rhs = benchlib.plain_rhs(parameters, sim.packed, sim.rotor_loads)
    start = time.perf_counter()
    solution = solve_ivp(rhs, (0.0, DURATION), np.zeros_like(sim.y), method="DOP853", rtol=1e-8, atol=1e-10)
    return time.perf_counter() - start, solution


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats of the fast path (best is reported)")
    args = parser.parse_args()
    print(f"machine: {benchlib.machine()}; load average {benchlib.load_average()}")
    benchlib.require_fast_matches_reference()

    best, median, cpu, fast_sim = fast_run(DEFAULT_DT, args.repeats)
    best_2ms, _, _, _ = fast_run(2e-3, args.repeats)
    kernel = kernel_run(args.repeats)
    single = fast_single_steps()
    reference_wall, reference_sim = reference_run()
    scipy_wall, solution = scipy_run()
    alpha_scipy = wrap_angle(solution.y[7, -1] - solution.y[6, -1])
    alpha_fast = wrap_angle(fast_sim.y[7] - fast_sim.y[6])

    rows = [
        (f"fast: ConveyorSimulation.step({round(DURATION / DEFAULT_DT)}), dt = 1 ms (best of {args.repeats})", best),
        (f"fast: same, median of {args.repeats}", median),
        (f"fast: same, CPU time of the thread (best of {args.repeats})", cpu),
        ("fast: fast.rk4_steps kernel alone, dt = 1 ms (best)", kernel),
        ("fast: dt = 2 ms (best)", best_2ms),
        ("fast: step(1) per Python call, dt = 1 ms (node pattern)", single * DURATION),
        ("(b) reference stepper integrator.rk4_step, dt = 1 ms", reference_wall),
        (f"(a) scipy solve_ivp DOP853 rtol 1e-8 on integrator.derivative ({solution.nfev} evaluations)", scipy_wall),
    ]
    print(f"\nFig. 4 scenario, {DURATION:g} s simulated, one core\n")
    print("| path | wall for 10 s [s] | real-time factor | fast (best) is faster by |")
    print("|---|---|---|---|")
    for name, wall in rows:
        print(f"| {name} | {wall:.4g} | {DURATION / wall:,.0f}x | {wall / best:,.1f}x |")
    print(f"\nreal-time factor of one conveyor at dt = 1 ms: {DURATION / best:,.0f}x wall (best), "
          f"{DURATION / cpu:,.0f}x CPU (target >= 1000x: {'met' if DURATION / min(best, cpu) >= 1000 else 'NOT met'}; "
          f"load average {benchlib.load_average()})")
    alpha_reference = wrap_angle(reference_sim.y[7] - reference_sim.y[6])
    print(f"alpha at t = 10 s: fast {alpha_fast:+.6f} rad, reference {alpha_reference:+.6f}"
          f" rad, DOP853 {alpha_scipy:+.6f} rad"
          f" (|fast - DOP853| = {abs(wrap_angle(alpha_fast - alpha_scipy)):.1e} rad)")


if __name__ == "__main__":
    main()
