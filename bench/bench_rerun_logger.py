"""Cost of the Rerun live view against the work of the node it runs in.

    PYTHONPATH=. python bench/bench_rerun_logger.py [--seconds 20] [--rates 100 1000] [--sinks save serve]

For each logging rate (samples per simulated second, the node's publish_rate) it simulates a
start-up the way the node does (step to the next publish, sample(), estimator update) and
then feeds those samples and statuses to ``RerunLogger.log``. It prints, per simulated second:
the node's model work, the logger's cost in the calling thread (wall time inside log(), what
the step loop pays) and in the whole process (CPU of all threads: the sender thread, rerun's
encoders, close()), and that CPU as a share of the real-time step budget (1 s of wall time per
simulated second at real_time_factor 1) and of the node's model work.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from vibsync_ros.model.estimator import SynchronizationEstimator
from vibsync_ros.model.parameters import DEFAULT_PRESET, load_preset
from vibsync_ros.model.simulation import ConveyorSimulation
from vibsync_ros.rerun_logger import RerunLogger


def simulate(seconds: float, rate: float):
    """Samples and statuses at ``rate`` over ``seconds``, and the model's wall time per sim second [s]."""
    simulation = ConveyorSimulation(load_preset(DEFAULT_PRESET), point_p=(0.0, 0.5, 0.0))
    steps = max(1, round(1.0 / (rate * simulation.dt)))
    estimator = SynchronizationEstimator(simulation.parameters, steps * simulation.dt)
    records = []
    start = time.perf_counter()
    for _ in range(round(seconds * rate)):
        simulation.step(steps)
        sample = simulation.sample()
        records.append((sample, estimator.update(sample)))
    return simulation, records, (time.perf_counter() - start) / seconds


def logging_cost(sink: str, simulation, records, seconds: float, repeats: int = 3) -> tuple[float, float]:
    """Best (caller's wall time in log(), process CPU time) per simulated second over ``repeats`` runs.

    The CPU time covers all threads (the sender thread and rerun's encoders) and close().
    """
    best_caller = best_cpu = float("inf")
    for _ in range(repeats):
        logger = RerunLogger.open(sink, simulation.parameters, simulation.point_p)
        caller, cpu = 0.0, time.process_time()
        for sample, status in records:
            start = time.perf_counter()
            logger.log(sample, status)
            caller += time.perf_counter() - start
        logger.close()
        best_caller = min(best_caller, caller / seconds)
        best_cpu = min(best_cpu, (time.process_time() - cpu) / seconds)
    return best_caller, best_cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated time [s]")
    parser.add_argument("--rates", type=float, nargs="+", default=[100.0, 1000.0], help="samples per sim second")
    parser.add_argument("--sinks", nargs="+", default=["save", "serve"])
    args = parser.parse_args()
    simulate(0.1, 100.0)                                  # warm-up (compiled fast path)
    with tempfile.TemporaryDirectory() as folder:
        for rate in args.rates:
            simulation, records, model = simulate(args.seconds, rate)
            print(f"rate {rate:g} Hz: model steps + sample() + estimator {model * 1e3:.1f} ms per sim second")
            for kind in args.sinks:
                sink = f"save:{Path(folder) / 'bench.rrd'}" if kind == "save" else kind
                caller, cpu = logging_cost(sink, simulation, records, args.seconds)
                print(f"  {kind:5s}: caller {caller / rate * 1e6:5.1f} us per log() "
                      f"({caller * 1e3:5.2f} ms per sim s); "
                      f"process CPU {cpu * 1e3:5.1f} ms per sim s = {100 * cpu:4.2f} % of the real-time budget, "
                      f"{100 * cpu / model:5.1f} % of the model work")


if __name__ == "__main__":
    main()
