"""First start of the twin after an install against a later start: wall time to its "running" line (issue 22).

    PYTHONPATH=. python bench/bench_first_start.py [--rounds 3]

Each round gives numba a new, empty cache folder (NUMBA_CACHE_DIR: nothing compiled, as after
``pip install`` into a fresh venv) and starts the real entry point (python -m
vibsync_ros.ros.twin_node, free run, rerun off, on a ROS domain of its own, loopback only) twice:
the first start compiles (it is stopped once the compiled fast path and estimator are in the cache),
the second loads the machine code the first one cached. Each figure is the wall time from the process
start (interpreter start included) to the node's log line "conveyor twin ... running"; for the first
start also to the compiled code in the cache. The ratio first / later is the median over the rounds,
printed with the load average (a busy machine stretches both). Goal: <= 3.
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import benchlib

GOAL = 3.0
RUNNING = " running: dt = "
"""What the node's INFO line says once it steps (twin_node.ConveyorTwin)."""
COMPILED = ("fast.rk4_steps", "fast.outputs_into", "estimator.digest", "batch._advance", "lookahead._slip_time")
"""The twin's compiled entry points, its look-ahead's included: their index files in the cache show them compiled."""
TIMEOUT = 600.0  # [s] for one start
COMMAND = [sys.executable, "-m", "vibsync_ros.ros.twin_node", "--ros-args", "-p", "real_time_factor:=0.0",
           "-p", "rerun:=off"]


def start(cache: str, domain_id: int, wait_for_compile: bool) -> tuple[float, float]:
    """(wall time [s] to the twin's "running" line, to its compiled code in ``cache`` or nan) of one start."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=str(benchlib.ROOT))
    began = time.perf_counter()
    with tempfile.TemporaryFile("a+") as log:  # O_APPEND: the twin writes at the end whatever this reads
        process = subprocess.Popen(COMMAND, env=env, cwd=benchlib.ROOT, stdout=log, stderr=subprocess.STDOUT,
                                   text=True)
        try:
            running = _wait(lambda: RUNNING in _read(log), began, log)
            compiled = _wait(lambda: all(list(Path(cache).rglob(f"{name}-*.nbi")) for name in COMPILED), began,
                             log) if wait_for_compile else math.nan
        finally:
            process.terminate()
            process.wait(timeout=30)
    return running, compiled


def _read(log) -> str:
    log.seek(0)
    return log.read()


def _wait(condition, began: float, log) -> float:
    """Wall time [s] since ``began`` at which ``condition()`` holds (polled every 10 ms)."""
    while not condition():
        if time.perf_counter() - began > TIMEOUT:
            sys.exit(f"not done within {TIMEOUT:g} s; the twin said:\n{_read(log)[-2000:]}")
        time.sleep(0.01)
    return time.perf_counter() - began


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="rounds of (first start, later start)")
    args = parser.parse_args()
    print(f"machine: {benchlib.machine()}; load average {benchlib.load_average()} at the start")
    firsts, laters = [], []
    for round_ in range(args.rounds):
        domain_id = 100 + (os.getpid() + round_) % 100
        with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
            first, compiled = start(cache, domain_id, wait_for_compile=True)
            later, _ = start(cache, domain_id, wait_for_compile=False)
        firsts.append(first)
        laters.append(later)
        print(f"round {round_ + 1}: first start {first:.2f} s (compiled code in the cache at {compiled:.1f} s), "
              f"later start {later:.2f} s (load average {benchlib.load_average()})")
    ratio = statistics.median(f / s for f, s in zip(firsts, laters))
    print(f"\nmedians over {args.rounds} rounds: first start {statistics.median(firsts):.2f} s, later start "
          f"{statistics.median(laters):.2f} s; first / later {ratio:.2f} (goal <= {GOAL:g}: "
          f"{'met' if ratio <= GOAL else 'NOT met'}) at load average {benchlib.load_average()}")


if __name__ == "__main__":
    main()
