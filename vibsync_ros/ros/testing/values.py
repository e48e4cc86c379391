"""Typed values of diagnostic statuses, and parameter values as the nodes declare them (no ROS import)."""
from __future__ import annotations

import math
import re

import yaml

_INTEGER = re.compile(r"[+-]?\d+")


def typed(text: str):
    """A diagnostic value as a Python value: 'none' -> None, 'true'/'false' -> bool, '12' -> int, '1.5' -> float,
    anything else (a state name, 'as fast as possible') the text itself."""
    if text == "none":
        return None
    if text in ("true", "false"):
        return text == "true"
    if _INTEGER.fullmatch(text):
        return int(text)
    try:
        value = float(text)
    except ValueError:
        return text
    return value if math.isfinite(value) else text


def status_values(status, stamp: float | None = None) -> dict:
    """A diagnostic_msgs/DiagnosticStatus as a dict: its key/values typed (``typed``) and ``level`` (0 OK,
    1 WARN, 2 ERROR, 3 STALE), ``message``, ``name``, ``hardware_id`` and, when given, ``stamp`` [s]."""
    values = {kv.key: typed(kv.value) for kv in status.values}
    level = status.level
    values.update(level=level[0] if isinstance(level, bytes) else int(level), message=status.message,
                  name=status.name, hardware_id=status.hardware_id)
    if stamp is not None:
        values["stamp"] = stamp
    return values


def as_declared(name: str, value, default):
    """``value`` in the type of the parameter's ``default``: an int for a double is a float, a list of ints
    for a double array floats (rclpy refuses ``2`` for a double parameter)."""
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(default, (list, tuple)) and default and isinstance(default[0], float):
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{name}: expected a list of {len(default)} numbers, got {value!r}")
        return [float(v) for v in value]
    if isinstance(default, tuple):
        return list(value)
    return value


def ros_argument(name: str, value) -> list[str]:
    """``-p name:=value`` with the value written as YAML (as rcl reads it: 1.0e-05, [true, false], 'text')."""
    text = yaml.safe_dump(value, default_flow_style=True, width=10_000).strip()
    if text.endswith("\n..."):
        text = text[: -len("\n...")]
    return ["-p", f"{name}:={text.removesuffix('...').strip()}"]
