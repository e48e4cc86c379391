"""vibsync-sweep: runs per minute of the Fig. 5b study on 1 and 2 cores (scaling), local processes and Dask.

    PYTHONPATH=. python bench/bench_sweep.py [--study fig5b_speeds] [--dask] [--duration S]

Runs the whole study (config/sweeps/, default fig5b_speeds: 82 runs of 30 s) in this process
(one core), on 2 local processes, and with --dask on a Dask LocalCluster of 2 worker
processes; checks that all give the same rows and prints runs per minute, the speed-up over
one core, the CPU time (this process and its finished children; a Dask cluster's workers are
not counted) and the load average (a busy machine leaves fewer cores than it has).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import time

import benchlib

from vibsync_ros.sweep import load_study, run_study


def timed(study, **executor) -> tuple[float, float, list[dict]]:
    """(wall, CPU of this process and of its finished children [s], rows) of the whole study."""
    cpu, start = _cpu(), time.perf_counter()
    rows = run_study(study, **executor)
    return time.perf_counter() - start, _cpu() - cpu, rows


def _cpu() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--study", default="fig5b_speeds", help="shipped study name or study file")
    parser.add_argument("--dask", action="store_true", help="also on a Dask LocalCluster of 2 worker processes")
    parser.add_argument("--duration", type=float, help="every run this long [s] (default: the study's)")
    args = benchlib.start(__doc__, parser)
    study = load_study(args.study)
    if args.duration:
        study = dataclasses.replace(study, runs=tuple(
            dataclasses.replace(run, scenario={**run.scenario, "duration": args.duration}) for run in study.runs))
    simulated = sum(float(run.scenario["duration"]) for run in study.runs)
    results = [("in this process (1 core)", *timed(study, workers=1)),
               ("2 local processes", *timed(study, workers=2))]
    if args.dask:
        from distributed import LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
            results.append(("Dask LocalCluster, 2 worker processes",
                            *timed(study, scheduler=cluster.scheduler_address)))
    reference = results[0][3]
    print(f"\n{study.name}: {len(study.runs)} runs, {simulated:g} s simulated in all, {os.cpu_count()} cores\n")
    print("| executor | wall [s] | runs per minute | speed-up | CPU [s] | CPU per run [s] | same rows |")
    print("|---|---|---|---|---|---|---|")
    for name, wall, cpu, rows in results:
        print(f"| {name} | {wall:.2f} | {60 * len(rows) / wall:.0f} | {results[0][1] / wall:.2f}x | {cpu:.2f} | "
              f"{cpu / len(rows):.3f} | {'yes' if rows == reference else 'NO'} |")
    print(f"\nload average {benchlib.load_average()}")


if __name__ == "__main__":
    main()
