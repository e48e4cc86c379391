"""Scenario files: a parameter set, an initial state and input programs over time (format: docs/scenarios.md).

``load_scenario`` (a shipped name or a path) and ``parse_scenario`` (a mapping) give a validated,
immutable ``Scenario``: every key checked, every number in its allowed range, or a ScenarioError (a
ParameterError) naming the key path (``setpoint[2].t``) and the range. ``vibsync-sim`` and the
twin's scenario player read scenarios through them.

Contracts of a Scenario: ``setpoint_at``, ``loads_at`` and ``parameters_at`` give the inputs at a
time (programs start from the parameter set's values and apply their segments in time order);
``apply_inputs`` sets them on a simulation at its time, ``create_simulation`` gives one in the
initial state (``InitialState.apply``, through ConveyorSimulation.set_state) with the inputs of t = 0.
"""
from __future__ import annotations

import bisect
import copy
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .model import analysis
from .model.drive import frequency_to_omega_s, hz_typed_as_rad_s
from .model.equations import N_DOF, PHI1, PHI2
from .model.parameters import (
    DEFAULT_PRESET,
    ROTORS,
    FaultParameters,
    ParameterError,
    Parameters,
    check_keys,
    check_value,
    config_dir,
    from_dict,
    load_file,
    load_preset,
    located,
    read_yaml,
    to_dict,
)
from .model.simulation import DEFAULT_DT, LOAD_LIMIT, N_STATE, ConveyorSimulation

DEFAULT_DECIMATION = 10
DURATION_RANGE = (0.0, 1e6)     # [s], lower bound open
TIME_RANGE = (0.0, 1e6)         # [s] segment times
DT_RANGE = (1e-6, 1e-2)         # [s], as ConveyorSimulation
DECIMATION_RANGE = (1, 1_000_000)
ANGLE_RANGE = (-1e6, 1e6)       # [rad]
INITIAL_BODY = ("rest", "orbit")  # initial.body: at equilibrium, or on the analysis orbit
ROTOR_SPEED_RANGE = (0.0, 1e4)  # [rad/s]
POINT_RANGE = (-100.0, 100.0)   # [m]

_TOP_KEYS = ("description", "preset", "parameter_file", "overrides", "duration", "dt", "decimation",
             "point_p", "initial", "setpoint", "loads", "faults")
_LOAD_CHANNELS = ("delta_m_load", "m_load_common")
FAULT_FIELDS = tuple(f.name for f in dataclasses.fields(FaultParameters))
"""What a fault step may set (parameters.FaultParameters), per rotor."""


class ScenarioError(ParameterError):
    """A scenario that cannot be used; the message names the key path and the allowed range."""


# --- programs ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Segment:
    """One piece of an input program; ``kind`` is "step", "ramp" or "staircase"."""

    kind: str
    start: float                    # [s] t (step, staircase) or t0 (ramp)
    value: float                    # target (step, ramp) or first level (staircase)
    end: float | None = None        # [s] t1 of a ramp
    increment: float = 0.0          # staircase: added every period
    period: float = math.inf        # [s] staircase
    count: int | None = None        # staircase levels, None: unlimited

    @property
    def finish(self) -> float:
        """Time of the last change this segment makes [s] (inf: an unlimited staircase)."""
        if self.kind == "ramp":
            return self.end
        if self.kind == "staircase":
            return math.inf if self.count is None else self.start + (self.count - 1) * self.period
        return self.start

    def value_at(self, t: np.ndarray, before: np.ndarray) -> np.ndarray:
        """Values at the times ``t`` >= start, given the values ``before`` the segment began (arrays)."""
        if self.kind == "step":
            return np.full_like(t, self.value)
        if self.kind == "ramp":
            rising = before + (self.value - before) * (t - self.start) / (self.end - self.start)
            return np.where(t >= self.end, self.value, rising)
        level = np.floor((t - self.start) / self.period + 1e-9)
        if self.count is not None:
            level = np.minimum(level, self.count - 1)
        return self.value + level * self.increment


@dataclass(frozen=True)
class Program:
    """A piecewise input over time: an initial value and ordered segments."""

    initial: float
    segments: tuple[Segment, ...] = ()

    def at(self, t):
        """Value at time t [s]; for an array of times (vibsync-sim evaluates a block at once), an array."""
        times = np.asarray(t, float)
        value = np.full_like(times, self.initial)
        for segment in self.segments:
            started = times >= segment.start
            if not started.any():
                break
            value = np.where(started, segment.value_at(times, value), value)
        return float(value) if value.ndim == 0 else value


@dataclass(frozen=True)
class FaultStep:
    """One step of a fault program: from time t on, the faults are ``faults`` (every field, both rotors)."""

    t: float                        # [s]
    faults: FaultParameters


@dataclass(frozen=True)
class FaultProgram:
    """The faults over time: the parameter set's faults, then steps in time order."""

    initial: FaultParameters = FaultParameters()
    steps: tuple[FaultStep, ...] = ()

    def at(self, t: float) -> FaultParameters:
        """The faults in effect at time t [s] (those of the last step at or before t)."""
        index = bisect.bisect_right([step.t for step in self.steps], t)
        return self.steps[index - 1].faults if index else self.initial


# --- the scenario ------------------------------------------------------------------------

@dataclass(frozen=True)
class InitialState:
    """State at t = 0. Body at rest at equilibrium, or with ``body = "orbit"`` on the synchronous orbit that
    analysis.general_steady_state gives for the rotors' phase difference and mean speed (damped, with the drive);
    rotors at rest unless speeds are given."""

    phi1: float = 0.0      # [rad] rotor 1 angle relative to the trough
    phi2: float = 0.0      # [rad] rotor 2 angle (alpha = phi2 - phi1)
    omega1: float = 0.0    # [rad/s] rotor 1 speed relative to the trough
    omega2: float = 0.0    # [rad/s]
    omega_s: float = 0.0   # [rad/s] inverter output (synchronous speed) at t = 0
    body: str = "rest"     # "rest" or "orbit"

    def apply(self, simulation: ConveyorSimulation) -> None:
        """Reset ``simulation`` and put it in this state (t = 0)."""
        simulation.reset()
        y = np.zeros(N_STATE)
        y[PHI1], y[PHI2] = self.phi1, self.phi2
        y[N_DOF + PHI1], y[N_DOF + PHI2] = self.omega1, self.omega2
        if self.body == "orbit":
            y[:PHI1], y[N_DOF:N_DOF + PHI1] = self.orbit(simulation.parameters)
        simulation.set_state(dataclasses.replace(simulation.state(), y=y, omega_s=self.omega_s))

    def orbit(self, parameters: Parameters) -> tuple[np.ndarray, np.ndarray]:
        """Body position and velocity (x_C .. phi) at t = 0 on the synchronous orbit: q = Re[A e^{i phi1}],
        A = general_steady_state at the mean speed and alpha = phi2 - phi1 (0 where it cannot be computed)."""
        omega = 0.5 * (self.omega1 + self.omega2)
        amplitudes = analysis.general_steady_state(parameters, omega, self.phi2 - self.phi1, damping=True)
        turn = amplitudes * np.exp(1j * self.phi1)
        if not np.all(np.isfinite(turn)):
            return np.zeros(PHI1), np.zeros(PHI1)
        return np.real(turn), np.real(1j * omega * turn)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: parameters, timing, initial state and input programs."""

    name: str
    parameters: Parameters
    duration: float                               # [s]
    dt: float = DEFAULT_DT                        # [s]
    decimation: int = DEFAULT_DECIMATION          # output every n-th step
    initial: InitialState = InitialState()
    setpoint: Program = Program(0.0)              # [rad/s] synchronous speed
    delta_m_load: Program = Program(0.0)          # [N m] eq 4.5
    m_load_common: Program = Program(0.0)         # [N m]
    faults: FaultProgram = FaultProgram()         # from parameters.faults
    point_p: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m]
    description: str = ""
    source: Path | None = field(default=None, compare=False)
    preset: str | None = field(default=None, compare=False)           # the shipped preset of the parameters,
    parameter_file: str | None = field(default=None, compare=False)   # or their file; overrides on top
    overrides: dict = field(default_factory=dict, compare=False)
    warnings: tuple = field(default=(), compare=False)             # what looks mistyped (drive.hz_typed_as_rad_s)

    def provenance(self) -> dict:
        """Where the run comes from, for its CSV and JSON: scenario name and file, preset or parameter file,
        overrides (``parameters_from`` makes the parameters again from it)."""
        return {"scenario": self.name, "source": str(self.source) if self.source else None, "preset": self.preset,
                "parameter_file": self.parameter_file, "overrides": self.overrides}

    def setpoint_at(self, t: float) -> float:
        """Inverter setpoint at time t as synchronous speed [rad/s]."""
        return self.setpoint.at(t)

    def loads_at(self, t: float) -> tuple[float, float]:
        """(delta_m_load, m_load_common) at time t [N m] (eq 4.5)."""
        return self.delta_m_load.at(t), self.m_load_common.at(t)

    def parameters_at(self, t: float) -> Parameters:
        """The parameter set with the faults in effect at time t [s]."""
        faults = self.faults.at(t)
        return self.parameters if faults == self.parameters.faults else dataclasses.replace(self.parameters,
                                                                                          faults=faults)

    @property
    def n_steps(self) -> int:
        """Model steps in the whole run."""
        return max(1, round(self.duration / self.dt))

    @property
    def output_interval(self) -> float:
        """Time between output samples [s]."""
        return self.dt * self.decimation

    def apply_inputs(self, simulation: ConveyorSimulation) -> None:
        """Set the setpoint and loads of ``simulation`` to their program values at its time."""
        t = round(simulation.t, 9)  # absorbs the float error that t accumulates over many steps
        simulation.set_speed_setpoint(self.setpoint_at(t))
        simulation.set_loads(*self.loads_at(t))

    def create_simulation(self) -> ConveyorSimulation:
        """A simulation in the initial state with the inputs of t = 0 applied."""
        simulation = ConveyorSimulation(self.parameters, self.dt, self.point_p)
        self.initial.apply(simulation)
        self.apply_inputs(simulation)
        return simulation

    def replace(self, **changes: Any) -> "Scenario":
        """A copy with duration, dt or decimation changed, validated like the file."""
        allowed = ("duration", "dt", "decimation")
        unknown = sorted(set(changes) - set(allowed))
        if unknown:
            raise ScenarioError(f"cannot replace {', '.join(unknown)}; allowed: {', '.join(allowed)}")
        checked = {key: _CHECKS[key](value, key) for key, value in changes.items() if value is not None}
        return dataclasses.replace(self, **checked)


# --- loading -----------------------------------------------------------------------------

def scenarios_dir() -> Path:
    """config/scenarios of the installed package or source tree."""
    return config_dir() / "scenarios"


def scenario_names() -> list[str]:
    """Names of the shipped scenarios (config/scenarios/*.yaml)."""
    return sorted(p.stem for p in scenarios_dir().glob("*.yaml"))


def load_scenario(name_or_path: str | Path, *, preset: str | None = None,
                  parameter_file: str | Path | None = None) -> Scenario:
    """A shipped scenario by name (``"fig7"``) or a scenario file by path.

    ``preset`` or ``parameter_file`` replace the scenario's own parameter source; its
    ``overrides`` still apply on top. An error names where it is: the scenario file, or the
    preset or parameter file given here.
    """
    if preset is not None and parameter_file is not None:
        raise ScenarioError("give a preset or a parameter file, not both")
    given = load_preset(preset) if preset is not None else \
        load_file(parameter_file) if parameter_file is not None else None
    path = scenario_path(name_or_path)
    data = read_yaml(path)
    try:
        scenario = parse_scenario(data, name=path.stem, base_dir=path.parent, parameters=given, source=path)
    except ScenarioError as error:
        raise located(path, ScenarioError(f"{path}: {error}")) from None
    if given is None:
        return scenario
    return dataclasses.replace(scenario, preset=preset,
                               parameter_file=str(Path(parameter_file).resolve()) if parameter_file else None)


def parameters_from(provenance: dict) -> Parameters:
    """The parameters that ``Scenario.provenance()`` names: its preset or parameter file, then its overrides."""
    data = {key: provenance[key] for key in ("preset", "parameter_file") if provenance.get(key)}
    data["overrides"] = provenance.get("overrides") or {}
    return _parameters(data, Path.cwd(), None)


def scenario_path(name_or_path: str | Path) -> Path:
    """The file of a shipped scenario name or of a path (.yaml, or with a folder); ScenarioError if none."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or len(path.parts) > 1:
        if not path.is_file():
            raise ScenarioError(f"scenario file '{path}' does not exist")
        return path
    shipped = scenarios_dir() / f"{path}.yaml"
    if not shipped.is_file():
        raise ScenarioError(f"unknown scenario '{name_or_path}'; shipped: {', '.join(scenario_names())}")
    return shipped


def parse_scenario(data: Mapping[str, Any], name: str = "scenario", base_dir: Path | None = None, *,
                   parameters: Parameters | None = None, source: Path | None = None) -> Scenario:
    """Validate a scenario mapping (the YAML's content) into a Scenario.

    ``parameters`` replace the scenario's preset or parameter file (its overrides still apply).
    """
    if not isinstance(data, Mapping):
        raise ScenarioError("expected a mapping at the top level")
    _check_keys(data, "", _TOP_KEYS, required=("duration",))
    own_parameters = parameters is None          # the file's preset or parameter_file, not those given
    parameters = _parameters(data, base_dir or Path.cwd(), parameters)
    duration = _CHECKS["duration"](data["duration"], "duration")
    warnings: list[str] = []
    return Scenario(
        name=name, parameters=parameters, duration=duration,
        dt=_CHECKS["dt"](data.get("dt", DEFAULT_DT), "dt"),
        decimation=_CHECKS["decimation"](data.get("decimation", DEFAULT_DECIMATION), "decimation"),
        initial=_initial(data.get("initial", {}), parameters, warnings),
        setpoint=_setpoint_program(data.get("setpoint", []), parameters, warnings),
        **_load_programs(data.get("loads", {}), parameters, duration),
        faults=_fault_program(data.get("faults", []), parameters),
        point_p=_point(data.get("point_p", [0.0, 0.0, 0.0])),
        description=_text(data.get("description", ""), "description"),
        source=source, preset=data.get("preset") if own_parameters else None,
        parameter_file=(str(((base_dir or Path.cwd()) / data["parameter_file"]).resolve())
                        if own_parameters and "parameter_file" in data else None),
        overrides=copy.deepcopy(dict(data.get("overrides") or {})), warnings=tuple(warnings))


def _parameters(data: Mapping, base_dir: Path, given: Parameters | None) -> Parameters:
    """The base parameter set (``given``, else the file's preset or parameter_file) plus overrides."""
    try:
        base = given or _base_parameters(data, base_dir)
    except ScenarioError:
        raise
    except ParameterError as error:  # unknown preset, bad parameter file
        raise ScenarioError(f"parameters: {error}") from None
    overrides = data.get("overrides", {})
    if not isinstance(overrides, Mapping):
        raise ScenarioError("overrides: expected a mapping {section: {name: value}}")
    merged = to_dict(base)
    for section, values in overrides.items():
        if section not in merged or not isinstance(values, Mapping):
            raise ScenarioError(f"overrides.{section}: expected one of the sections "
                                f"{', '.join(merged)} with a mapping {{name: value}}")
        merged[section].update(values)
    try:
        return from_dict(merged, source="overrides")
    except ParameterError as error:
        raise ScenarioError(str(error)) from None


def _base_parameters(data: Mapping, base_dir: Path) -> Parameters:
    if "preset" in data and "parameter_file" in data:
        raise ScenarioError("preset and parameter_file: give one of them, not both")
    if "preset" in data:
        return load_preset(_text(data["preset"], "preset"))
    if "parameter_file" in data:
        return load_file(base_dir / _text(data["parameter_file"], "parameter_file"))
    raise ScenarioError(f"missing key 'preset' or 'parameter_file' (e.g. preset: {DEFAULT_PRESET})")


def _initial(data: Any, parameters: Parameters, warnings: list) -> InitialState:
    if not isinstance(data, Mapping):
        raise ScenarioError("initial: expected a mapping with phi1, phi2, omega1, omega2, omega_s or frequency_hz, "
                            "body")
    _check_keys(data, "initial", ("phi1", "phi2", "omega1", "omega2", "omega_s", "frequency_hz", "body"))
    body = data.get("body", "rest")
    if body not in INITIAL_BODY:
        raise ScenarioError(f"initial.body = {body!r}: expected one of {', '.join(INITIAL_BODY)}")
    ranges = dict(phi1=(ANGLE_RANGE, "rad"), phi2=(ANGLE_RANGE, "rad"), omega1=(ROTOR_SPEED_RANGE, "rad/s"),
                  omega2=(ROTOR_SPEED_RANGE, "rad/s"))
    values = {key: _number(value, f"initial.{key}", *ranges[key]) for key, value in data.items() if key in ranges}
    if "omega_s" in data or "frequency_hz" in data:
        values["omega_s"] = _speed(data, "initial", parameters, warnings)
    return InitialState(body=body, **values)


def _point(data: Any) -> tuple[float, float, float]:
    if not isinstance(data, (list, tuple)) or len(data) != 3:
        raise ScenarioError(f"point_p = {data!r}: expected a list of 3 numbers [m]")
    return tuple(_number(v, f"point_p[{i}]", POINT_RANGE, "m") for i, v in enumerate(data))


def _speed(entry: Mapping, path: str, parameters: Parameters, warnings: list) -> float:
    """A synchronous speed [rad/s] given as exactly one of ``omega_s`` [rad/s] or ``frequency_hz`` [Hz]; a speed
    that looks like Hz typed as rad/s adds a warning (drive.hz_typed_as_rad_s)."""
    given = [key for key in ("omega_s", "frequency_hz") if key in entry]
    if len(given) != 1:
        raise ScenarioError(f"{path}: give exactly one of 'omega_s' [rad/s] or 'frequency_hz' [Hz]")
    if given[0] == "frequency_hz":
        frequency = _number(entry["frequency_hz"], f"{path}.frequency_hz", (0.0, parameters.inverter.max_frequency),
                            "Hz")
        return frequency_to_omega_s(frequency, parameters.motor.pole_pairs)
    omega_s = _number(entry["omega_s"], f"{path}.omega_s", (0.0, parameters.omega_max), "rad/s")
    warning = hz_typed_as_rad_s(omega_s, parameters, f"{path}.omega_s")
    if warning:
        warnings.append(f"{warning}: give frequency_hz {omega_s:g} instead")
    return omega_s


def _setpoint_program(data: Any, parameters: Parameters, warnings: list) -> Program:
    def target(entry: Mapping, path: str) -> float:
        return _speed(entry, path, parameters, warnings)

    segments = _segments(data, "setpoint", target, ("step", "ramp"), ("omega_s", "frequency_hz"))
    return Program(parameters.inverter.omega_setpoint, segments)


def _load_programs(data: Any, parameters: Parameters, duration: float) -> dict[str, Program]:
    if not isinstance(data, Mapping):
        raise ScenarioError(f"loads: expected a mapping with {' and/or '.join(_LOAD_CHANNELS)}")
    _check_keys(data, "loads", _LOAD_CHANNELS)
    limits = ((-LOAD_LIMIT, LOAD_LIMIT), "N m")
    programs = {}
    for channel in _LOAD_CHANNELS:
        path = f"loads.{channel}"
        segments = _segments(data.get(channel, []), path, lambda entry, where: _load_value(entry, where, limits),
                             ("step", "ramp", "staircase"), ("value",))
        program = Program(getattr(parameters.loads, channel), segments)
        _check_staircase_levels(program, path, duration, limits)
        programs[channel] = program
    return programs


def _load_value(entry: Mapping, where: str, limits) -> float:
    if "value" not in entry:
        raise ScenarioError(f"missing key {where}.value [N m]")
    return _number(entry["value"], f"{where}.value", *limits)


def _fault_program(data: Any, parameters: Parameters) -> FaultProgram:
    """The fault steps in time order, from the parameter set's faults."""
    if not isinstance(data, list):
        raise ScenarioError(f"faults: expected a list of steps {{t, [rotor], {', '.join(FAULT_FIELDS)}}}")
    steps, faults, previous = [], parameters.faults, 0.0
    for index, entry in enumerate(data):
        step = _fault_step(entry, f"faults[{index}]", faults, previous)
        steps.append(step)
        faults, previous = step.faults, step.t
    return FaultProgram(parameters.faults, tuple(steps))


def _fault_step(entry: Any, where: str, faults: FaultParameters, previous: float) -> FaultStep:
    """One step after ``faults`` (at ``previous`` [s]); each field checked as parameters.check_value does."""
    if not isinstance(entry, Mapping):
        raise ScenarioError(f"{where}: expected a mapping with t and any of {', '.join(FAULT_FIELDS)}")
    _check_keys(entry, where, ("t", "rotor") + FAULT_FIELDS, required=("t",))
    fields = [name for name in FAULT_FIELDS if name in entry]
    if not fields:
        raise ScenarioError(f"{where}: give at least one of {', '.join(FAULT_FIELDS)}")
    if previous == 0.0 and entry["t"] == 0:
        raise ScenarioError(f"{where}.t = 0: a fault step comes after the start, allowed (0, {TIME_RANGE[1]:g}] s; "
                            "give faults present from the start as overrides.faults")
    t = _number(entry["t"], f"{where}.t", TIME_RANGE, "s", low_open=True)
    if t < previous:
        raise ScenarioError(f"{where}.t = {t:g} s is out of range: steps must be in time order, allowed "
                            f"[{previous:g}, {TIME_RANGE[1]:g}] s (the previous step is at {previous:g} s)")
    rotor = entry.get("rotor")
    if rotor is not None and (isinstance(rotor, bool) or rotor not in range(1, ROTORS + 1)):
        raise ScenarioError(f"{where}.rotor = {rotor!r}: expected 1 or 2 (then each field is that rotor's value)")
    changes = {}
    for name in fields:
        value = entry[name]
        if rotor is not None:   # that rotor's value, the other rotor's as it was
            value = tuple(value if i == rotor else v for i, v in enumerate(getattr(faults, name), start=1))
        try:
            changes[name] = check_value("faults", name, value)
        except ParameterError as error:
            raise ScenarioError(f"{where}: {error}") from None
    return FaultStep(t, dataclasses.replace(faults, **changes))


_SEGMENT_KEYS = {"step": ("t",), "ramp": ("t0", "t1"), "staircase": ("t", "increment", "period", "count")}
_SEGMENT_REQUIRED = {"step": ("t",), "ramp": ("t0", "t1"), "staircase": ("t", "value", "increment", "period")}


def _segments(data: Any, path: str, target, kinds: tuple[str, ...], value_keys: tuple[str, ...]) -> tuple:
    """Ordered, validated segments of one program."""
    if not isinstance(data, list):
        raise ScenarioError(f"{path}: expected a list of segments ({', '.join(kinds)})")
    segments, previous = [], None
    for index, entry in enumerate(data):
        where = f"{path}[{index}]"
        if not isinstance(entry, Mapping):
            raise ScenarioError(f"{where}: expected a mapping with 'type' ({', '.join(kinds)})")
        kind = entry.get("type")
        if kind not in kinds:
            raise ScenarioError(f"{where}.type = {kind!r}: expected one of {', '.join(kinds)}")
        allowed = ("type",) + _SEGMENT_KEYS[kind] + value_keys
        _check_keys(entry, where, allowed, required=("type",) + _SEGMENT_REQUIRED[kind])
        segment = _segment(kind, entry, where, target)
        if previous is not None:
            _check_order(previous, segment, where, index)
        segments.append(segment)
        previous = segment
    return tuple(segments)


def _segment(kind: str, entry: Mapping, where: str, target) -> Segment:
    if kind == "ramp":
        t0 = _number(entry["t0"], f"{where}.t0", TIME_RANGE, "s")
        t1 = _number(entry["t1"], f"{where}.t1", (t0, TIME_RANGE[1]), "s", low_open=True)
        return Segment(kind, t0, target(entry, where), end=t1)
    start = _number(entry["t"], f"{where}.t", TIME_RANGE, "s")
    if kind == "step":
        return Segment(kind, start, target(entry, where))
    count = entry.get("count")
    if count is not None:
        count = int(_number(count, f"{where}.count", (1, 1_000_000), "levels", integer=True))
    return Segment(kind, start, target(entry, where),
                   increment=_number(entry["increment"], f"{where}.increment", (-LOAD_LIMIT, LOAD_LIMIT), "N m"),
                   period=_number(entry["period"], f"{where}.period", (0.0, TIME_RANGE[1]), "s", low_open=True),
                   count=count)


def _check_order(previous: Segment, segment: Segment, where: str, index: int) -> None:
    key = "t0" if segment.kind == "ramp" else "t"
    if math.isinf(previous.finish):
        raise ScenarioError(f"{where}: a staircase without 'count' must be the last segment "
                            f"(it lasts to the end); add count to segment [{index - 1}]")
    if segment.start < previous.finish:
        raise ScenarioError(f"{where}.{key} = {segment.start:g} s is out of range: segments must be in time "
                            f"order, allowed [{previous.finish:g}, {TIME_RANGE[1]:g}] s "
                            f"(the previous segment ends at {previous.finish:g} s)")


def _check_staircase_levels(program: Program, path: str, duration: float, limits) -> None:
    """Every staircase level reached within the duration stays in the allowed load range."""
    (low, high), unit = limits
    for index, segment in enumerate(program.segments):
        if segment.kind != "staircase":
            continue
        last_time = min(segment.finish, max(segment.start, duration))
        highest = float(segment.value_at(np.array(last_time), np.array(0.0)))
        if not low <= highest <= high:
            raise ScenarioError(f"{path}[{index}]: the staircase reaches {highest:g} {unit} at t = {last_time:g} s, "
                                f"out of range: allowed [{low:g}, {high:g}] {unit}")


# --- value checks ------------------------------------------------------------------------

def _check_keys(data: Mapping, path: str, allowed, required=()) -> None:
    check_keys(data, path, allowed, required, ScenarioError)


def _number(value: Any, key: str, bounds: tuple[float, float], unit: str, *, low_open: bool = False,
            integer: bool = False) -> float:
    low, high = bounds
    allowed = f"{'(' if low_open else '['}{low:g}, {high:g}] {unit}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{key} = {value!r}: expected a{'n integer' if integer else ' number'} in {allowed}")
    if integer and not float(value).is_integer():
        raise ScenarioError(f"{key} = {value!r}: expected an integer in {allowed}")
    number = float(value)
    low_ok = number > low if low_open else number >= low
    if not (math.isfinite(number) and low_ok and number <= high):
        raise ScenarioError(f"{key} = {value!r} is out of range: allowed {allowed}")
    return int(number) if integer else number


def _text(value: Any, key: str) -> str:
    if not isinstance(value, str):
        raise ScenarioError(f"{key} = {value!r}: expected a string")
    return value


_CHECKS = {
    "duration": lambda v, k: _number(v, k, DURATION_RANGE, "s", low_open=True),
    "dt": lambda v, k: _number(v, k, DT_RANGE, "s"),
    "decimation": lambda v, k: int(_number(v, k, DECIMATION_RANGE, "steps", integer=True)),
}
