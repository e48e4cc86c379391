"""ROS parameters of the conveyor twin: declarations with descriptors, and validation.

Every model field of ``model.parameters`` becomes a ROS parameter ``<section>.<name>``
(e.g. ``conveyor.k_x``, ``inverter.ramp_up``), described from the field metadata (unit,
range, run-time flag), so that ``--ros-args --params-file`` files nest them the usual way:

    conveyor_twin:
      ros__parameters:
        inverter: {ramp_up: 20.0}

The twin's own settings (time, topics, diagnostics) are declared here too. This module
only builds and checks values; the node decides what to do with them.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Iterable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..messages import MARGIN_WARN, TRANSITION_WARN_DISTANCE
from ..model.parameters import (
    DEFAULT_PRESET,
    SECTIONS,
    ParameterError,
    Parameters,
    check_value,
    describe,
    from_dict,
    load_file,
    load_preset,
    to_dict,
)
from ..model.simulation import DEFAULT_DT

MODEL_NAMES: tuple[tuple[str, str], ...] = tuple(
    (section, f.name) for section, cls in SECTIONS.items() for f in dataclasses.fields(cls))
"""(section, field) of every model parameter, in declaration order."""


def ros_name(section: str, name: str) -> str:
    """ROS parameter name of a model field, e.g. ``inverter.ramp_up``."""
    return f"{section}.{name}"


def model_descriptor(section: str, name: str) -> ParameterDescriptor:
    """Descriptor of one model parameter: description with unit, range, read-only unless ``runtime``."""
    meta = describe(section, name)
    left = "(" if meta["low_open"] else "["
    allowed = "true or false" if meta["element"] is bool else f"{left}{meta['low']:g}, {meta['high']:g}]"
    items = (", per rotor (1, 2), each" if meta["per_rotor"] else ", per axis (x, y, z), each") if meta["size"] else ","
    description = f"{meta['doc']} [{meta['unit']}]{items} allowed {allowed}"
    descriptor = ParameterDescriptor(name=ros_name(section, name), description=description,
                                     read_only=not meta["runtime"])
    if meta["size"]:  # ranges are for scalars: check_value checks each element
        descriptor.type = (ParameterType.PARAMETER_BOOL_ARRAY if meta["element"] is bool
                           else ParameterType.PARAMETER_DOUBLE_ARRAY)
    elif meta["integer"]:
        descriptor.type = ParameterType.PARAMETER_INTEGER
        descriptor.integer_range = [IntegerRange(from_value=int(meta["low"]), to_value=int(meta["high"]), step=1)]
    else:
        descriptor.type = ParameterType.PARAMETER_DOUBLE
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(meta["low"]),
                                                              to_value=float(meta["high"]), step=0.0)]
    return descriptor


@dataclass(frozen=True)
class Setting:
    """One of a node's own parameters (not a model parameter): the one style of the twin's, sync_monitor's
    and scenario_player's settings. Default, description (with unit), range [low, high] (``(low, high]``
    with ``low_open``) for a number, ``runtime``: changeable while the node runs (else read-only),
    ``dynamic``: its type may change (rerun: a string or a YAML boolean)."""

    name: str
    default: object
    description: str
    low: float | None = None
    high: float | None = None
    runtime: bool = False
    dynamic: bool = False
    low_open: bool = False

    @property
    def allowed(self) -> str:
        """The range as text, '[0, 1000]' or '(0, 3600]'; '' without one."""
        return "" if self.low is None else f"{'(' if self.low_open else '['}{self.low:g}, {self.high:g}]"


SETTINGS: tuple[Setting, ...] = (
    Setting("preset", DEFAULT_PRESET, "shipped parameter preset (config/presets/<name>.yaml)"),
    Setting("parameter_file", "", "YAML parameter file in the preset format; overrides preset when set"),
    Setting("real_time_factor", 1.0, "simulated seconds per wall-clock second [1]; 0 runs as fast as possible",
            0.0, 1000.0, runtime=True),
    Setting("publish_clock", True, "publish /clock (the twin's time) while real_time_factor != 1; false for all "
            "but one twin of a fleet in one domain", runtime=True),
    Setting("dt", DEFAULT_DT, "fixed model step [s]", 1e-6, 1e-2),
    Setting("publish_rate", 100.0, "state topics per simulated second [Hz] (rounded to whole model steps)",
            0.01, 10000.0),
    Setting("diagnostic_period", 1.0, "period of /diagnostics in simulated time [s] (also sent on a state change)",
            0.01, 3600.0),
    Setting("initial_rotor_angles", [0.0, math.pi],
            "rotor angles (phi1, phi2) [rad] at start and after reset, rotors at rest; the default alpha = pi "
            "(desired) does not excite the x resonance on the way up", runtime=True),
    Setting("point_p", [0.0, 0.0, 0.0], "point P of the virtual IMU relative to C, body axes (x, y, z) [m]"),
    Setting("gravity", [0.0, 0.0, -9.80665], "gravity in the world frame for the IMU's specific force [m/s^2]"),
    Setting("margin_warn", MARGIN_WARN, "WARN when the synchronization margin M_sync,max - |dM| falls below this [N m]",
            0.0, 1e3, runtime=True),
    Setting("transition_warn_distance", TRANSITION_WARN_DISTANCE,
            "WARN when the predicted state changes within this distance of the current speed [rad/s]",
            0.0, 1e4, runtime=True),
    Setting("lookahead", True, "run the twin's model ahead from a copy of its state in a thread of its own: "
            "the forecast and each motor's sudden-trip margin in /diagnostics (docs/predictions.md)"),
    Setting("forecast_horizon", 10.0, "how far the forecast looks ahead [s] of simulated time", 0.1, 600.0),
    Setting("forecast_period", 4.0, "simulated time between two forecasts [s]", 0.1, 3600.0),
    Setting("trip_lookahead_period", 30.0, "simulated time between two sudden-trip look-aheads while the rotors "
            "are held [s] (at once after a change of the parameters or loads)", 0.1, 3600.0),
    Setting("trough_frame_id", "trough", "frame_id of trough/accel: axes of C x y z (parallel to the fixed frame)"),
    Setting("imu_frame_id", "trough_imu", "frame_id of trough/imu: body axes at point P"),
    Setting("record", "", "MCAP file to record what the twin publishes and the commands it receives to (ROS 2 "
            "MCAP, stamped on the twin clock; docs/recording.md; needs the 'record' extra); empty: no recording"),
    Setting("rerun", "auto", "Rerun live view: off, auto, spawn, connect[:URL], save:PATH.rrd, serve "
            "(rerun:=off arrives as the YAML boolean false, which means off)", dynamic=True),
)


def setting_descriptor(setting: Setting) -> ParameterDescriptor:
    """Descriptor of one of a node's own parameters."""
    descriptor = ParameterDescriptor(name=setting.name, description=setting.description,
                                     read_only=not setting.runtime, dynamic_typing=setting.dynamic)
    if setting.low is not None:
        descriptor.floating_point_range = [FloatingPointRange(from_value=setting.low, to_value=setting.high,
                                                              step=0.0)]
    return descriptor


def declare_settings(node: Node, settings: Iterable[Setting]) -> dict:
    """Declare ``settings`` on ``node`` (overrides from -p / --params-file apply); their values, by name,
    checked by ``check_ranges``."""
    for setting in settings:
        node.declare_parameter(setting.name, setting.default, setting_descriptor(setting))
    values = {setting.name: node.get_parameter(setting.name).value for setting in settings}
    check_ranges(settings, values)
    return values


def check_ranges(settings: Iterable[Setting], values: dict) -> None:
    """The ranges of ``settings`` at ``values`` (by name; a name not given is not checked), checked strictly
    (rclpy accepts a double within a relative 1e-6 beyond a bound, and cannot express an open bound);
    ParameterError naming the parameter and its range."""
    for setting in settings:
        value = values.get(setting.name)
        if setting.low is None or value is None:
            continue
        above_low = value > setting.low if setting.low_open else value >= setting.low
        if not (math.isfinite(value) and above_low and value <= setting.high):
            raise ParameterError(f"{setting.name} = {value!r} is out of range: allowed {setting.allowed}")


def settings_help(settings: Iterable[Setting]) -> str:
    """One line per setting (name, default, range, meaning) for a node's ``--help``."""
    lines = []
    for setting in settings:
        bounds = f" in {setting.allowed}" if setting.allowed else ""
        when = "" if setting.runtime else "; start-up only"
        lines.append(f"  {setting.name} (default {setting.default!r}{bounds}{when}): {setting.description}")
    return "\n".join(lines)


def check_settings(values: dict) -> None:
    """The twin's settings ``values`` (all of them, by name): their ranges (``check_ranges``) and the
    cross-checks the descriptors cannot express; ParameterError naming the parameter."""
    check_ranges(SETTINGS, values)
    for name in ("point_p", "gravity"):
        vector = values[name]
        if len(vector) != 3 or not all(math.isfinite(v) for v in vector):
            raise ParameterError(f"{name} = {list(vector)!r}: expected 3 finite numbers")
    angles = values["initial_rotor_angles"]
    if len(angles) != 2 or not all(math.isfinite(a) and abs(a) <= 1e6 for a in angles):
        raise ParameterError(f"initial_rotor_angles = {list(angles)!r}: expected 2 numbers in [-1e+06, 1e+06] rad")
    dt = values["dt"]
    if dt * values["publish_rate"] > 1.0 + 1e-9:
        raise ParameterError(f"publish_rate = {values['publish_rate']:g} Hz is out of range: "
                             f"allowed [0.01, {1.0 / dt:g}] Hz (at most one message per model step dt = {dt:g} s)")


def rerun_sink(value) -> str:
    """The Rerun sink string of the ``rerun`` parameter (YAML reads off/on as booleans)."""
    if isinstance(value, bool):
        return "auto" if value else "off"
    return str(value)


def initial_parameters(node: Node) -> tuple[Parameters, str]:
    """The model parameters named by ``parameter_file`` or else ``preset``, and which one that was."""
    path = node.get_parameter("parameter_file").value
    if path:
        return load_file(path), f"parameter file {path}"
    name = node.get_parameter("preset").value
    return load_preset(name), f"preset '{name}'"


def overrides(base: Parameters, final: Parameters) -> list[str]:
    """``name = value (was base value)`` of every model parameter that ``final`` changes from ``base``."""
    before, after = to_dict(base), to_dict(final)
    return [f"{ros_name(section, name)} = {after[section][name]!r} (was {before[section][name]!r})"
            for section, name in MODEL_NAMES if after[section][name] != before[section][name]]


def declare_model_parameters(node: Node, parameters: Parameters) -> Parameters:
    """Declare every model parameter with ``parameters`` as defaults; overrides (-p, --params-file) apply.

    Returns the validated parameter set that the declarations ended with.
    """
    values = to_dict(parameters)
    for section, name in MODEL_NAMES:
        node.declare_parameter(ros_name(section, name), values[section][name], model_descriptor(section, name))
    for section, name in MODEL_NAMES:
        values[section][name] = node.get_parameter(ros_name(section, name)).value
    return from_dict(values, source="ROS parameters")


MODEL_LOOKUP = {ros_name(section, name): (section, name) for section, name in MODEL_NAMES}


def apply_changes(current: Parameters, changes: Iterable[Parameter]) -> Parameters:
    """``current`` with the model-parameter ``changes`` applied, fully validated (ParameterError if not)."""
    values = to_dict(current)
    for change in changes:
        if change.name in MODEL_LOOKUP:
            section, name = MODEL_LOOKUP[change.name]
            values[section][name] = check_value(section, name, change.value)
    return from_dict(values, source="parameter change")
