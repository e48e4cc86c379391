"""``sync_monitor``: the vibrators' synchronization state from a trough IMU alone (issue 14 §2).

    sync_monitor                                         # next to the twin: reads trough/imu
    sync_monitor --ros-args -r trough/imu:=/plant/accel  # a real accelerometer's sensor_msgs/Imu
    sync_monitor --ros-args -p sensor_position:=[0.0,0.6,0.1]

A thin adapter: every sensor_msgs/Imu sample (header stamp, linear_acceleration = specific force,
angular_velocity, both in body axes) goes to model.vibration_monitor.VibrationMonitor (read from the CDR
bytes, taken every POLL_PERIOD from a hidden reader node ``_<node>_imu_reader``: it keeps up with a 2 kHz IMU
and costs less than the twin at 100 Hz, bench/bench_monitor_cpu.py); its status
goes out on /diagnostics as ``<fully qualified node name>: synchronization`` (``/sync_monitor:
synchronization``; under __ns:=/line1 ``/line1/sync_monitor: synchronization``, as the twin names its
own) every ``diagnostic_period`` of sensor time and at once on a change of state or level. Values are
text in the units their keys name, ``none`` for a quantity without a value (not yet measured, not
finite); the rotor speed is ``omega_rad_s``, as in the twin's status. Levels as the twin's synchronization status: ERROR
undesired or unsynchronized, WARN starting (or no samples, a window held for want of samples, a
sample rate too low to trust), OK desired.
The monitor knows nothing of the model; its parameters are the window, the sensor position and
the thresholds (MonitorSettings), all changeable at run time.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import struct
import sys
import time

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu

from ..messages import number
from ..model.parameters import ParameterError
from ..model.vibration_monitor import MonitorSettings, VibrationMonitor, VibrationStatus
from . import interface as ri
from .cli import parse_own_arguments, run_in_ros
from .parameters import Setting, check_ranges, declare_settings, settings_help

DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
POLL_PERIOD = 0.05
"""Wall time between two takes of the waiting IMU messages [s]. A callback per message would wake the executor
100-2000 times a second, a few hundred microseconds of Python each: more than the analysis (bench_monitor_cpu.py);
the state is judged every update_period (0.1 s) of sensor time anyway. The reader's depth (1000) holds 0.5 s
of a 2 kHz IMU."""
MAX_POLLED = 5000
"""Most messages taken in one poll (then the executor serves the timers and services again)."""
STALE_CHECK_PERIOD = 1.0
"""Wall time between checks for a silent IMU topic [s]."""

_LEVELS = {"desired": DiagnosticStatus.OK, "starting": DiagnosticStatus.WARN,
           "undesired": DiagnosticStatus.ERROR, "unsynchronized": DiagnosticStatus.ERROR}


def monitor_settings() -> tuple[Setting, ...]:
    """The monitor's parameters, one per MonitorSettings field (description with unit and range)."""
    settings = []
    for f in dataclasses.fields(MonitorSettings):
        meta, vector = f.metadata, isinstance(f.default, tuple)
        each = f", each in [{meta['low']:g}, {meta['high']:g}]" if vector else ""
        description = f"{meta['doc']} [{meta['unit']}]{each}"
        settings.append(Setting(f.name, list(f.default) if vector else f.default, description,
                                None if vector else meta["low"], None if vector else meta["high"], runtime=True))
    return tuple(settings)


NODE_SETTINGS: tuple[Setting, ...] = (
    Setting("diagnostic_period", 1.0, "period of /diagnostics in sensor time [s] (also sent at once on a change of "
            "state or level)", 0.01, 3600.0, runtime=True),
    Setting("stale_timeout", 3.0, "WARN 'no samples' when no IMU message arrived for this wall time [s]",
            0.1, 3600.0, runtime=True),
    Setting("hardware_id", "", "hardware_id of the status; empty: 'imu <topic> (<frame_id of the samples>)'"),
)
MONITOR_SETTINGS = monitor_settings()
SETTINGS = MONITOR_SETTINGS + NODE_SETTINGS


class SyncMonitor(Node):
    """Subscribes to sensor_msgs/Imu and publishes the synchronization state it sees (module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("sync_monitor", **kwargs)
        declare_settings(self, NODE_SETTINGS)
        declare_settings(self, MONITOR_SETTINGS)  # MonitorSettings checks their ranges (``_settings``)
        self.monitor = VibrationMonitor(self._settings({}))
        self.status_name = ri.status_name(self.get_fully_qualified_name(), ri.SYNCHRONIZATION_TASK)
        overrides = QoSOverridingOptions.with_default_policies()
        self.subscription = self._imu_reader(overrides)
        self.topic = self.subscription.topic_name
        self.frame_id = ""
        self.publisher = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        self.next_diagnostic = -math.inf
        self.reported = (None, False, False)  # (state, held, sample_rate_low) published last; a change goes out at once
        self.last_sample_wall = time.monotonic()
        self.stale_reported = False
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.create_timer(STALE_CHECK_PERIOD, self._check_stale)
        self.create_timer(POLL_PERIOD, self._poll)
        settings, reliability = self.monitor.settings, self.subscription.qos_profile.reliability.name.lower()
        self.get_logger().info(
            f"monitoring {self.topic} ({reliability}): window {settings.window:g} s, needs >= "
            f"{settings.required_sample_rate:.3g} Hz for rotor speeds up to {settings.max_rotor_speed:g} rad/s; "
            f"status '{self.status_name}'")

    def value(self, name: str):
        return self.get_parameter(name).value

    # --- parameters -------------------------------------------------------------------------------------
    def _settings(self, changes: dict) -> MonitorSettings:
        """MonitorSettings from the current parameters with ``changes``; ParameterError naming the field."""
        values = {f.name: changes.get(f.name, self.value(f.name)) for f in dataclasses.fields(MonitorSettings)}
        values["sensor_position"] = tuple(values["sensor_position"])
        return MonitorSettings(**values)

    def _check_parameters(self, changes) -> SetParametersResult:
        values = {change.name: change.value for change in changes}
        try:
            check_ranges(NODE_SETTINGS, values)
            self._settings(values)
        except ParameterError as error:
            self.get_logger().warning(f"rejected {error}")
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, changes) -> None:
        self.monitor.set_settings(self._settings({}))

    # --- samples --------------------------------------------------------------------------------------------
    def _imu_reader(self, overrides: QoSOverridingOptions):
        """The IMU subscription, on a hidden node of its own that no executor waits on: ``_poll`` takes its
        messages. The topic and QoS are resolved here first (remapping, namespace, the qos_overrides parameters)."""
        resolved = self.create_subscription(Imu, "trough/imu", lambda message: None, ri.INPUT_QOS,
                                            qos_overriding_options=overrides, raw=True)
        topic, qos = resolved.topic_name, resolved.qos_profile
        self.destroy_subscription(resolved)
        self.reader = rclpy.create_node(f"_{self.get_name()}_imu_reader", namespace=self.get_namespace(),
                                        context=self.context, use_global_arguments=False,
                                        start_parameter_services=False, enable_rosout=False)
        return self.reader.create_subscription(Imu, topic, lambda message: None, qos, raw=True)

    def _poll(self) -> None:
        """Every POLL_PERIOD: every message waiting in the reader, in order."""
        handle = self.subscription.handle
        for _ in range(MAX_POLLED):
            with handle:
                taken = handle.take_message(Imu, True)
            if taken is None:
                break
            self._take(taken[0])

    def destroy_node(self) -> None:
        self.reader.destroy_node()
        super().destroy_node()

    def _take(self, serialized: bytes) -> None:
        self.last_sample_wall = time.monotonic()
        try:
            sec, nanosec, frame_id, specific_force, angular_velocity = read_imu(serialized)
        except (struct.error, UnicodeDecodeError):
            self.monitor.samples_rejected += 1
            self.get_logger().warning("rejected a malformed sensor_msgs/Imu message", throttle_duration_sec=5.0)
            return
        self.frame_id = frame_id
        t = sec + 1e-9 * nanosec
        if not self.monitor.add(t, specific_force, angular_velocity):
            self.get_logger().warning(f"rejected an IMU sample at t = {t:.9g} s (non-finite or out of order); "
                                      f"{self.monitor.samples_rejected} so far", throttle_duration_sec=5.0)
            return
        status = self.monitor.status
        condition = (status.state, status.held, status.sample_rate_low)
        if condition != self.reported or t >= self.next_diagnostic or self.stale_reported:
            if status.state != self.reported[0]:
                self.get_logger().info(f"state {status.state}: {status.reason}")
            self.next_diagnostic = t + self.value("diagnostic_period")
            self.reported, self.stale_reported = condition, False
            self._publish(diagnostic_status(status, self.status_name, self._hardware_id(),
                                            self.monitor.settings.required_sample_rate), Time(sec=sec, nanosec=nanosec))

    def _check_stale(self) -> None:
        silent = time.monotonic() - self.last_sample_wall
        if silent < self.value("stale_timeout"):
            return
        text = f"no samples on {self.topic} for {silent:.1f} s"
        status = ri.diagnostic(self.status_name, DiagnosticStatus.WARN, text, self._hardware_id(),
                               {"state": "starting", "held": "true"})
        if not self.stale_reported:
            self.get_logger().warning(text)
        self.stale_reported = True
        self._publish(status, self.get_clock().now().to_msg())

    def _hardware_id(self) -> str:
        return self.value("hardware_id") or f"imu {self.topic} ({self.frame_id or 'no samples yet'})"

    def _publish(self, status: DiagnosticStatus, stamp) -> None:
        array = DiagnosticArray(status=[status])
        array.header.stamp = stamp
        self.publisher.publish(array)


_IMU_HEAD = struct.Struct("<iII")           # header.stamp.sec, .nanosec, the length of header.frame_id (with NUL)
_IMU_VECTOR = struct.Struct("<3d")
_ANGULAR_VELOCITY, _LINEAR_ACCELERATION = 104, 200
"""Offsets of angular_velocity and linear_acceleration after the orientation (4 doubles, 9 of covariance each)."""


def read_imu(serialized: bytes) -> tuple[int, int, str, tuple, tuple]:
    """(stamp sec, nanosec, frame_id, linear_acceleration, angular_velocity) of a CDR sensor_msgs/Imu (little
    endian, as ROS 2 writes it): the stamp and the string at fixed places after the 4-byte encapsulation, the
    doubles from the next multiple of 8 (CDR aligns relative to the end of the encapsulation). About 2 us, against
    the 20-40 us of rclpy's deserialization into an Imu (its covariances become arrays); test_sync_monitor holds
    it equal to that."""
    if serialized[1:2] != b"\x01":   # not CDR little endian: rclpy's deserialization
        message = deserialize_message(serialized, Imu)
        a, w, stamp = message.linear_acceleration, message.angular_velocity, message.header.stamp
        return stamp.sec, stamp.nanosec, message.header.frame_id, (a.x, a.y, a.z), (w.x, w.y, w.z)
    sec, nanosec, length = _IMU_HEAD.unpack_from(serialized, 4)
    frame_id = serialized[16:16 + length - 1].decode()
    orientation = 4 + ((12 + length + 7) // 8) * 8
    return (sec, nanosec, frame_id, _IMU_VECTOR.unpack_from(serialized, orientation + _LINEAR_ACCELERATION),
            _IMU_VECTOR.unpack_from(serialized, orientation + _ANGULAR_VELOCITY))


def diagnostic_status(status: VibrationStatus, name: str, hardware_id: str,
                      required_sample_rate: float) -> DiagnosticStatus:
    """The /diagnostics status of a VibrationStatus (values as strings, SI units)."""
    level, message = _LEVELS[status.state], f"{status.state}: {status.reason}"
    if status.held:
        level = max(level, DiagnosticStatus.WARN)
    if status.sample_rate_low:
        level = max(level, DiagnosticStatus.WARN)
        message += (f"; sample rate {status.sample_rate:.3g} Hz is below the {required_sample_rate:.3g} Hz needed "
                    f"(3 samples per period at max_rotor_speed)")
    values = {
        "state": status.state,
        "direction_rad": number(status.direction, ".4f"),
        "direction_deg": number(math.degrees(status.direction), ".1f"),
        "ellipticity": number(status.ellipticity, ".3f"),
        "amplitude_m_s2": number(status.amplitude),
        "amplitude_rate_1_s": number(status.amplitude_rate, ".3g"),
        "along_trough_amplitude_m_s2": number(status.along_amplitude),
        "across_trough_amplitude_m_s2": number(status.across_amplitude),
        "displacement_amplitude_m": number(status.displacement),
        "rocking_amplitude_rad": number(status.rocking),
        "frequency_hz": number(status.frequency),
        "omega_rad_s": number(status.rotor_speed),
        "rotor_acceleration_rad_s2": number(status.rotor_acceleration, ".3g"),
        "drift_rate_rad_s": number(status.drift_rate, ".3g"),
        "signal_to_rest": number(status.snr, ".3g"),
        "sample_rate_hz": number(status.sample_rate, ".4g"),
        "received_rate_hz": number(status.received_rate, ".4g"),
        "required_sample_rate_hz": number(required_sample_rate, ".4g"),
        "held": str(status.held).lower(),
        "samples_rejected": str(status.samples_rejected),
        "sensor_time_s": number(status.t, ".9g"),
    }
    return ri.diagnostic(name, level, message, hardware_id, values)


def usage() -> argparse.ArgumentParser:
    """The --help text: what the monitor reads and publishes, and every parameter with its default."""
    parser = argparse.ArgumentParser(
        prog="sync_monitor", formatter_class=argparse.RawDescriptionHelpFormatter,
        description=__doc__.replace("``", ""),
        epilog="ROS parameters (-p NAME:=VALUE after --ros-args; doubles need a decimal point):\n"
               + settings_help(SETTINGS))
    return parser


def main(args=None) -> int:
    """Entry point ``sync_monitor``: spin until SIGINT or SIGTERM (exit code 0); 1 on bad parameters."""
    argv = sys.argv if args is None else args
    parse_own_arguments(usage(), argv)   # --help prints and exits 0 here

    def spin(nodes: list) -> None:
        nodes.append(SyncMonitor())
        rclpy.spin(nodes[0])

    return run_in_ros("sync_monitor", argv, spin, {ParameterError: 1, ParameterException: 1}, interrupted=0)


if __name__ == "__main__":
    sys.exit(main())
