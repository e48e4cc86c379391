"""``vibsync-sweep``: a study of many runs of one scenario, one CSV row per run, in parallel (docs/sweeps.md).

``load_study`` / ``parse_study`` give a validated Study: every run's scenario mapping is built
(``axes``: every combination; ``samples``: a list) and parsed before the first run, or a StudyError
(a ParameterError) names the study key and the run. ``run_study`` runs them through
runner.run_scenario (the compiled path of vibsync-sim) on local processes or a Dask cluster and
returns one row per run (its varied values, then RESULT_COLUMNS) in the study's order; the rows do
not depend on the executor. ``csv_text`` writes them.
"""
from __future__ import annotations

import argparse
import contextlib
import copy
import itertools
import os
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping

import numpy as np

from .model import stability
from .model.parameters import SECTIONS, ParameterError, check_keys, config_dir, read_yaml

RESULT_COLUMNS = ("state", "predicted_state", "alpha", "omega", "phase_lag", "m_sync_max", "margin", "slip_count",
                  "lost_t", "lost_delta_m_load", "dynamic_stability", "motion")
"""Columns of a run's result after its varied values [-, -, rad, rad/s, rad, N m, N m, -, s, N m, -, -]."""

_STUDY_KEYS = ("description", "scenario", "axes", "samples", "compare")
COMPARISONS = ("held",)
"""Values of a study's ``compare`` key: "held" adds held_speeds.HELD_COLUMNS (a setpoint held from a start at it)."""
_AXIS_KEYS = ("name", "key", "values", "linspace")
_PARAMETER_SECTIONS = tuple(SECTIONS)
_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


class StudyError(ParameterError):
    """A study that cannot be run; the message names the key (and the run) and what is allowed."""


@dataclass(frozen=True)
class Run:
    """One run of a study: the values of its varied columns and the scenario mapping they make."""

    index: int
    values: tuple[tuple[str, Any], ...]      # (column, value) in the study's order
    scenario: dict
    base_dir: str                            # where the scenario's relative paths start
    compare: str = ""                        # "held": add held_speeds.HELD_COLUMNS


@dataclass(frozen=True)
class Study:
    name: str
    columns: tuple[str, ...]                 # the varied columns
    runs: tuple[Run, ...]
    description: str = ""
    compare: str = ""                        # see COMPARISONS


def sweeps_dir() -> Path:
    """config/sweeps of the installed package or source tree."""
    return config_dir() / "sweeps"


# --- the study file --------------------------------------------------------------------------

def load_study(name_or_path: str | Path) -> Study:
    """A shipped study by name (``"fig5b_speeds"``) or a study file by path, every run's scenario validated."""
    path = Path(name_or_path)
    if not path.is_file() and path.suffix == "" and len(path.parts) == 1:
        path = sweeps_dir() / f"{name_or_path}.yaml"
    if not path.is_file():
        shipped = ", ".join(sorted(p.stem for p in sweeps_dir().glob("*.yaml")))
        raise StudyError(f"no study file '{name_or_path}' (shipped studies: {shipped})")
    try:
        return parse_study(read_yaml(path), name=path.stem, base_dir=path.parent)
    except StudyError as error:
        raise StudyError(f"{path}: {error}") from None


def parse_study(data: Mapping[str, Any], name: str = "study", base_dir: Path | None = None) -> Study:
    """Validate a study mapping (the YAML's content); every run's scenario is parsed once here."""
    from .scenario import parse_scenario

    base_dir = base_dir or Path.cwd()
    check_keys(data, "", _STUDY_KEYS, error=StudyError)
    if "scenario" not in data:
        raise StudyError("missing key 'scenario' (a shipped scenario, a path or a scenario mapping)")
    if ("axes" in data) == ("samples" in data):
        raise StudyError("give 'axes' (every combination of their values) or 'samples' (a list of runs), one of them")
    comparison = str(data.get("compare", ""))
    if comparison and comparison not in COMPARISONS:
        raise StudyError(f"compare = {comparison!r}: allowed {', '.join(COMPARISONS)}")
    scenario, scenario_dir = _base_scenario(data["scenario"], base_dir)
    columns, points = _grid(data["axes"]) if "axes" in data else _samples(data["samples"])
    runs = []
    for index, point in enumerate(points):
        label = f"run {index} (" + ", ".join(f"{column} = {value!r}" for column, value, _ in point) + ")"
        mapping = copy.deepcopy(scenario)
        for _, value, keys in point:
            for key in keys:
                _assign(mapping, key, value, label)
        try:
            parse_scenario(mapping, name=f"{name}_{index}", base_dir=scenario_dir)
        except ParameterError as error:
            raise StudyError(f"{label}: {error}") from None
        runs.append(Run(index, tuple((column, value) for column, value, _ in point), mapping, str(scenario_dir),
                        comparison))
    return Study(name=name, columns=columns, runs=tuple(runs), description=str(data.get("description", "")),
                 compare=comparison)


def _base_scenario(given: Any, base_dir: Path) -> tuple[dict, Path]:
    """The base scenario's mapping and the folder its relative paths start from."""
    from .scenario import scenario_path

    if isinstance(given, Mapping):
        return dict(given), base_dir
    if not isinstance(given, str):
        raise StudyError(f"scenario = {given!r}: expected a shipped scenario name, a path or a scenario mapping")
    path = base_dir / given if (base_dir / given).is_file() else scenario_path(given)
    return read_yaml(path), path.parent


Point = list[tuple[str, Any, tuple[str, ...]]]
"""One run's (column, value, keys it sets) of every axis or sample key."""


def _grid(axes: Any) -> tuple[tuple[str, ...], list[Point]]:
    """The varied columns and every combination of the axes' values."""
    if not isinstance(axes, list) or not axes:
        raise StudyError("axes: expected a non-empty list of {key, values | linspace}")
    parsed = []
    for i, axis in enumerate(axes):
        where = f"axes[{i}]"
        if not isinstance(axis, Mapping):
            raise StudyError(f"{where}: expected a mapping with key and values (or linspace)")
        check_keys(axis, where, _AXIS_KEYS, error=StudyError)
        keys = _keys(axis.get("key"), f"{where}.key")
        if ("values" in axis) == ("linspace" in axis):
            raise StudyError(f"{where}: give 'values' (a list) or 'linspace' ([start, stop, number]), one of them")
        values = _values(axis["values"], f"{where}.values") if "values" in axis else \
            _linspace(axis["linspace"], f"{where}.linspace")
        parsed.append((str(axis.get("name", "+".join(keys))), keys, values))
    columns = tuple(column for column, _, _ in parsed)
    if len(set(columns)) < len(columns):
        raise StudyError(f"axes: the columns {', '.join(columns)} repeat a name; give each axis its own 'name'")
    return columns, [list(point) for point in
                     itertools.product(*[[(column, v, keys) for v in values] for column, keys, values in parsed])]


def _samples(samples: Any) -> tuple[tuple[str, ...], list[Point]]:
    """The varied columns (the samples' keys) and one point per sample."""
    if not isinstance(samples, list) or not samples or not all(isinstance(s, Mapping) and s for s in samples):
        raise StudyError("samples: expected a non-empty list of runs, each a mapping {key: value}")
    columns = tuple(dict.fromkeys(str(key) for sample in samples for key in sample))
    points = []
    for i, sample in enumerate(samples):
        missing = [c for c in columns if c not in sample]
        if missing:
            raise StudyError(f"samples[{i}]: missing {', '.join(missing)} (every sample gives the same keys)")
        points.append([(c, _values([sample[c]], f"samples[{i}].{c}")[0], _keys(c, f"samples[{i}]")) for c in columns])
    return columns, points


def _keys(key: Any, where: str) -> tuple[str, ...]:
    keys = key if isinstance(key, list) else [key]
    if not keys or not all(isinstance(k, str) and all(_SEGMENT.match(s) for s in k.split(".")) for k in keys):
        raise StudyError(f"{where} = {key!r}: expected a key such as conveyor.k_x, initial.phi2 or "
                         "setpoint[0].omega_s, or a list of them")
    return tuple(keys)


def _values(values: Any, where: str) -> list:
    if not isinstance(values, list) or not values:
        raise StudyError(f"{where}: expected a non-empty list of values")
    for value in values:
        pair = isinstance(value, list) and value and all(isinstance(v, (int, float)) for v in value)  # bools too
        if not pair and (isinstance(value, bool) or not isinstance(value, (int, float, str))):
            raise StudyError(f"{where}: {value!r} is not a number, a name or a per-rotor pair of numbers")
    return list(values)


def _linspace(spec: Any, where: str) -> list[float]:
    numbers = isinstance(spec, list) and len(spec) == 3 and \
        all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in spec)
    if not numbers:
        raise StudyError(f"{where} = {spec!r}: expected [start, stop, number of values]")
    start, stop, count = spec
    if not (float(count).is_integer() and 1 <= count <= 1_000_000):
        raise StudyError(f"{where}: the number of values {count!r} is out of range: allowed [1, 1000000], an integer")
    import numpy as np

    return np.linspace(start, stop, int(count)).tolist()


def _steps(key: str) -> list[str | int]:
    """'loads.delta_m_load[1].value' -> ['loads', 'delta_m_load', 1, 'value']."""
    steps: list[str | int] = []
    for segment in key.split("."):
        name, indices = _SEGMENT.match(segment).groups()
        steps += [name] + [int(i) for i in re.findall(r"\d+", indices)]
    return steps


def _assign(mapping: dict, key: str, value: Any, where: str) -> None:
    """Set ``key`` in a scenario mapping; a parameter ``section.name`` goes to its ``overrides``.

    Missing mappings on the way are made (overrides, initial); list entries must exist.
    """
    steps = _steps(key)
    if len(steps) == 2 and steps[0] in _PARAMETER_SECTIONS and isinstance(steps[1], str):
        steps = ["overrides"] + steps
    target: Any = mapping
    for depth, step in enumerate(steps):
        if isinstance(step, int) and not (isinstance(target, list) and step < len(target)) or \
                isinstance(step, str) and not isinstance(target, dict):
            reached = "".join(f"[{s}]" if isinstance(s, int) else f".{s}" for s in steps[:depth]).lstrip(".")
            raise StudyError(f"{where}: {key}: the scenario has no {reached or 'mapping'}"
                             + (f"[{step}]" if isinstance(step, int) else f" mapping to hold '{step}'"))
        if depth == len(steps) - 1:
            target[step] = value
        elif isinstance(step, str):
            target = target.setdefault(step, {})
        else:
            target = target[step]


# --- running ---------------------------------------------------------------------------------

def dynamic_stability(scenario, summary: dict) -> str:
    """"stable" or "unstable": the held final state at the final mean rotor speed by model/stability.py
    (its synchronous motion linearized, with the drive and the damping); "" when no state is held."""
    final = summary["final"]
    if final["state"] not in stability.STATES:
        return ""
    omega = 0.5 * (final["omega1"] + final["omega2"])
    stable = stability.state_stability(scenario.parameters, omega, final["state"]).stable
    return "stable" if bool(stable) else "unstable"


def run_point(run: Run) -> dict:
    """One run of a study: its result columns (RESULT_COLUMNS), on the compiled path of vibsync-sim."""
    from .runner import run_scenario
    from .scenario import parse_scenario

    scenario = parse_scenario(run.scenario, name=f"run_{run.index}", base_dir=Path(run.base_dir))
    blocks = []
    try:
        summary = run_scenario(scenario, observers=[blocks.append] if run.compare else ()).as_dict()
    except FloatingPointError:
        return dict.fromkeys(RESULT_COLUMNS, None) | {"state": "diverged"}
    extra = {}
    if run.compare == "held":
        from . import held_speeds
        extra = held_speeds.compare(scenario, np.concatenate(blocks))
    final, lost = summary["final"], summary["synchronism_lost"]
    return {"state": final["state"], "predicted_state": final["predicted_state"], "alpha": final["alpha"],
            "omega": 0.5 * (final["omega1"] + final["omega2"]), "phase_lag": final["phase_lag"],
            "m_sync_max": final["m_sync_max"], "margin": final["margin"], "slip_count": final["slip_count"],
            "lost_t": lost["t"] if lost else None, "lost_delta_m_load": lost["delta_m_load"] if lost else None,
            "dynamic_stability": dynamic_stability(scenario, summary), "motion": final["motion"]} | extra


def run_study(study: Study, workers: int | None = None, scheduler: str | None = None,
              progress: Callable[[int, int], None] = lambda done, total: None) -> list[dict]:
    """Rows (varied values, then RESULT_COLUMNS) of every run, in the study's order (``iter_study`` as a list)."""
    return list(iter_study(study, workers, scheduler, progress))


def iter_study(study: Study, workers: int | None = None, scheduler: str | None = None,
               progress: Callable[[int, int], None] = lambda done, total: None) -> Iterator[dict]:
    """The rows of ``run_study``, each as soon as its run and those before it have finished.

    ``scheduler``: the address of a Dask scheduler (tcp://host:8786); else ``workers`` local
    processes (default: all cores; 1: in this process).
    """
    runs = list(study.runs)
    if scheduler:
        results = _on_dask(scheduler, runs)
    elif (workers or os.cpu_count() or 1) == 1:
        results = map(run_point, runs)
    else:
        results = _on_processes(workers or os.cpu_count(), runs)
    for done, (run, result) in enumerate(zip(runs, results), start=1):
        yield {"run": run.index, **dict(run.values), **result}
        progress(done, len(runs))


def _on_processes(workers: int, runs: list[Run]) -> Iterable[dict]:
    """The runs on a pool of ``workers`` processes, forked (where the platform forks) from a warm parent.

    One time step of the first run here loads the compiled code and builds the estimator's
    tables (runner caches them per parameter set): forked workers inherit both instead of
    each spending ~0.5 s on them.
    """
    from concurrent.futures import ProcessPoolExecutor

    from .runner import run_scenario
    from .scenario import parse_scenario

    first = parse_scenario(runs[0].scenario, base_dir=Path(runs[0].base_dir))
    run_scenario(first.replace(duration=first.dt))
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_ctrl_c)
    try:
        yield from pool.map(run_point, runs)
    finally:        # Ctrl-C in the parent: the runs not started are cancelled, those running end on their own
        pool.shutdown(wait=False, cancel_futures=True)


def _ignore_ctrl_c() -> None:
    """A worker leaves Ctrl-C to the parent (which keeps the rows so far) instead of dying with a traceback."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _on_dask(address: str, runs: list[Run]) -> Iterable[dict]:
    try:
        from distributed import Client
    except ImportError as error:
        raise StudyError(f"--scheduler needs Dask distributed (pip install -e '.[cluster]'): {error}") from None
    with Client(address) as client:
        futures = client.map(run_point, runs, pure=False)
        for future in futures:
            yield future.result()


def csv_columns(study: Study) -> tuple[str, ...]:
    """The header of the study's CSV."""
    return ("run", *study.columns, *RESULT_COLUMNS, *(_held_columns() if study.compare else ()))


def csv_line(study: Study, row: dict) -> str:
    """One run's CSV line (numbers to 10 significant digits, as vibsync-sim), with its line end."""
    return _csv_line([_cell(row[column]) for column in csv_columns(study)])


def csv_text(study: Study, rows: list[dict]) -> str:
    """The study's CSV: a header, then one line per run."""
    return _csv_line(csv_columns(study)) + "".join(csv_line(study, row) for row in rows)


def _csv_line(cells) -> str:
    import csv
    import io

    out = io.StringIO()
    csv.writer(out).writerow(cells)
    return out.getvalue()


def _held_columns() -> tuple[str, ...]:
    from .held_speeds import HELD_COLUMNS

    return HELD_COLUMNS


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.10g}"
    if isinstance(value, list):   # a per-rotor pair, as YAML writes it
        return "[" + ", ".join(str(v).lower() if isinstance(v, bool) else _cell(v) for v in value) + "]"
    return str(value)


# --- command line ----------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vibsync-sweep",
        description="Run a study: one scenario over parameter axes or a list of samples, one CSV row per run, "
                    "in parallel on the local cores or on a Dask cluster.",
        epilog="A study file names a base scenario and 'axes' (every combination of their values) or "
               "'samples' (a list of runs); a key is a parameter section.name or a path into the scenario "
               "(initial.phi2, setpoint[0].omega_s). Format: docs/sweeps.md. Shipped studies: "
               + ", ".join(sorted(p.stem for p in sweeps_dir().glob("*.yaml")))
               + ". Exit codes: 0 done, 2 bad study or option, 130 interrupted.")
    parser.add_argument("study", metavar="STUDY", help="shipped study name (e.g. fig5b_speeds) or a study YAML file")
    parser.add_argument("--csv", metavar="OUT.csv", type=Path, help="write the rows here (default: standard output)")
    parser.add_argument("--workers", metavar="N", type=int, help="local processes (default: all cores; 1: no pool)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask scheduler (tcp://host:8786) instead")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.workers is not None and args.workers < 1:
        print(f"vibsync-sweep: error: --workers {args.workers} is out of range: allowed >= 1", file=sys.stderr)
        return 2
    written = agreeing = 0
    try:
        try:
            study = load_study(args.study)
            where = f"Dask scheduler {args.scheduler}" if args.scheduler else \
                f"{args.workers or os.cpu_count()} local process(es)"
            show = _progress(args.quiet)
            out = args.csv.open("w", newline="") if args.csv else sys.stdout
            started = time.perf_counter()
            with contextlib.ExitStack() as closing:
                if args.csv:
                    closing.enter_context(out)
                out.write(_csv_line(csv_columns(study)))
                for row in iter_study(study, args.workers, args.scheduler, show):
                    out.write(csv_line(study, row))      # a row as its run finishes: Ctrl-C keeps those done
                    out.flush()
                    written += 1
                    agreeing += bool(row.get("agrees"))
        except (ParameterError, OSError) as error:
            print(f"vibsync-sweep: error: {error}", file=sys.stderr)
            return 2
    except KeyboardInterrupt:
        kept = f"; the {written} finished run(s) are in {args.csv or 'the output'}" if written else ""
        print(f"vibsync-sweep: interrupted{kept}", file=sys.stderr)
        return 130
    if not args.quiet:
        wall = time.perf_counter() - started
        print(f"{study.name}: {written} runs in {wall:.3g} s ({60 * written / wall:.3g} runs per minute) "
              f"on {where}" + (f" -> {args.csv}" if args.csv else ""), file=sys.stderr)
        if study.compare:
            print(f"{study.name}: the prediction agrees with the simulated outcome in {agreeing} of {written} "
                  f"runs ({100 * agreeing / max(written, 1):.1f} %)", file=sys.stderr)
    return 0


def _progress(quiet: bool) -> Callable[[int, int], None]:
    """'run k of n' on stderr when it is a terminal."""
    if quiet or not sys.stderr.isatty():
        return lambda done, total: None

    def show(done: int, total: int) -> None:
        sys.stderr.write(f"\rrun {done} of {total}" + ("\n" if done == total else ""))
        sys.stderr.flush()

    return show


if __name__ == "__main__":
    sys.exit(main())
