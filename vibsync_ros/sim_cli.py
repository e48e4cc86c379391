"""``vibsync-sim``: run a scenario (scenario.py) faster than real time, write CSV, JSON, Rerun.

The run steps the full model in chunks of ``decimation`` steps; before each chunk it applies
the scenario's setpoint and loads, after it it takes one output sample, updates the
synchronization estimator with it and hands both to the observers (CSV writer, Rerun logger,
the summary). Exit codes: 0 done, 1 the model diverged, 2 bad scenario, option or output path.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path
from typing import Callable, Iterable

from .model.estimator import SynchronizationEstimator
from .model.parameters import ParameterError
from .model.simulation import InputError, Sample
from .scenario import Scenario, load_scenario, scenario_names

SYNCHRONIZED = ("desired", "undesired")

CSV_COLUMNS = ("t", "omega1", "omega2", "phi1", "phi2", "alpha", "x_c", "y_c", "z_c", "psi", "theta", "phi",
               "m_el1", "m_el2", "delta_m_load", "state", "omega_s", "setpoint", "m_sync_max", "margin",
               "phase_lag", "slip_count")
"""CSV columns [SI: s, rad/s, rad, m, N m]; body order as Sample.body (x_C, y_C, z_C, Psi, theta, phi)."""

Observer = Callable[[Sample, object], None]


class UsageError(Exception):
    """An option that cannot be honoured (exit code 2)."""


def csv_row(sample: Sample, status) -> list:
    """One CSV row in the order of CSV_COLUMNS."""
    numbers = (sample.t, *sample.omega, *sample.phi, sample.alpha, *sample.body, *sample.m_el,
               sample.delta_m_load)
    tail = (sample.omega_s, sample.setpoint, status.m_sync_max, status.margin, status.phase_lag)
    return [_fmt(v) for v in numbers] + [status.state] + [_fmt(v) for v in tail] + [int(status.slip_count)]


def _fmt(value: float) -> str:
    return f"{float(value):.10g}"


class RunSummary:
    """Observer that collects what the JSON summary reports: state changes, loss of synchronism, final values.

    The rotor speed of a state change is the estimator's (mean of both rotors, low-passed over
    a tenth of a second), free of the ripple within a revolution. Synchronism counts as lost
    when a locked state turns unsynchronized and the rotors then slip a full turn before they
    lock again; the loss is dated at the turn to unsynchronized. (A switch between the desired
    and the undesired state, Fig. 7, may pass through unsynchronized without a slip.)
    """

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.state_changes: list[dict] = []
        self.synchronism_lost: dict | None = None
        self._unlocked: dict | None = None  # the last turn from a locked state to unsynchronized
        self.last: tuple[Sample, object] | None = None
        self.wall_time = math.nan

    def __call__(self, sample: Sample, status) -> None:
        previous = self.last[1].state if self.last else None
        if previous is not None and status.state != previous:
            t = round(sample.t, 9)  # without the float error accumulated over many steps
            change = {"t": t, "omega": float(status.omega), "from": previous, "to": status.state,
                      "delta_m_load": sample.delta_m_load}
            self.state_changes.append(change)
            self._unlocked = change if status.state == "unsynchronized" and previous in SYNCHRONIZED else None
        slipped = self.last is not None and status.slip_count > self.last[1].slip_count
        if slipped and self._unlocked is not None and self.synchronism_lost is None:
            unlocked = self._unlocked
            self.synchronism_lost = {"t": unlocked["t"], "delta_m_load": unlocked["delta_m_load"],
                                     "omega": unlocked["omega"]}
        self.last = (sample, status)

    def as_dict(self) -> dict:
        sample, status = self.last
        scenario = self.scenario
        return {
            "scenario": scenario.name,
            "source": str(scenario.source) if scenario.source else None,
            "duration": scenario.duration, "dt": scenario.dt, "decimation": scenario.decimation,
            "final": {"t": round(sample.t, 9), "omega1": float(sample.omega[0]), "omega2": float(sample.omega[1]),
                      "alpha": sample.alpha, "state": status.state, "phase_lag": float(status.phase_lag),
                      "slip_count": int(status.slip_count), "delta_m_load": sample.delta_m_load},
            "state_changes": self.state_changes,
            "synchronism_lost": self.synchronism_lost,
            "wall_time_s": self.wall_time,
            "real_time_factor": sample.t / self.wall_time if self.wall_time > 0 else math.inf,
        }


def locked_switches(summary: dict, after: float = 0.0) -> list[tuple[float, str, str]]:
    """(speed, from, to) for each change between desired and undesired after ``after`` [s] in a summary (``as_dict``).

    The speed is the one at which the phase leaves the old locked state (the switch starts;
    the paper reads it off Fig. 7 the same way); a passage through "unsynchronized" on the way
    is part of the switch.
    """
    switches, locked, left_at = [], None, None
    for change in summary["state_changes"]:
        if change["from"] == locked:
            left_at = change["omega"]
        if change["to"] not in SYNCHRONIZED:
            continue
        if locked is not None and change["to"] != locked and change["t"] >= after:
            switches.append((left_at, locked, change["to"]))
        locked = change["to"]
    return switches


def run_scenario(scenario: Scenario, observers: Iterable[Observer] = ()) -> RunSummary:
    """Run ``scenario`` to its end; every output sample goes to the summary and the observers."""
    simulation = scenario.create_simulation()
    estimator = SynchronizationEstimator(scenario.parameters, scenario.output_interval)
    summary = RunSummary(scenario)
    targets = (summary, *observers)
    started = time.perf_counter()

    def emit() -> None:
        sample = simulation.sample()
        status = estimator.update(sample)
        for observe in targets:
            observe(sample, status)

    emit()
    steps_left = scenario.n_steps
    while steps_left > 0:
        chunk = min(scenario.decimation, steps_left)
        scenario.apply_inputs(simulation)
        simulation.step(chunk)
        steps_left -= chunk
        emit()
    summary.wall_time = time.perf_counter() - started
    return summary


# --- command line ------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vibsync-sim",
        description="Run a vibratory-conveyor scenario (the full 8-DOF model with its drive) faster than "
                    "real time and write its time series and a summary.",
        epilog="Shipped scenarios: " + ", ".join(_shipped()) + ". Scenario format: see vibsync_ros/scenario.py "
               "and README 'Reproducing the paper'. Exit codes: 0 done, 1 the model diverged, "
               "2 bad scenario, option or output path.")
    parser.add_argument("scenario", metavar="SCENARIO",
                        help="shipped scenario name (e.g. fig7) or path to a scenario YAML file")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--preset", metavar="P", help="use this shipped parameter preset instead of the "
                        "scenario's (its overrides still apply)")
    source.add_argument("--params", metavar="FILE", type=Path, help="use this parameter YAML file instead of the "
                        "scenario's (its overrides still apply)")
    parser.add_argument("--duration", metavar="S", type=float, help="simulated time [s] (default: the scenario's)")
    parser.add_argument("--dt", metavar="S", type=float, help="model step [s] (default: the scenario's, else 1e-3)")
    parser.add_argument("--decimation", metavar="N", type=int,
                        help="write every N-th step; inputs and the estimator are updated at the same rate "
                             "(default: the scenario's, else 10)")
    parser.add_argument("--csv", metavar="OUT.csv", type=Path,
                        help="time series, one row per output sample; columns: " + ", ".join(CSV_COLUMNS))
    parser.add_argument("--json", metavar="OUT.json", type=Path,
                        help="summary: final speeds and alpha, every state change (t, omega, from, to), when and "
                             "at which delta_m_load synchronism was lost, wall time, real-time factor")
    parser.add_argument("--rerun", metavar="OUT.rrd", type=Path,
                        help="Rerun recording of the run (needs rerun-sdk)")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return parser


def _shipped() -> list[str]:
    try:
        return scenario_names()
    except ParameterError:
        return []


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        scenario = load_scenario(args.scenario, preset=args.preset, parameter_file=args.params)
        scenario = scenario.replace(duration=args.duration, dt=args.dt, decimation=args.decimation)
        summary = _run_with_outputs(scenario, args)
    except (ParameterError, InputError, OSError, UsageError) as error:
        print(f"vibsync-sim: error: {error}", file=sys.stderr)
        return 2
    except FloatingPointError as error:
        print(f"vibsync-sim: {error}", file=sys.stderr)
        return 1
    if not args.quiet:
        _print_summary(summary)
    return 0


def _run_with_outputs(scenario: Scenario, args) -> dict:
    observers, closers = [], []
    try:
        if args.csv:
            handle = open(args.csv, "w", newline="")
            closers.append(handle.close)
            writer = csv.writer(handle)
            writer.writerow(CSV_COLUMNS)
            observers.append(lambda sample, status: writer.writerow(csv_row(sample, status)))
        if args.rerun:
            logger = _open_rerun(args.rerun, scenario)
            closers.append(logger.close)
            observers.append(logger.log)
        summary = run_scenario(scenario, observers).as_dict()
    finally:
        for close in reversed(closers):
            close()
    if args.json:
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _open_rerun(path: Path, scenario: Scenario):
    try:
        from .rerun_logger import RerunLogger  # optional: rerun-sdk may be missing
    except ImportError as error:
        raise UsageError(f"--rerun needs rerun-sdk (pip install 'rerun-sdk>=0.24'): {error}") from None
    logger = RerunLogger.open("save:" + str(path), scenario.parameters, scenario.point_p)
    if logger is None:
        raise UsageError(f"--rerun {path}: the Rerun recording could not be opened (is rerun-sdk installed?)")
    return logger


def _print_summary(summary: dict) -> None:
    final = summary["final"]
    print(f"{summary['scenario']}: {final['t']:.6g} s simulated in {summary['wall_time_s']:.3g} s "
          f"({summary['real_time_factor']:.3g}x real time)")
    print(f"final: omega1 = {final['omega1']:.5g} rad/s, omega2 = {final['omega2']:.5g} rad/s, "
          f"alpha = {final['alpha']:.4f} rad, state {final['state']}")
    for change in summary["state_changes"]:
        print(f"  t = {change['t']:9.3f} s  omega = {change['omega']:8.3f} rad/s  {change['from']} -> {change['to']}")
    lost = summary["synchronism_lost"]
    if lost:
        print(f"synchronism lost at t = {lost['t']:.3f} s with delta_m_load = {lost['delta_m_load']:.4g} N m")


if __name__ == "__main__":
    sys.exit(main())
