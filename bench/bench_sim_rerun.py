"""vibsync-sim with --rerun against the same run without it (issue 22, row 2: goal >= 0.3).

    PYTHONPATH=. python bench/bench_sim_rerun.py [--repeats 5] [--scenario fig9_a]

In this process, repeats interleaved so that the machine's load falls on both alike: the run as
``vibsync-sim SCENARIO --csv`` does it (runner.run_scenario, the CSV text of each block) and as
``vibsync-sim SCENARIO --csv --rerun FILE`` does it (the same, and each block of rows handed to the
Rerun logger, which writes a .rrd on its sender thread; the time includes ``close()``, the
recording complete on disk). Start-up (imports, the recording opened) is not part of either. It
prints the median wall and CPU time of each, the ratio of the speeds (plain / with --rerun) and
the load average.
"""
from __future__ import annotations

import argparse
import io
import statistics
import tempfile
import time
from pathlib import Path

import benchlib

from vibsync_ros import runner, sim_cli
from vibsync_ros.rerun_logger import RerunLogger
from vibsync_ros.scenario import load_scenario


def plain(scenario) -> tuple[float, float]:
    out = io.StringIO()
    cpu, start = time.process_time(), time.perf_counter()
    runner.run_scenario(scenario, [lambda rows: out.write(sim_cli.csv_text(rows))])
    return time.perf_counter() - start, time.process_time() - cpu


def with_rerun(scenario, path: Path) -> tuple[float, float]:
    out = io.StringIO()
    logger = RerunLogger.open(f"save:{path}", scenario.parameters, scenario.point_p)
    summary = runner.RunSummary(scenario)
    cpu, start = time.process_time(), time.perf_counter()
    runner.run_scenario(scenario, [lambda rows: out.write(sim_cli.csv_text(rows)),
                                   sim_cli.rerun_observer(logger, summary)], summary=summary)
    logger.close()
    return time.perf_counter() - start, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=5, help="interleaved repeats of both")
    parser.add_argument("--scenario", default="fig9_a")
    args = benchlib.start(__doc__, parser)
    scenario = load_scenario(args.scenario)
    loads = [benchlib.load_average()]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "run.rrd"
        with_rerun(scenario.replace(duration=1.0), path)          # warm: compiled code, tables, rerun
        runs = {"plain": [], "rerun": []}
        for _ in range(args.repeats):
            runs["plain"].append(plain(scenario))
            runs["rerun"].append(with_rerun(scenario, path))
        size = path.stat().st_size
    loads.append(benchlib.load_average())
    duration = scenario.duration
    print(f"\n{args.scenario}: {duration:g} s simulated, {args.repeats} interleaved repeats, medians\n")
    print("| run | wall [s] | real-time factor | CPU [s] (all threads) |")
    print("|---|---|---|---|")
    for name, label in (("plain", f"vibsync-sim {args.scenario} --csv"),
                        ("rerun", f"vibsync-sim {args.scenario} --csv --rerun FILE (to close())")):
        wall, cpu = (statistics.median(r[i] for r in runs[name]) for i in (0, 1))
        print(f"| {label} | {wall:.3f} | {duration / wall:,.0f}x | {cpu:.3f} |")
    ratio = statistics.median(r[0] for r in runs["plain"]) / statistics.median(r[0] for r in runs["rerun"])
    best = min(r[0] for r in runs["plain"]) / min(r[0] for r in runs["rerun"])
    print(f"\n--rerun runs at {ratio:.2f} of the speed without it (medians; best of each {best:.2f}); "
          f"goal >= 0.3: {'met' if ratio >= 0.3 else 'NOT met'}; recording {size / 1e6:.1f} MB; "
          f"load average {loads[0]} before, {loads[1]} after")


if __name__ == "__main__":
    main()
