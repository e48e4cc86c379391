"""The twin's topics and messages as plain data, without ROS: what ros/interface.py publishes and what an MCAP
recording (mcap_recording.py) holds.

Topic names are relative to the twin's namespace; types are ROS 2 resource names. The builders return the
messages as mappings with the fields of their .msg definitions (msg_definitions/), which mcap_ros2 encodes to
CDR; ros/interface.py fills rclpy messages from the same conventions (test_recording.py holds the bytes equal).
Frames (docs/model.md): x across the trough, y along it, z up; body rotations (phi, theta, Psi) about x, y, z.
"""
from __future__ import annotations

import math

import numpy as np

from .model.equations import PHI, PSI, THETA
from .model.imu import IDEAL_VARIANCE

STATE_TOPICS = {
    "rotor_states": "sensor_msgs/msg/JointState",
    "phase_difference": "std_msgs/msg/Float64",
    "trough/accel": "geometry_msgs/msg/AccelStamped",
    "trough/imu": "sensor_msgs/msg/Imu",
}
"""The state topics of a twin and their types."""
INPUT_TOPICS = {"speed_setpoint": "std_msgs/msg/Float64", "load_torques": "std_msgs/msg/Float64MultiArray"}
"""The inputs a recording holds: the inverter setpoint [rad/s] and the rotor loads (M_load1, M_load2) [N m]."""
DIAGNOSTICS_TOPIC, DIAGNOSTICS_TYPE = "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"
CLOCK_TOPIC, CLOCK_TYPE = "/clock", "rosgraph_msgs/msg/Clock"
TOPIC_TYPES = {**STATE_TOPICS, DIAGNOSTICS_TOPIC: DIAGNOSTICS_TYPE, **INPUT_TOPICS}
"""Every topic a recording of a twin holds (relative names resolve in the twin's namespace)."""

ROTOR_NAMES = ("vibrator_1", "vibrator_2")
IMU_COVARIANCE = IDEAL_VARIANCE
"""Diagonal of the covariances of an ideal IMU: known and negligible (all-zero would mean unknown)."""
OK, WARN, ERROR = 0, 1, 2
"""diagnostic_msgs/DiagnosticStatus levels (REP-107)."""
HELD_STATES = ("desired", "undesired")
"""The states in which the rotors are held in step."""
MARGIN_WARN, TRANSITION_WARN_DISTANCE = 0.1, 5.0
"""The defaults of the twin's margin_warn [N m] and transition_warn_distance [rad/s] (synchronization_level)."""


def topic_name(namespace: str, topic: str) -> str:
    """The fully qualified name of ``topic`` in ``namespace`` ('/' or '/line1'); absolute topics stay."""
    if topic.startswith("/"):
        return topic
    return f"{namespace.rstrip('/')}/{topic}"


def nanoseconds(seconds: float) -> int:
    """A non-negative time [s] in whole nanoseconds (the stamps of the twin's messages)."""
    return int(round(seconds * 1e9))


def stamp_parts(seconds: float) -> tuple[int, int]:
    """(sec, nanosec) of builtin_interfaces/Time of a non-negative time [s]."""
    return divmod(nanoseconds(seconds), 1_000_000_000)


def stamp(seconds: float) -> dict:
    """builtin_interfaces/Time of a non-negative time [s]."""
    sec, nanosec = stamp_parts(seconds)
    return {"sec": sec, "nanosec": nanosec}


def wrap_position(angle: float) -> float:
    """Angle wrapped to [-pi, pi) (JointState position)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


# --- the state messages' numbers: the one Sample -> message mapping ------------------------------------------
# Each state message's changing numbers as FIELDS, (path, kind) pairs (kind: "array" of floats, "scalar", or the
# axes of a Vector3 "xyz" / Quaternion "xyzw"), and a function of the model's values that gives them in that
# order. The mappings below, ros/interface.py's rclpy messages and ros/state_messages.py's serialized ones are
# all built from these.

ROTOR_FIELDS = (("position", "array"), ("velocity", "array"), ("effort", "array"))
"""sensor_msgs/JointState of both rotors (ROTOR_NAMES): ``rotor_values``."""
PHASE_FIELDS = (("data", "scalar"),)
"""std_msgs/Float64: ``phase_values``."""
ACCEL_FIELDS = (("accel.linear", "xyz"), ("accel.angular", "xyz"))
"""geometry_msgs/AccelStamped of the centre C: ``accel_values``."""
IMU_FIELDS = (("orientation", "xyzw"), ("angular_velocity", "xyz"), ("linear_acceleration", "xyz"))
"""sensor_msgs/Imu at P (REP-145): ``imu_values``."""
BODY_ROTATIONS = (PHI, THETA, PSI)
"""Indices of the body rotations about x, y, z in a body 6-vector (eq 2.8)."""


def rotor_values(sample) -> tuple[list, list, list]:
    """JointState position [rad] in [-pi, pi), velocity [rad/s], effort = M_el [N m] of both rotors."""
    phi1, phi2 = sample.phi.tolist()
    return [wrap_position(phi1), wrap_position(phi2)], sample.omega.tolist(), sample.m_el.tolist()


def phase_values(sample) -> tuple[list]:
    """The phase difference alpha = phi2 - phi1 in (-pi, pi] [rad]."""
    return [float(sample.alpha)],


def accel_values(sample) -> tuple[list, list]:
    """Acceleration of C: linear (x_C'', y_C'', z_C'') [m/s^2], angular (phi'', theta'', Psi'') [rad/s^2]."""
    acceleration = sample.body_acceleration.tolist()
    return acceleration[:3], [acceleration[i] for i in BODY_ROTATIONS]


def imu_values(specific_force, angular_velocity, orientation) -> tuple[list, list, list]:
    """An IMU reading (arrays): orientation (x, y, z, w), angular velocity [rad/s] and specific force a_P - g
    [m/s^2] in body axes."""
    return orientation.tolist(), angular_velocity.tolist(), specific_force.tolist()


def imu_covariances(accel_variance: float = IMU_COVARIANCE, gyro_variance: float = IMU_COVARIANCE) -> dict:
    """trough/imu's covariance fields: diagonal, the sensor's variances (an ideal sensor's IMU_COVARIANCE); the
    orientation is the model's (IMU_COVARIANCE)."""
    def diagonal(variance):
        return [variance, 0.0, 0.0, 0.0, variance, 0.0, 0.0, 0.0, variance]

    return {"orientation_covariance": diagonal(IMU_COVARIANCE), "angular_velocity_covariance": diagonal(gyro_variance),
            "linear_acceleration_covariance": diagonal(accel_variance)}


def fields_mapping(fields, values) -> dict:
    """The nested mapping of ``fields`` ((path, kind) pairs) set to ``values`` (one sequence per field)."""
    mapping: dict = {}
    for (path, kind), numbers in zip(fields, values):
        *parents, last = path.split(".")
        node = mapping
        for name in parents:
            node = node.setdefault(name, {})
        node[last] = list(numbers) if kind == "array" else numbers[0] if kind == "scalar" else dict(zip(kind, numbers))
    return mapping


def _header(seconds: float, frame_id: str = "") -> dict:
    return {"stamp": stamp(seconds), "frame_id": frame_id}


def rotor_states(sample) -> dict:
    """JointState of both rotors (ROTOR_FIELDS)."""
    return {"header": _header(sample.t), "name": list(ROTOR_NAMES), **fields_mapping(ROTOR_FIELDS,
                                                                                     rotor_values(sample))}


def phase_difference(sample) -> dict:
    return fields_mapping(PHASE_FIELDS, phase_values(sample))


def trough_accel(sample, frame_id: str) -> dict:
    """AccelStamped of C (ACCEL_FIELDS)."""
    return {"header": _header(sample.t, frame_id), **fields_mapping(ACCEL_FIELDS, accel_values(sample))}


def trough_imu(t: float, specific_force, angular_velocity, orientation, frame_id: str,
               accel_variance: float = IMU_COVARIANCE, gyro_variance: float = IMU_COVARIANCE) -> dict:
    """sensor_msgs/Imu of one reading (IMU_FIELDS) stamped t [s], with the sensor's variances (``imu_covariances``)."""
    return {"header": _header(t, frame_id), **imu_covariances(accel_variance, gyro_variance),
            **fields_mapping(IMU_FIELDS, imu_values(np.asarray(specific_force, float),
                                                    np.asarray(angular_velocity, float),
                                                    np.asarray(orientation, float)))}


def speed_setpoint(omega_s: float) -> dict:
    return {"data": float(omega_s)}


def load_torques(m_load1: float, m_load2: float) -> dict:
    return {"layout": {"dim": [], "data_offset": 0}, "data": [float(m_load1), float(m_load2)]}


def diagnostic_array(t: float, statuses: list[dict]) -> dict:
    """DiagnosticArray of statuses (``diagnostic_status``) stamped t [s]."""
    return {"header": _header(t), "status": statuses}


def diagnostic_status(name: str, level: int, message: str, hardware_id: str, values: dict) -> dict:
    return {"level": level, "name": name, "message": message, "hardware_id": hardware_id,
            "values": [{"key": k, "value": v} for k, v in values.items()]}


# --- the synchronization status (issue 5) ------------------------------------------------------------------

RATE_RESOLUTION = 1e-6
"""[rad/s] of alpha_rate_rad_s, and LAG_RESOLUTION_DEG [deg] of phase_lag_deg (about alpha_rad's six digits):
a pair held at alpha = pi reads 0, not the round-off of its derivative (1e-13)."""
LAG_RESOLUTION_DEG = 1e-4


def resolved(value: float, resolution: float) -> float:
    """``value`` rounded to a multiple of ``resolution`` (0.0, never -0.0; non-finite values unchanged)."""
    return round(value / resolution) * resolution + 0.0 if math.isfinite(value) else value


def number(value: float, form: str = ".6g") -> str:
    """Diagnostic value text of a number in ``form``; 'none' for a non-finite one (never 'nan')."""
    return format(value, form) if math.isfinite(value) else "none"


def synchronization_level(status, margin_warn: float, transition_warn_distance: float,
                          analysis_error: str = "") -> tuple[int, str]:
    """Level and message of the synchronization status: ERROR undesired or unsynchronized, WARN while
    starting, when the analysis is not available (``analysis_error``) or gives no margin at this speed, when
    the margin is below ``margin_warn`` [N m], when the analysis predicts the other state at this speed, or
    when the predicted state changes within ``transition_warn_distance`` [rad/s] of the current speed; OK
    otherwise."""
    if status.state in ("undesired", "unsynchronized"):
        return ERROR, f"{status.state} state"
    if status.state == "starting":
        return WARN, "starting"
    if analysis_error:
        return WARN, f"desired; analysis not available: {analysis_error}"
    if not math.isfinite(status.margin):
        return WARN, "desired; the analysis gives no M_sync,max at this speed"
    if status.margin < margin_warn:
        return WARN, f"desired, low margin {status.margin:.3g} N m"
    if status.predicted_state != status.state:
        return WARN, f"desired, but {status.predicted_state} is predicted at this speed"
    distance = abs(status.nearest_transition - status.omega)
    if math.isfinite(distance) and distance < transition_warn_distance:
        return WARN, f"desired, state change predicted at {status.nearest_transition:.4g} rad/s"
    return OK, "desired"


def synchronization_values(status, setpoint: float, analysis_error: str = "", extra: dict | None = None
                           ) -> dict[str, str]:
    """The key/values of the synchronization status (strings, SI units, 'none' where there is no number): the
    estimator's, then ``extra`` (the twin's faults and look-ahead, ros/interface.py), then the time."""
    values = {
        "state": status.state,
        "predicted_state": status.predicted_state,
        "alpha_rad": number(status.alpha),
        "alpha_rate_rad_s": number(resolved(status.alpha_rate, RATE_RESOLUTION)),
        "phase_lag_deg": number(resolved(math.degrees(status.phase_lag), LAG_RESOLUTION_DEG)),
        "omega_rad_s": number(status.omega),
        "setpoint_rad_s": number(setpoint),
        "delta_m_load_nm": number(status.delta_m_load),
        "m_sync_max_nm": number(status.m_sync_max),
        "margin_nm": number(status.margin),
        "c_factor": number(status.c_factor),
        "machine_class": str(status.machine_class),
        "nearest_transition_rad_s": number(status.nearest_transition),
        "held_state_stable": ("true" if status.held_stable else "false") if status.state in HELD_STATES else "none",
        "dynamic_margin_1_s": number(status.dynamic_margin),
        "slip_count": str(int(status.slip_count)),
        "motion": str(status.motion),
        "alpha_swing_rad": number(status.alpha_swing),
        **(extra or {}),
        "sim_time_s": number(status.t),
    }
    if analysis_error:
        values.update(predicted_state="none", nearest_transition_rad_s="none")
    return values
