"""First start of the twin after an install against a later start: wall time to its "running" line (issue 22).

    PYTHONPATH=. python bench/bench_first_start.py [--rounds 3]

Each round gives numba a new, empty cache folder (NUMBA_CACHE_DIR: nothing compiled, as after
``pip install`` into a fresh venv) and starts the real entry point (python -m
vibsync_ros.ros.twin_node, free run, rerun off, on a ROS domain of its own, loopback only) twice:
the first start compiles, the second loads the machine code the first one cached. Each figure is
the wall time from the process start (interpreter start included) to the node's log line
"conveyor twin ... running". The ratio first / later is the median over the rounds, printed with
the load average (a busy machine stretches both). Goal: <= 3.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import benchlib

GOAL = 3.0
RUNNING = " running: dt = "
"""What the node's INFO line says once it steps (twin_node.ConveyorTwin)."""
TIMEOUT = 180.0  # [s] for one start
COMMAND = [sys.executable, "-m", "vibsync_ros.ros.twin_node", "--ros-args", "-p", "real_time_factor:=0.0",
           "-p", "rerun:=off"]


def time_to_running(cache: str, domain_id: int) -> float:
    """Wall time [s] from starting the twin with numba's cache in ``cache`` to its "running" line."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=str(benchlib.ROOT))
    start = time.perf_counter()
    process = subprocess.Popen(COMMAND, env=env, cwd=benchlib.ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        for line in process.stdout:
            lines.append(line)
            if RUNNING in line:
                return time.perf_counter() - start
            if time.perf_counter() - start > TIMEOUT:
                break
        sys.exit(f"no 'running' line within {TIMEOUT:g} s; the twin said:\n{''.join(lines)[-2000:]}")
    finally:
        process.terminate()
        process.wait(timeout=30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="rounds of (first start, later start)")
    args = parser.parse_args()
    print(f"machine: {benchlib.machine()}; load average {benchlib.load_average()} at the start")
    firsts, laters = [], []
    for round_ in range(args.rounds):
        domain_id = 100 + (os.getpid() + round_) % 100
        with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
            firsts.append(time_to_running(cache, domain_id))
            laters.append(time_to_running(cache, domain_id))
        print(f"round {round_ + 1}: first start {firsts[-1]:.2f} s, later start {laters[-1]:.2f} s "
              f"(load average {benchlib.load_average()})")
    first, later = statistics.median(firsts), statistics.median(laters)
    ratio = statistics.median(f / s for f, s in zip(firsts, laters))
    print(f"\nmedians over {args.rounds} rounds: first start {first:.2f} s, later start {later:.2f} s; "
          f"first / later {ratio:.2f} (goal <= {GOAL:g}: {'met' if ratio <= GOAL else 'NOT met'}) "
          f"at load average {benchlib.load_average()}")


if __name__ == "__main__":
    main()
