"""The arguments of launch/conveyor_twin.launch.py and what they become: the twin's parameters and whether
``sync_monitor`` starts beside it. No launch import: the launch file declares and resolves the arguments,
this module types and checks them (so the pip route, which has no launch_ros, tests them too).

Launch arguments arrive as text. A number is accepted with or without a decimal point (``2`` is 2.0, the
double that real_time_factor is declared as), a flag as true/false (also 1/0, yes/no, on/off).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .model.parameters import DEFAULT_PRESET, ParameterError


@dataclass(frozen=True)
class Argument:
    """One launch argument: its name, default (text, as launch keeps it) and description."""

    name: str
    default: str
    description: str


ARGUMENTS: tuple[Argument, ...] = (
    Argument("preset", DEFAULT_PRESET, "parameter preset from config/presets/"),
    Argument("namespace", "", "namespace of the twin (and the monitor): moves every topic, e.g. line1"),
    Argument("real_time_factor", "1.0", "simulated seconds per wall-clock second; 0 runs as fast as possible"),
    Argument("rerun", "auto", "Rerun live view: off, auto, spawn, connect[:URL], save:PATH.rrd, serve[:PORT]"),
    Argument("publish_clock", "true", "publish /clock while real_time_factor != 1; false for all but one twin "
             "of a fleet in one domain"),
    Argument("params_file", "", "ROS parameter file (conveyor_twin: ros__parameters: ...; key /** for any "
             "namespace); its values win over the arguments above"),
    Argument("monitor", "false", "true: start sync_monitor beside the twin, on its trough/imu"),
)
"""Every argument of conveyor_twin.launch.py, in declaration order."""

_TRUE, _FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


def flag(name: str, text: str) -> bool:
    """A true/false launch argument; ParameterError naming it and the allowed words otherwise."""
    word = str(text).strip().lower()
    if word in _TRUE or word in _FALSE:
        return word in _TRUE
    raise ParameterError(f"launch argument {name} = {text!r}: allowed true or false")


def number(name: str, text: str) -> float:
    """A finite number launch argument as a float; ParameterError naming it otherwise."""
    try:
        value = float(text)
    except ValueError:
        raise ParameterError(f"launch argument {name} = {text!r}: expected a number") from None
    if not math.isfinite(value):
        raise ParameterError(f"launch argument {name} = {text!r}: expected a finite number")
    return value


def twin_parameters(values: dict[str, str]) -> list:
    """The ``parameters`` of the twin's Node: a dict of the typed arguments, then the params file (if one is
    given: launch_ros applies the list in order, so the file's values win)."""
    parameters: list = [{"preset": values["preset"],
                         "real_time_factor": number("real_time_factor", values["real_time_factor"]),
                         "rerun": values["rerun"],
                         "publish_clock": flag("publish_clock", values["publish_clock"])}]
    if values["params_file"].strip():
        parameters.append(values["params_file"].strip())
    return parameters


def starts_monitor(values: dict[str, str]) -> bool:
    """Whether ``sync_monitor`` starts beside the twin."""
    return flag("monitor", values["monitor"])
