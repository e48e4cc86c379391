"""Read a recorded inverter run for the calibration: a ROS 2 MCAP or a CSV, onto one uniform time grid.

An MCAP holds ``/trough/imu`` (sensor_msgs/Imu: specific force and angular velocity in body axes at P, the
twin's convention) and ``/speed_setpoint`` (std_msgs/Float64, rad/s), stamped by their headers where they
have one and by their log time otherwise; a CSV has the columns CSV_COLUMNS (SI). ``load_recording``
checks what the fit relies on and raises RecordingError naming what is wrong and where.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .model.rundown import IMU_CHANNELS

CSV_COLUMNS = ("t", "setpoint_rad_s", *IMU_CHANNELS)
"""Required CSV columns [s, rad/s, m/s^2, rad/s]; ``omega1``, ``omega2`` [rad/s] may follow and are not needed."""
DEFAULT_TOPICS = {"imu": "/trough/imu", "setpoint": "/speed_setpoint"}
MIN_RATE = 200.0
"""[Hz] the lowest IMU rate the fit accepts (a few samples per revolution at 50 Hz)."""


class RecordingError(ValueError):
    """A recording the calibration cannot use; the message names what and where."""


class RunSeries(NamedTuple):
    """The recorded series as read, before regridding."""

    imu_t: np.ndarray        # (n,) [s]
    imu: np.ndarray          # (n, 6) IMU_CHANNELS
    setpoint_t: np.ndarray   # (m,) [s]
    setpoint: np.ndarray     # (m,) [rad/s]
    source: str


def read_csv(path: Path) -> RunSeries:
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            raise RecordingError(f"{path}: the file is empty; expected a header with {', '.join(CSV_COLUMNS)}")
        header = [name.strip() for name in header]
        missing = [name for name in CSV_COLUMNS if name not in header]
        if missing:
            raise RecordingError(f"{path}: missing column(s) {', '.join(missing)}; the header has {', '.join(header)}")
        columns = [header.index(name) for name in CSV_COLUMNS]
        rows = []
        for line, row in enumerate(reader, start=2):
            try:
                rows.append([float(row[c]) for c in columns])
            except (ValueError, IndexError):
                raise RecordingError(f"{path}:{line}: not a number in {', '.join(CSV_COLUMNS)}: {row}") from None
    data = np.array(rows, float).reshape(-1, len(CSV_COLUMNS))
    _check_finite(data, path, CSV_COLUMNS, first_line=2)
    return RunSeries(data[:, 0], data[:, 2:], data[:, 0], data[:, 1], str(path))


def read_mcap(path: Path, topics: dict | None = None) -> RunSeries:
    """The IMU and setpoint topics (``topics``: {'imu': name, 'setpoint': name}) of a ROS 2 MCAP."""
    try:
        from mcap_ros2.reader import read_ros2_messages
    except ImportError:
        raise RecordingError("reading MCAP needs the mcap and mcap-ros2-support packages: "
                             "pip install 'vibsync_ros[record]'") from None
    names = {**DEFAULT_TOPICS, **(topics or {})}
    imu_t, imu, set_t, setpoint = [], [], [], []
    seen: set = set()
    with open(path, "rb") as stream:
        for message in read_ros2_messages(stream, topics=list(names.values())):
            topic, ros = message.channel.topic, message.ros_msg
            seen.add(topic)
            if topic == names["imu"]:
                imu_t.append(_stamp(ros, message.log_time_ns))
                a, w = ros.linear_acceleration, ros.angular_velocity
                imu.append((a.x, a.y, a.z, w.x, w.y, w.z))
            elif topic == names["setpoint"]:
                set_t.append(message.log_time_ns * 1e-9)
                setpoint.append(float(ros.data))
    for role, topic in names.items():
        if topic not in seen:
            raise RecordingError(f"{path}: no message on {topic} (the {role} topic; "
                                 f"--{role}-topic names another)")
    series = RunSeries(np.array(imu_t), np.array(imu, float), np.array(set_t), np.array(setpoint, float), str(path))
    _check_finite(series.imu, path, IMU_CHANNELS)
    _check_finite(series.setpoint[:, None], path, ("setpoint",))
    return series


def _stamp(ros, log_time_ns: int) -> float:
    stamp = getattr(getattr(ros, "header", None), "stamp", None)
    if stamp is not None and (stamp.sec or stamp.nanosec):
        return stamp.sec + stamp.nanosec * 1e-9
    return log_time_ns * 1e-9


def _check_finite(data: np.ndarray, path, names, first_line: int | None = None) -> None:
    bad = ~np.isfinite(data)
    if bad.any():
        row, column = np.argwhere(bad)[0]
        where = f"line {row + first_line}" if first_line is not None else f"message {row + 1}"
        raise RecordingError(f"{path}: {names[column]} is {data[row, column]} at {where}: every value must be finite")


def on_grid(series: RunSeries, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, setpoint, imu) on a uniform grid of a whole number of model steps ``dt`` [s] near the IMU's rate.

    The IMU is interpolated linearly, the setpoint held from one message to the next (the inverter's input).
    """
    t = series.imu_t
    if t.size < 2:
        raise RecordingError(f"{series.source}: {t.size} IMU sample(s); a run-down needs minutes of them")
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        raise RecordingError(f"{series.source}: IMU time does not increase at sample {k + 2} "
                             f"(t = {t[k]:.6f} s, then {t[k + 1]:.6f} s)")
    if np.any(np.diff(series.setpoint_t) < 0):
        raise RecordingError(f"{series.source}: setpoint time goes backwards")
    rate = 1.0 / float(np.median(steps))
    if rate < MIN_RATE:
        raise RecordingError(f"{series.source}: the IMU runs at {rate:.0f} Hz; the fit needs at least "
                             f"{MIN_RATE:.0f} Hz (docs/calibration.md)")
    step = max(1, int(round(1.0 / (rate * dt)))) * dt
    start = max(t[0], series.setpoint_t[0])
    grid = start + step * np.arange(int(math.floor((t[-1] - start) / step)) + 1)
    imu = np.stack([np.interp(grid, t, series.imu[:, c]) for c in range(series.imu.shape[1])], axis=1)
    held = np.searchsorted(series.setpoint_t, grid, side="right") - 1
    return grid - grid[0], series.setpoint[np.clip(held, 0, None)], imu


def load_recording(path: str | Path, *, topics: dict | None = None) -> RunSeries:
    """The series of an MCAP (by its suffix .mcap) or CSV recording."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    return read_mcap(path, topics) if path.suffix.lower() == ".mcap" else read_csv(path)
