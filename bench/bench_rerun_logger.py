"""Cost of the Rerun live view per logged sample, against the cost of the model step it logs.

    PYTHONPATH=. python bench/bench_rerun_logger.py [--samples 5000] [--sinks save serve]

Prints, per sink: the wall time of ``RerunLogger.log`` in the calling thread (what the node's
step loop pays) and the process CPU time per sample (all threads, rerun's encoder included),
next to the wall time of one model step of DEFAULT_DT plus ``sample()``.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from vibsync_ros.model.parameters import DEFAULT_PRESET, load_preset
from vibsync_ros.model.simulation import ConveyorSimulation
from vibsync_ros.rerun_logger import RerunLogger


def simulate(count: int):
    """``count`` consecutive samples of a start-up, and the wall time of one step + sample [s]."""
    simulation = ConveyorSimulation(load_preset(DEFAULT_PRESET), point_p=(0.0, 0.5, 0.0))
    samples = []
    start = time.perf_counter()
    for _ in range(count):
        simulation.step(1)
        samples.append(simulation.sample())
    return simulation, samples, (time.perf_counter() - start) / count


def logging_cost(sink: str, simulation, samples, repeats: int = 3) -> tuple[float, float]:
    """Best (wall, process CPU) seconds per logged sample over ``repeats`` runs, close() included."""
    best_wall = best_cpu = float("inf")
    for _ in range(repeats):
        logger = RerunLogger.open(sink, simulation.parameters, simulation.point_p)
        wall, cpu = time.perf_counter(), time.process_time()
        for sample in samples:
            logger.log(sample, None)
        logger.close()
        best_wall = min(best_wall, (time.perf_counter() - wall) / len(samples))
        best_cpu = min(best_cpu, (time.process_time() - cpu) / len(samples))
    return best_wall, best_cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=5000)
    parser.add_argument("--sinks", nargs="+", default=["save", "serve"])
    args = parser.parse_args()
    simulation, samples, step_cost = simulate(args.samples)
    print(f"model step (dt = {simulation.dt * 1e3:g} ms) + sample(): {step_cost * 1e6:8.1f} us wall")
    with tempfile.TemporaryDirectory() as folder:
        for kind in args.sinks:
            sink = f"save:{Path(folder) / 'bench.rrd'}" if kind == "save" else kind
            wall, cpu = logging_cost(sink, simulation, samples)
            print(f"log() to {kind:6s}: {wall * 1e6:6.1f} us wall, {cpu * 1e6:6.1f} us CPU per sample "
                  f"({100 * wall / step_cost:4.1f} % / {100 * cpu / step_cost:4.1f} % of one step)")


if __name__ == "__main__":
    main()
