"""What the twin's look-ahead costs (issue 18 §4-5): node CPU at real_time_factor 1 with the look-ahead on (the
forecast every forecast_period, each motor's sudden-trip outlook every trip_lookahead_period while held) against
the same node with lookahead:=false, in one run.

    PYTHONPATH=. python bench/bench_lookahead_cpu.py [--seconds 40] [--rounds 2]

As bench_node_cpu.py (its ``measure``): each program on its own ROS domain, measured alone by its CPU time over
``--seconds`` of wall time from WARM_UP after its first rotor_states message (the start-up to 50 Hz is over and the
pair is held desired, so the trip look-aheads run), the two taking turns for ``--rounds`` rounds; medians, the load
average at the start and the end. Goal (issue 18): on / off <= 1.2.
"""
from __future__ import annotations

import argparse
import os
import statistics

import benchlib
from bench_node_cpu import PROGRAMS, measure

GOAL = 1.2
WARM_UP = 10.0
"""[s] after the first message: the default preset reaches 50 Hz and is held desired by ~7 s."""
NODE = PROGRAMS["conveyor_twin node"]
VARIANTS = {"look-ahead on": NODE, "look-ahead off": [*NODE, "-p", "lookahead:=false"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=40.0, help="measurement window per program [s] (wall); "
                        "longer than trip_lookahead_period (30 s), so that each window holds a trip look-ahead")
    parser.add_argument("--rounds", type=int, default=2, help="interleaved rounds of the two programs")
    args = parser.parse_args()
    print(f"machine: {benchlib.machine()}; load average {benchlib.load_average()} at the start")
    benchlib.require_fast_matches_reference()
    shares = {name: [] for name in VARIANTS}
    for round_ in range(args.rounds):
        for index, (name, command) in enumerate(VARIANTS.items()):
            domain = 100 + (os.getpid() + 2 * round_ + index) % 100
            shares[name].append(measure(command, args.seconds, domain, WARM_UP)[0])
    print(f"load average {benchlib.load_average()} at the end; {args.rounds} rounds of {args.seconds:g} s each\n")
    print("| node | CPU [% of one core], median (min-max) |")
    print("|---|---|")
    for name, runs in shares.items():
        print(f"| {name} | {statistics.median(runs):.2f} ({min(runs):.2f}-{max(runs):.2f}) |")
    ratio = statistics.median(shares["look-ahead on"]) / statistics.median(shares["look-ahead off"])
    print(f"\non / off: {ratio:.2f} (goal <= {GOAL:g}: {'met' if ratio <= GOAL else 'NOT met'})")


if __name__ == "__main__":
    main()
