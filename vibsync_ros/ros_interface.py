"""Messages of the conveyor twin: QoS profiles and builders from model samples (no node state).

Frames (parameters.py, NOTES.md): x transverse to the trough, y along it (conveying
direction), z up along the rotor axes. Small body rotations (phi, theta, Psi) about
(x, y, z) as in eq 2.3.
"""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from .model.equations import PHI, PSI, THETA
from .model.simulation import Sample

COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
"""Subscriptions (speed_setpoint, load_torque, load_torques): every command counts; any publisher matches."""

STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""State topics: reliable so monitors see every sample; reliable and best-effort subscribers both match.

A reliable writer with KEEP_LAST overwrites what a slow reader has not acknowledged yet, so the
depth is the reader stall that costs no sample: 1000 is 10 s of simulated time at 100 Hz, still
0.3-1 s of wall time for a free-running twin. A reader that stays slower than the twin (a Python
subscriber to a free-running twin on a loaded machine) loses samples at any depth: pace the twin."""

CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""/clock: only the newest time matters; rclpy's best-effort TimeSource subscription matches it."""

ROTOR_NAMES = ("vibrator_1", "vibrator_2")
IMU_COVARIANCE = 1e-12
"""Diagonal of the IMU covariances: the twin is noise-free (known, negligible; all-zero would mean unknown)."""

SYNC_STATUS_NAME = "conveyor_twin: synchronization"
SIM_STATUS_NAME = "conveyor_twin: simulation"


def stamp(seconds: float) -> Time:
    """builtin_interfaces/Time of a non-negative time [s]."""
    nanoseconds = int(round(seconds * 1e9))
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def wrap_position(angle: float) -> float:
    """Angle wrapped to [-pi, pi) (JointState position)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def finite(*values) -> bool:
    """True when every number (scalars or arrays) is finite: nothing else is published."""
    return all(bool(np.all(np.isfinite(v))) for v in values)


def rotor_states(sample: Sample, time: Time, message: JointState | None = None) -> JointState:
    """JointState of both rotors: position [rad] in [-pi, pi), velocity [rad/s], effort = M_el [N m].

    Fills ``message`` (a JointState of an earlier call) when given: the node reuses its messages.
    """
    if message is None:
        message = JointState(name=list(ROTOR_NAMES))
    message.header.stamp = time
    message.position = [wrap_position(float(a)) for a in sample.phi]
    message.velocity = [float(w) for w in sample.omega]
    message.effort = [float(m) for m in sample.m_el]
    return message


def body_angular(vector: np.ndarray) -> tuple[float, float, float]:
    """(about x, about y, about z) = (phi, theta, Psi) components of a body 6-vector of eq 2.8."""
    return float(vector[PHI]), float(vector[THETA]), float(vector[PSI])


def trough_accel(sample: Sample, time: Time, frame_id: str, message: AccelStamped | None = None) -> AccelStamped:
    """Acceleration of the centre C: linear (x_C'', y_C'', z_C'') [m/s^2], angular (phi'', theta'', Psi'') [rad/s^2]."""
    if message is None:
        message = AccelStamped()
        message.header.frame_id = frame_id
    message.header.stamp = time
    linear, angular = message.accel.linear, message.accel.angular
    linear.x, linear.y, linear.z = (float(a) for a in sample.body_acceleration[:3])
    angular.x, angular.y, angular.z = body_angular(sample.body_acceleration)
    return message


def trough_imu(sample: Sample, time: Time, frame_id: str, message: Imu | None = None) -> Imu:
    """Virtual IMU at P (REP-145): the model's specific force a_P - g and angular velocity in body axes, orientation.

    The physics is the model's (``Sample.imu_*``, model/kinematics.py: exact rotation, gravity of the simulation).
    """
    if message is None:
        message = _new_imu(frame_id)
    message.header.stamp = time
    o = message.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in sample.imu_orientation)
    w = message.angular_velocity
    w.x, w.y, w.z = (float(v) for v in sample.imu_angular_velocity)
    a = message.linear_acceleration
    a.x, a.y, a.z = (float(v) for v in sample.imu_specific_force)
    return message


def _new_imu(frame_id: str) -> Imu:
    message = Imu()
    message.header.frame_id = frame_id
    diagonal = [IMU_COVARIANCE, 0.0, 0.0, 0.0, IMU_COVARIANCE, 0.0, 0.0, 0.0, IMU_COVARIANCE]
    message.orientation_covariance = list(diagonal)
    message.angular_velocity_covariance = list(diagonal)
    message.linear_acceleration_covariance = list(diagonal)
    return message


def _number(value: float) -> str:
    """Diagnostic value text of a number; 'none' for a non-finite one (never 'nan')."""
    return f"{value:.6g}" if math.isfinite(value) else "none"


def synchronization_level(status, margin_warn: float, transition_warn_distance: float) -> tuple[bytes, str]:
    """Level and message of the synchronization status (issue 5): ERROR undesired or unsynchronized, WARN
    while starting, when the margin is below ``margin_warn`` [N m], when the analysis predicts the other
    state at this speed, or when the predicted state changes within ``transition_warn_distance`` [rad/s]
    of the current speed; OK otherwise."""
    if status.state in ("undesired", "unsynchronized"):
        return DiagnosticStatus.ERROR, f"{status.state} state"
    if status.state == "starting":
        return DiagnosticStatus.WARN, "starting"
    if status.margin < margin_warn:
        return DiagnosticStatus.WARN, f"desired, low margin {status.margin:.3g} N m"
    if status.predicted_state != status.state:
        return DiagnosticStatus.WARN, f"desired, but {status.predicted_state} is predicted at this speed"
    distance = abs(status.nearest_transition - status.omega)
    if math.isfinite(distance) and distance < transition_warn_distance:
        return DiagnosticStatus.WARN, f"desired, state change predicted at {status.nearest_transition:.4g} rad/s"
    return DiagnosticStatus.OK, "desired"


def synchronization_status(status, setpoint: float, hardware_id: str, margin_warn: float,
                           transition_warn_distance: float) -> DiagnosticStatus:
    """DiagnosticStatus 'conveyor_twin: synchronization' from an estimator SyncStatus."""
    level, message = synchronization_level(status, margin_warn, transition_warn_distance)
    values = {
        "state": status.state,
        "predicted_state": status.predicted_state,
        "alpha_rad": _number(status.alpha),
        "alpha_rate_rad_s": _number(status.alpha_rate),
        "phase_lag_deg": _number(math.degrees(status.phase_lag)),
        "omega_rad_s": _number(status.omega),
        "setpoint_rad_s": _number(setpoint),
        "delta_m_load_nm": _number(status.delta_m_load),
        "m_sync_max_nm": _number(status.m_sync_max),
        "margin_nm": _number(status.margin),
        "c_factor": _number(status.c_factor),
        "machine_class": str(status.machine_class),
        "nearest_transition_rad_s": _number(status.nearest_transition),
        "held_state_stable": ("true" if status.held_stable else "false")
        if status.state in ("desired", "undesired") else "none",
        "dynamic_margin_1_s": _number(status.dynamic_margin),
        "slip_count": str(int(status.slip_count)),
        "sim_time_s": _number(status.t),
    }
    return _status(SYNC_STATUS_NAME, level, message, hardware_id, values)


def simulation_status(sim_time: float, target_rtf: float, achieved_rtf: float, overruns: int,
                      new_overruns: int, halted: str, hardware_id: str) -> DiagnosticStatus:
    """DiagnosticStatus 'conveyor_twin: simulation': time, target/achieved real-time factor, overruns."""
    if halted:
        level, message = DiagnosticStatus.ERROR, halted
    elif new_overruns:
        level, message = DiagnosticStatus.WARN, f"{new_overruns} overruns: cannot keep the real-time factor"
    else:
        level, message = DiagnosticStatus.OK, "running"
    values = {
        "sim_time_s": _number(sim_time),
        "real_time_factor_target": "as fast as possible" if target_rtf == 0.0 else _number(target_rtf),
        "real_time_factor_achieved": _number(achieved_rtf),
        "overruns": str(overruns),
    }
    return _status(SIM_STATUS_NAME, level, message, hardware_id, values)


def _status(name: str, level: bytes, message: str, hardware_id: str, values: dict) -> DiagnosticStatus:
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=v) for k, v in values.items()])
