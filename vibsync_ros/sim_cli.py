"""``vibsync-sim``: run a scenario (scenario.py) faster than real time, write CSV, JSON, Rerun.

The run (runner.py) goes in compiled blocks of output samples: the model stepped by
``decimation`` steps with the scenario's setpoint, loads and faults, sampled, the synchronization
estimator updated; the CSV is written a block at a time, and with ``--rerun`` the Rerun logger
takes the same rows. With ``--mcap`` it goes one sample at a time (the recording takes a Sample,
a SyncStatus and the IMU's readings each; the Rerun logger then too). The options are parsed
before the model is imported, so that ``--help`` and option errors come at once. On a
terminal a progress line shows how far the run is. Ctrl-C ends the run after the current
block: the CSV keeps the rows so far and the JSON summary, marked ``interrupted``, describes them.
Exit codes: 0 done, 1 the model diverged, 2 bad scenario, option or output path, 130 interrupted.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import signal
import sys
import time
from pathlib import Path

PROGRESS_INTERVAL = 0.25  # [s] of wall time between updates of the progress line

CSV_COLUMNS = ("t", "omega1", "omega2", "phi1", "phi2", "alpha", "x_c", "y_c", "z_c", "psi", "theta", "phi",
               "m_el1", "m_el2", "delta_m_load", "state", "omega_s", "setpoint", "m_sync_max", "margin",
               "phase_lag", "slip_count")
"""CSV columns [SI: s, rad/s, rad, m, N m]; body order as Sample.body (x_C, y_C, z_C, Psi, theta, phi)."""


class UsageError(Exception):
    """An option that cannot be honoured (exit code 2)."""


def csv_row(sample, status) -> list:
    """One CSV row in the order of CSV_COLUMNS (the per-sample path)."""
    numbers = (sample.t, *sample.omega, *sample.phi, sample.alpha, *sample.body, *sample.m_el,
               sample.delta_m_load)
    tail = (sample.omega_s, sample.setpoint, status.m_sync_max, status.margin, status.phase_lag)
    return [_fmt(v) for v in numbers] + [status.state] + [_fmt(v) for v in tail] + [int(status.slip_count)]


def csv_preamble(scenario) -> str:
    """The CSV's first line: ``# `` and the run's provenance as JSON (scenario, its file, preset or parameter
    file, overrides), which ``vibsync-plot`` reads; CSV readers skip it as a comment (pandas: comment="#")."""
    return "# " + json.dumps({"vibsync-sim": scenario.provenance()}) + "\n"


def _fmt(value: float) -> str:
    return f"{float(value):.10g}"


def csv_text(rows) -> str:
    """The CSV lines of a block of rows (batch.ROW_FIELDS): the text that csv.writer makes of ``csv_row``."""
    from .csv_block import FLOAT, INTEGER, LABEL, format_rows
    from .model.batch import ROW
    from .model.estimator import STATES

    kinds = [LABEL if c == "state" else INTEGER if c == "slip_count" else FLOAT for c in CSV_COLUMNS]
    return format_rows(rows[:, [getattr(ROW, c) for c in CSV_COLUMNS]], kinds, STATES)


# --- command line ------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vibsync-sim",
        description="Run a vibratory-conveyor scenario (the full 8-DOF model with its drive) faster than "
                    "real time and write its time series and a summary.",
        epilog="Shipped scenarios: " + ", ".join(_shipped()) + ". A scenario file gives a preset (or "
               "parameter_file), duration, initial state, and setpoint, load and fault programs of step, "
               "ramp and staircase segments: "
               "docs/scenarios.md. A progress line shows on a terminal (not with --quiet). "
               "Ctrl-C stops the run: the CSV keeps the rows so far, the JSON is marked interrupted. "
               "Exit codes: 0 done, 1 the model diverged, 2 bad scenario, option or output path, 130 interrupted.")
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
                             "at which delta_m_load synchronism was lost, every fault (t, kind, rotor, value, the "
                             "look-ahead's outcome and margin at it and the static margin, what followed), "
                             "wall time, real-time factor")
    parser.add_argument("--rerun", metavar="OUT.rrd", type=Path,
                        help="Rerun recording of the run (needs rerun-sdk)")
    parser.add_argument("--mcap", metavar="OUT.mcap", type=Path,
                        help="ROS 2 MCAP recording of the run as the twin publishes it (ros2 bag, Foxglove, "
                             "vibsync-replay): state topics, trough/imu at the IMU's rate (parameters imu), "
                             "/diagnostics, speed_setpoint and load_torques, stamped on simulated time; needs "
                             "pip install 'vibsync_ros[record]' (docs/recording.md)")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors (no progress line either)")
    return parser


def _shipped() -> list[str]:
    """Names of the shipped scenarios, found without importing the model."""
    from .model.parameters import ParameterError, config_dir

    try:
        return sorted(p.stem for p in (config_dir() / "scenarios").glob("*.yaml"))
    except ParameterError:
        return []


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        from .model.parameters import ParameterError
        from .model.simulation import InputError
        from .scenario import load_scenario

        try:
            scenario = load_scenario(args.scenario, preset=args.preset, parameter_file=args.params)
            scenario = scenario.replace(duration=args.duration, dt=args.dt, decimation=args.decimation)
            for warning in () if args.quiet else scenario.warnings:
                print(f"vibsync-sim: warning: {warning}", file=sys.stderr)
            summary = _run_with_outputs(scenario, args)
        except (ParameterError, InputError, OSError, UsageError) as error:
            print(f"vibsync-sim: error: {error}", file=sys.stderr)
            return 2
        except FloatingPointError as error:
            print(f"vibsync-sim: {error}", file=sys.stderr)
            return 1
    except KeyboardInterrupt:  # before the run started (imports, tables)
        print("vibsync-sim: interrupted", file=sys.stderr)
        return 130
    if summary["interrupted"]:
        print(f"vibsync-sim: interrupted at t = {summary['final']['t']:g} s of {summary['duration']:g} s; "
              "the CSV and the JSON (marked interrupted) hold the run so far", file=sys.stderr)
        return 130
    if not args.quiet:
        _print_summary(summary)
    return 0


def _run_with_outputs(scenario, args) -> dict:
    from . import runner
    from .model.batch import ROW

    observers, closers = [], []
    progress = Progress(scenario.name, scenario.duration) if not args.quiet and sys.stderr.isatty() else None
    try:
        if args.csv:
            handle = open(args.csv, "w", newline="")
            closers.append(handle.close)
            handle.write(csv_preamble(scenario))
            csv.writer(handle).writerow(CSV_COLUMNS)
        if progress:
            closers.append(progress.close)
        with _ctrl_c_stops_the_run() as stop:
            if args.mcap:  # one Sample and SyncStatus per output sample, and the IMU's readings
                imu_observers = []
                if args.rerun:
                    logger = _open_rerun(args.rerun, scenario)
                    closers.append(logger.close)
                    observers.append(logger.log)
                recording = _open_mcap(args.mcap, scenario)
                closers.append(recording.close)
                observers.append(recording.on_sample)
                imu_observers.append(recording.on_imu)
                if args.csv:
                    writer = csv.writer(handle)
                    observers.insert(0, lambda sample, status: writer.writerow(csv_row(sample, status)))
                if progress:
                    observers.append(lambda sample, status: progress.show(sample.t))
                summary = runner.run_scenario_per_sample(scenario, observers, stop, imu_observers)
            else:          # compiled blocks of rows: the CSV, and the Rerun logger takes the same rows
                summary = runner.RunSummary(scenario)
                if args.csv:
                    observers.append(lambda rows: handle.write(csv_text(rows)))
                if args.rerun:
                    logger = _open_rerun(args.rerun, scenario)
                    closers.append(logger.close)
                    observers.append(rerun_observer(logger, summary))
                if progress:
                    observers.append(lambda rows: progress.show(rows[-1, ROW.t]))
                summary = runner.run_scenario(scenario, observers, stop, summary)
    finally:
        for close in reversed(closers):
            close()
    result = summary.as_dict()
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return result


@contextlib.contextmanager
def _ctrl_c_stops_the_run():
    """Within: Ctrl-C (SIGINT) sets a flag that the run reads between blocks; yields the test of that flag.

    So the run stops where its outputs are complete, instead of a KeyboardInterrupt in the
    middle of a block. Outside the main thread signals cannot be caught, and a process started
    with SIGINT ignored (a background job) keeps ignoring it: there Ctrl-C stays as it is.
    """
    pressed = []
    try:
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            raise ValueError("SIGINT is ignored")
        previous = signal.signal(signal.SIGINT, lambda number, frame: pressed.append(number))
    except ValueError:
        yield lambda: False
        return
    try:
        yield lambda: bool(pressed)
    finally:
        signal.signal(signal.SIGINT, previous)


class Progress:
    """One line on stderr, rewritten at most every PROGRESS_INTERVAL: simulated time, share done, speed."""

    def __init__(self, name: str, duration: float, stream=None):
        self.name, self.duration, self.stream = name, duration, stream or sys.stderr
        self.started = time.perf_counter()
        self._shown_at, self._width = -float("inf"), 0

    def show(self, t: float) -> None:
        now = time.perf_counter()
        if now - self._shown_at < PROGRESS_INTERVAL:
            return
        self._shown_at = now
        elapsed = now - self.started
        speed = f", {t / elapsed:,.0f}x real time" if elapsed > 0 else ""
        line = f"{self.name}: {t:,.1f} of {self.duration:,g} s simulated ({100 * t / self.duration:.0f} %){speed}"
        self.stream.write("\r" + line.ljust(self._width))
        self.stream.flush()
        self._width = len(line)

    def close(self) -> None:
        """Clears the line."""
        if self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()


def rerun_observer(logger, summary):
    """Hands each block of rows to the Rerun logger, with the faults that took effect before it."""
    shown = []

    def observe(rows) -> None:
        for record in summary.faults.records[len(shown):]:
            prediction = record["prediction"]
            maintenance = prediction["kind"] == "maintenance"
            margin = prediction["margin"] if maintenance else math.nan
            static = prediction["static_margin"] if maintenance and prediction["static_margin"] is not None \
                else math.nan
            logger.set_faults(record["active"], margin, t=record["t"], static_margin=static)
            shown.append(record)
        logger.log_rows(rows, summary.estimator.prediction)

    return observe


def _open_rerun(path: Path, scenario):
    try:
        from .rerun_logger import RerunLogger  # optional: rerun-sdk may be missing
    except ImportError as error:
        raise UsageError(f"--rerun needs rerun-sdk (pip install 'rerun-sdk>=0.24'): {error}") from None
    logger = RerunLogger.open("save:" + str(path), scenario.parameters, scenario.point_p)
    if logger is None:
        raise UsageError(f"--rerun {path}: the Rerun recording could not be opened (is rerun-sdk installed?)")
    return logger


def _open_mcap(path: Path, scenario):
    from .sim_recording import SimRecording

    try:
        return SimRecording(path, scenario)
    except ImportError as error:
        raise UsageError(str(error)) from None


def _print_summary(summary: dict) -> None:
    final = summary["final"]
    print(f"{summary['scenario']}: {final['t']:.6g} s simulated in {summary['wall_time_s']:.3g} s "
          f"({summary['real_time_factor']:.3g}x real time)")
    print(f"final: omega1 = {final['omega1']:.5g} rad/s, omega2 = {final['omega2']:.5g} rad/s, "
          f"alpha = {final['alpha']:.4f} rad, state {final['state']}")
    for _, line in sorted(summary_events(summary), key=lambda event: event[0]):
        print(line)
    lost = summary["synchronism_lost"]
    if lost:
        cause = lost.get("cause", {"kind": "load"})
        because = (f"after the fault {', '.join(cause['changes'])} at t = {cause['t']:.3f} s"
                   if cause["kind"] == "fault" else "the load exceeded M_sync,max")
        print(f"synchronism lost at t = {lost['t']:.3f} s: {because} (delta_m_load = {lost['delta_m_load']:.4g} N m)")


def summary_events(summary: dict) -> list[tuple[float, str]]:
    """(t, line) of every state change and fault step of a summary; the changes of one fault step in one line."""
    events = [(change["t"], f"  t = {change['t']:9.3f} s  omega = {change['omega']:8.3f} rad/s  "
                            f"{change['from']} -> {change['to']}") for change in summary["state_changes"]]
    steps: dict[float, list[dict]] = {}
    for fault in summary["faults"]:
        steps.setdefault(fault["t"], []).append(fault)
    for t, faults in steps.items():
        changes = ", ".join(f"{f['kind']}[{f['rotor']}] = {str(f['value']).lower()}" for f in faults)
        events.append((t, f"  t = {t:9.3f} s  fault {changes} ({_prediction_text(faults[0]['prediction'])}); "
                          f"{_followed_text(faults[0]['followed'])}"))
    return events


def _prediction_text(prediction: dict) -> str:
    if prediction["kind"] == "none":
        return "no prediction"
    return f"{prediction['kind']} margin {prediction['margin']:+.3f} N m, {prediction['expected']} expected"


def _followed_text(followed: dict) -> str:
    """What followed a fault step: the state, in step or out of step, which rotor ran down."""
    outcome = [followed["state"]]
    if followed["in_step"]:
        outcome.append("in step")
    elif followed["out_of_step_t"] is not None:
        outcome.append(f"out of step at {followed['out_of_step_t']:g} s")
    for rotor, t in enumerate(followed["ran_down_t"], 1):
        if t is not None:
            slips = followed.get("slips_until_ran_down")
            before = f" after {slips} slip(s); then alpha turns with the running rotor" if slips is not None else ""
            outcome.append(f"rotor {rotor} ran down at {t:g} s{before}")
    if not followed["in_step"] and not any(t is not None for t in followed["ran_down_t"]):
        outcome.append(f"{followed['slips']} slips")
    return f"until {followed['until']:g} s: {', '.join(outcome)}"


if __name__ == "__main__":
    sys.exit(main())
