"""Start-up time: imports plus loading (or compiling) the fast path's machine code, in fresh processes.

    PYTHONPATH=. python bench/bench_startup.py [--repeats 5]

Each figure is the wall time of a new Python process (interpreter start included) that
  * imports the model (vibsync_ros.model.simulation, numba included) and makes the first step;
  * runs ``vibsync-sim fig4 --duration 0.01 --quiet`` (python -m vibsync_ros.sim_cli): its whole
    start-up, the first step and 10 ms of simulated time.
"cold" uses an empty numba cache (NUMBA_CACHE_DIR in a new temporary folder: everything is
compiled), "warm" the same folder again (machine code loaded from disk). Target: warm
vibsync-sim start-up <= 1 s (issue 13; bench_sim_cli.py measures it against its baselines in one run).
The bare interpreter (python -c pass) is the baseline.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import benchlib

FIRST_STEP = ("import time; t0 = time.perf_counter(); "
              "from vibsync_ros.model.parameters import load_preset; "
              "from vibsync_ros.model.simulation import ConveyorSimulation; t1 = time.perf_counter(); "
              "sim = ConveyorSimulation(load_preset('table1_4')); sim.step(1); t2 = time.perf_counter(); "
              "print(f'{t1 - t0} {t2 - t1}')")
SIM_CLI = ["-m", "vibsync_ros.sim_cli", "fig4", "--duration", "0.01", "--quiet"]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run(arguments: list[str], cache: str) -> tuple[float, float, str]:
    """(wall time [s], CPU time user + system [s], stdout) of ``python arguments``, numba's cache in ``cache``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(benchlib.ROOT))
    cpu, start = _children_cpu(), time.perf_counter()
    done = subprocess.run([sys.executable, *arguments], env=env, cwd=benchlib.ROOT, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - start, _children_cpu() - cpu
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(arguments)} failed ({done.returncode}): {done.stderr.strip()[-500:]}")
    return wall, cpu, done.stdout


def first_step(cache: str) -> tuple[float, float, float, float]:
    """(process wall, process CPU, import wall, construction + first step wall) [s]."""
    wall, cpu, out = run(["-c", FIRST_STEP], cache)
    imports, step = (float(v) for v in out.split())
    return wall, cpu, imports, step


def row(name: str, runs: list[tuple]) -> str:
    """Markdown row: median wall, best wall, median CPU, and the median of any further columns."""
    columns = list(zip(*runs))
    extra = " | ".join(f"{statistics.median(c):.3f}" for c in columns[2:])
    return (f"| {name} | {statistics.median(columns[0]):.3f} | {min(columns[0]):.3f} | "
            f"{statistics.median(columns[1]):.3f} | {extra or ' | '} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="warm repeats (median and best reported)")
    args = parser.parse_args()
    print(f"machine: {benchlib.machine()}; load average {benchlib.load_average()}")
    benchlib.require_fast_matches_reference()
    bare = [run(["-c", "pass"], tempfile.gettempdir())[:2] for _ in range(args.repeats)]
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        cold = [first_step(cache)]
        warm = [first_step(cache) for _ in range(args.repeats)]
        try:
            cli = [run(SIM_CLI, cache)[:2] for _ in range(args.repeats)]
        except RuntimeError as error:
            cli = []
            print(f"vibsync-sim not runnable here: {error}")
    print(f"\nfresh processes, {args.repeats} warm repeats (cold: 1 run)\n")
    print("| process | wall [s] median | wall [s] best | CPU user+sys [s] median | imports [s] | "
          "construction + first step [s] |")
    print("|---|---|---|---|---|---|")
    print(row("python -c pass (baseline)", bare))
    print(row("import + first step, cold cache (compiles)", cold))
    print(row("import + first step, warm cache", warm))
    if cli:
        print(row("vibsync-sim fig4 --duration 0.01 --quiet, warm cache", cli))
    name, runs = ("vibsync-sim start-up", cli) if cli else ("import + first compiled step", warm)
    wall = statistics.median(r[0] for r in runs)
    cpu = statistics.median(r[1] for r in runs)
    print(f"\n{name} with a warm cache: {wall:.2f} s wall, {cpu:.2f} s CPU (target <= 1 s: "
          f"{'met' if wall <= 1.0 else 'NOT met'} on wall time at load average {benchlib.load_average()})")


if __name__ == "__main__":
    main()
