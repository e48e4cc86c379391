"""vibsync-fit on a 120 s, 500 Hz run-down recording, on one core (issue 23: goal <= 60 s).

    PYTHONPATH=. python bench/bench_fit.py

Measured in one process: one simulated run of the recording (model/rundown.py, the unit of the fit's cost),
then the whole fit (calibration.fit) of a recording of a hidden machine (test_calibration's seed 0 draw)
with a real sensor's noise. Prints the fit's CPU and wall time, its count of simulated runs, and its
time as a ratio to one simulated run, with the load average.
"""
from __future__ import annotations

import os
import time

import benchlib
import numpy as np

from vibsync_ros import calibration as cal
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.rundown import simulate_imu
from vibsync_ros.scenario import load_scenario

RATE, DURATION = 500.0, 120.0
NOISE = np.array([0.05] * 3 + [0.002] * 3)


def recording(machine) -> cal.Recording:
    scenario = load_scenario("rundown")
    t = np.arange(0.0, DURATION, 1.0 / RATE)
    setpoint = np.array([scenario.setpoint_at(10.0 + ti) for ti in t])
    run = simulate_imu(machine, t, setpoint, delta_m_load=0.02)
    imu = run.imu + np.random.default_rng(1000).normal(size=run.imu.shape) * NOISE
    return cal.Recording(t, setpoint, imu, (0.0, 0.0, 0.0))


def main() -> None:
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})      # one core, as the goal says
    print(benchlib.machine())
    base = load_preset("table1_5b_7c")
    rng = np.random.default_rng(0)
    factors = [rng.uniform(0.75, 1.25) if ".k_" in k else rng.uniform(0.5, 2.0) if "damping" in k
               else rng.uniform(0.9, 1.1) for k in cal.DEFAULT_FIT]
    truth = cal.with_values(base, cal.DEFAULT_FIT,
                            [cal.value_of(base, k) * f for k, f in zip(cal.DEFAULT_FIT, factors)])
    data = recording(truth)                                          # also compiles the run
    started = time.perf_counter()
    simulate_imu(base, data.t, data.setpoint, delta_m_load=0.02)
    one_run = time.perf_counter() - started
    wall, cpu = time.perf_counter(), time.process_time()
    result = cal.fit(data, base)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    print(f"one simulated run of {DURATION:.0f} s at {RATE:.0f} Hz: {one_run:.2f} s")
    print(f"fit: {wall:.1f} s wall, {cpu:.1f} s CPU on one core, {result.simulations} simulated runs "
          f"({wall / one_run:.0f}x one run); goal <= 60 s; load average {benchlib.load_average()}")


if __name__ == "__main__":
    main()
