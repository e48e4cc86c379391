"""vibsync-sim against the core it runs, and its start-up against a bare interpreter (issue 13, rows 1 and 2).

    PYTHONPATH=. python bench/bench_sim_cli.py [--repeats 5]

Measured in one run, repeats interleaved so that the machine's load falls on all alike:
  * core: fig9_a's 150 s as one ConveyorSimulation.step(150000) call in this process (dt = 1 ms,
    the compiled RK4 with the inputs held), best of the repeats: the bare core's real-time factor;
  * ``vibsync-sim fig9_a --csv --json``, a fresh process each, minus its start-up (the same
    with --duration 0.01): the end-to-end real-time factor, and its ratio to the core's
    (goal >= 0.5); the per-sample path of runner.run_scenario_per_sample in this process, as
    vibsync-sim ran before the compiled blocks, for comparison;
  * start-up: ``vibsync-sim fig9_a --duration 0.01 --csv --json`` (warm numba cache) against
    ``python -c pass`` and ``python -c "import numpy"`` (goal <= 1.0 s), and ``--help``.
Wall times are medians (start-up) and the difference of medians (end to end); the CPU time
of the processes (user + system) is the robust figure on a shared machine.
"""
from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import benchlib

from vibsync_ros.runner import run_scenario_per_sample
from vibsync_ros.scenario import load_scenario

SCENARIO = "fig9_a"


def process(arguments: list[str]) -> tuple[float, float]:
    """(wall, CPU user + system) [s] of ``python arguments`` in a fresh process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, *arguments], cwd=benchlib.ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(arguments)} failed ({done.returncode}): {done.stderr.strip()[-500:]}")
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def core_run(scenario) -> tuple[float, float]:
    """(wall, CPU of this thread) [s] of the scenario's steps in one compiled call."""
    simulation = scenario.create_simulation()
    cpu, start = time.thread_time(), time.perf_counter()
    simulation.step(scenario.n_steps)
    return time.perf_counter() - start, time.thread_time() - cpu


def median(runs, index: int) -> float:
    return statistics.median(run[index] for run in runs)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=5, help="interleaved repeats of every measurement")
    args = benchlib.start(__doc__, parser)
    scenario = load_scenario(SCENARIO)
    with tempfile.TemporaryDirectory() as folder:
        outputs = ["--csv", str(Path(folder) / "run.csv"), "--json", str(Path(folder) / "run.json"), "--quiet"]
        full = ["-m", "vibsync_ros.sim_cli", SCENARIO, *outputs]
        startup = full[:3] + ["--duration", "0.01"] + outputs
        commands = {"full": full, "startup": startup, "help": ["-m", "vibsync_ros.sim_cli", "--help"],
                    "pass": ["-c", "pass"], "numpy": ["-c", "import numpy"]}
        process(startup)  # fills the numba cache if it is cold
        runs = {name: [] for name in (*commands, "core")}
        for _ in range(args.repeats):
            runs["core"].append(core_run(scenario))
            for name, command in commands.items():
                runs[name].append(process(command))
    per_sample_start = time.perf_counter()
    run_scenario_per_sample(scenario)
    per_sample_wall = time.perf_counter() - per_sample_start

    duration = scenario.duration
    core_wall, core_cpu = min(r[0] for r in runs["core"]), min(r[1] for r in runs["core"])
    end_to_end = median(runs["full"], 0) - median(runs["startup"], 0)
    end_to_end_cpu = median(runs["full"], 1) - median(runs["startup"], 1)
    print(f"\n{SCENARIO}: {duration:g} s simulated, dt = {scenario.dt:g} s, {args.repeats} interleaved repeats\n")
    print("| path | wall [s] | real-time factor | of the core's | CPU [s] | RTF on CPU | of the core's |")
    print("|---|---|---|---|---|---|---|")
    for name, wall, cpu in (("core: ConveyorSimulation.step(150000), best", core_wall, core_cpu),
                            (f"vibsync-sim {SCENARIO} --csv --json, minus start-up (medians)", end_to_end,
                             end_to_end_cpu),
                            ("per-sample path (run_scenario_per_sample, the former vibsync-sim), in process",
                             per_sample_wall, per_sample_wall)):
        print(f"| {name} | {wall:.3f} | {duration / wall:,.0f}x | {core_wall / wall:.2f} | {cpu:.3f} | "
              f"{duration / cpu:,.0f}x | {core_cpu / cpu:.2f} |")
    print("\n| process | wall [s] median | wall [s] best | CPU [s] median | wall / python -c pass | "
          "wall / import numpy |")
    print("|---|---|---|---|---|---|")
    bare, numpy_only = median(runs["pass"], 0), median(runs["numpy"], 0)
    for name, key in (("python -c pass", "pass"), ('python -c "import numpy"', "numpy"),
                      ("vibsync-sim --help", "help"), (f"vibsync-sim {SCENARIO} --duration 0.01 --csv --json",
                                                       "startup")):
        wall = median(runs[key], 0)
        print(f"| {name} | {wall:.3f} | {min(r[0] for r in runs[key]):.3f} | {median(runs[key], 1):.3f} | "
              f"{wall / bare:.1f} | {wall / numpy_only:.1f} |")
    ratio, start_wall = core_wall / end_to_end, median(runs["startup"], 0)
    print(f"\nend to end: {ratio:.2f} of the core's real-time factor "
          f"(goal >= 0.5: {'met' if ratio >= 0.5 else 'NOT met'}"
          f"; on CPU time {core_cpu / end_to_end_cpu:.2f}); start-up {start_wall:.2f} s wall, "
          f"{median(runs['startup'], 1):.2f} s CPU (goal <= 1.0 s: {'met' if start_wall <= 1.0 else 'NOT met'}); "
          f"load average {benchlib.load_average()}")


if __name__ == "__main__":
    main()
