"""Messages of the conveyor twin: QoS profiles and builders from model samples (no node state).

Frames (parameters.py, docs/model.md): x transverse to the trough, y along it (conveying
direction), z up along the rotor axes. Small body rotations (phi, theta, Psi) about
(x, y, z) as in eq 2.3.

Diagnostics (the twin's and sync_monitor's): each status is named ``<fully qualified node name>: <task>``
(``status_name``); its values are text: numbers in the SI unit their key ends with (``_rad_s``, ``_nm``,
``_s``), ``true``/``false``, a state name, and ``none`` where the quantity has no value at that moment
(a number that is not finite, never ``nan``; a prediction without the analysis; no active fault). One
quantity has one key in both nodes (the rotor speed: ``omega_rad_s``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from .. import messages
from ..messages import HELD_STATES, IMU_COVARIANCE, ROTOR_NAMES, number
from ..model.simulation import Sample

if TYPE_CHECKING:  # the stepper, no ROS, makes them; only their type here
    from .stepper import RunFigures

INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
"""The inputs of the package's nodes: the twin's commands (speed_setpoint, load_torque, load_torques) and
sync_monitor's trough/imu.

Best effort, so that every publisher matches: a reliable one (default QoS, scenario_player, the twin's
trough/imu) and a best-effort one (sensor-data QoS, REP-2003: teleop and joystick nodes, most IMU
drivers); a reliable subscription refuses the latter. Depth 1000: a burst of up to 1000 messages waits
in the reader while its executor is busy; a reader that falls further behind loses messages. A user
who wants every one from a reliable publisher sets the standard override
``qos_overrides.<topic as resolved>.subscription.reliability:=reliable`` (sync_monitor offers it)."""

COMMANDER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
"""What a program that sends commands to the twin should publish with (scenario_player): reliable,
a burst of up to 1000 kept for a slow reader."""

STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""State topics: reliable so monitors see every sample; reliable and best-effort subscribers both match.

A reliable writer with KEEP_LAST overwrites what a slow reader has not acknowledged yet, so the depth
is the reader stall that costs no sample: 1000 messages, 10 s of simulated time at the default 100 Hz,
10 s / r of wall time at real-time factor r. A reader that stays slower than the twin loses samples at
any depth: pace the twin."""

CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""/clock: only the newest time matters; rclpy's best-effort TimeSource subscription matches it."""


SYNCHRONIZATION_TASK, SIMULATION_TASK = "synchronization", "simulation"


def status_name(node_name: str, task: str) -> str:
    """Diagnostic status name ``<fully qualified node name>: <task>``, as diagnostic_updater names them with
    ``diagnostic_updater.use_fqn``: twins in different namespaces publish different names."""
    return f"{node_name}: {task}"


SYNC_STATUS_NAME = status_name("/conveyor_twin", SYNCHRONIZATION_TASK)
SIM_STATUS_NAME = status_name("/conveyor_twin", SIMULATION_TASK)
"""The status names of a twin with the default node name and no namespace."""


def stamp(seconds: float, into: Time | None = None) -> Time:
    """builtin_interfaces/Time of a non-negative time [s]; fills ``into`` (a Time of an earlier call) when given."""
    seconds_part, nanoseconds = messages.stamp_parts(seconds)
    if into is None:
        return Time(sec=seconds_part, nanosec=nanoseconds)
    into.sec, into.nanosec = seconds_part, nanoseconds
    return into


def finite(*values) -> bool:
    """True when every number (scalars or arrays) is finite: nothing else is published."""
    return all(bool(np.all(np.isfinite(v))) for v in values)


def set_fields(message, fields, values) -> None:
    """Set the ``fields`` of an rclpy message ((path, kind) pairs, messages.py) to ``values`` (one sequence each)."""
    for (path, kind), numbers in zip(fields, values):
        *parents, last = path.split(".")
        parent = message
        for name in parents:
            parent = getattr(parent, name)
        if kind == "array":
            setattr(parent, last, list(numbers))
        elif kind == "scalar":
            setattr(parent, last, numbers[0])
        else:
            vector = getattr(parent, last)
            for axis, value in zip(kind, numbers):
                setattr(vector, axis, value)


def rotor_states(sample: Sample, time: Time) -> JointState:
    """JointState of both rotors (messages.ROTOR_FIELDS): position [rad] in [-pi, pi), velocity [rad/s],
    effort = M_el [N m]."""
    message = JointState(name=list(ROTOR_NAMES))
    message.header.stamp = time
    set_fields(message, messages.ROTOR_FIELDS, messages.rotor_values(sample))
    return message


def trough_accel(sample: Sample, time: Time, frame_id: str) -> AccelStamped:
    """Acceleration of the centre C (messages.ACCEL_FIELDS): linear (x_C'', y_C'', z_C'') [m/s^2], angular
    (phi'', theta'', Psi'') [rad/s^2]."""
    message = AccelStamped()
    message.header.frame_id, message.header.stamp = frame_id, time
    set_fields(message, messages.ACCEL_FIELDS, messages.accel_values(sample))
    return message


def trough_imu(sample: Sample, time: Time, frame_id: str,
               variances: tuple[float, float] = (IMU_COVARIANCE, IMU_COVARIANCE)) -> Imu:
    """Virtual IMU at P (REP-145, messages.IMU_FIELDS) of the model's true values (``Sample.imu_*``,
    model/kinematics.py: exact rotation, gravity of the simulation): specific force a_P - g and angular velocity in
    body axes, orientation; ``variances``: the diagonals of the accelerometer's and the gyroscope's covariances."""
    message = Imu()
    message.header.frame_id, message.header.stamp = frame_id, time
    for name, covariance in messages.imu_covariances(*variances).items():
        setattr(message, name, covariance)
    set_fields(message, messages.IMU_FIELDS, messages.imu_values(sample.imu_specific_force,
                                                                 sample.imu_angular_velocity, sample.imu_orientation))
    return message


_LEVEL_BYTES = {messages.OK: DiagnosticStatus.OK, messages.WARN: DiagnosticStatus.WARN,
                messages.ERROR: DiagnosticStatus.ERROR}


@dataclass(frozen=True)
class Outlooks:
    """What the twin's look-ahead (model/lookahead.py) says from a recent copy of its state (issue 18 §4-5).

    ``trip_margins``: per motor, the extra resistance [N m] a sudden supply trip of it survives now (a motor
    already without supply: the maintenance margin of its rotor; nan where not computed); ``slip_after``: per
    rotor, the time [s] until the look-ahead's trip makes it slip (inf: it does not); ``forecast``: a
    lookahead.Forecast or None."""

    trip_margins: tuple[float, float] = (math.nan, math.nan)
    slip_after: tuple[float, float] = (math.inf, math.inf)
    forecast: object = None


def synchronization_level(status, margin_warn: float, transition_warn_distance: float,
                          analysis_error: str = "", forecast=None) -> tuple[bytes, str]:
    """Level and message of the synchronization status (issue 5): ERROR undesired or unsynchronized, WARN
    while starting, when the analysis is not available (``analysis_error``) or gives no margin at this
    speed, when the margin is below ``margin_warn`` [N m], when the analysis predicts the other state at
    this speed, when the predicted state changes within ``transition_warn_distance`` [rad/s] of the
    current speed, or when the look-ahead's ``forecast`` (lookahead.Forecast) has a state change within its
    horizon (issue 18 §5); OK otherwise. The forecast's next change is named in every message."""
    level, message = _level_now(status, margin_warn, transition_warn_distance, analysis_error)
    if forecast is None or not forecast.changes:
        return level, message
    return max(level, DiagnosticStatus.WARN), (f"{message}; forecast: {forecast.next_state} in "
                                               f"{forecast.change_in:.3g} s")


def _level_now(status, margin_warn: float, transition_warn_distance: float, analysis_error: str) -> tuple[bytes, str]:
    level, message = messages.synchronization_level(status, margin_warn, transition_warn_distance, analysis_error)
    return _LEVEL_BYTES[level], message


@dataclass(frozen=True)
class ActiveFaults:
    """What the synchronization status says of the faults (issue 14): FaultParameters.active() and, with one
    motor without supply, its rotor (``tripped``, 0 otherwise) and the static maintenance margin of that rotor
    at the current speed [N m] (analysis.maintenance_margin, averaged over the held orbit; nan otherwise)."""

    active: tuple[str, ...] = ()
    static_margin: float = math.nan
    tripped: int = 0


def maintenance_margin(state: str, faults: ActiveFaults, outlooks: Outlooks) -> float:
    """The tripped rotor's maintenance margin [N m] by look-ahead, while the pair holds it in step; nan otherwise
    (no margin is a margin while the rotor slips)."""
    if not faults.tripped or state not in HELD_STATES:
        return math.nan
    return outlooks.trip_margins[faults.tripped - 1]


def with_faults(level: bytes, message: str, faults: ActiveFaults, state: str,
                outlooks: Outlooks = Outlooks()) -> tuple[bytes, str]:
    """An active fault makes the status at least WARN, and the message names it. With one motor without supply
    it says whether its rotor is in step (a held state) or out of step, and, held, the look-ahead's maintenance
    margin and the static one, each labelled; out of step, no margin (issue 18 §6)."""
    if not faults.active:
        return level, message
    text = f"{message}; fault: {', '.join(faults.active)}"
    rotor = faults.tripped
    if rotor:
        text += f" ({_tripped_rotor(rotor, state, faults, outlooks)})"
    return max(level, DiagnosticStatus.WARN), text


def _tripped_rotor(rotor: int, state: str, faults: ActiveFaults, outlooks: Outlooks) -> str:
    if state not in HELD_STATES:
        return f"rotor {rotor} out of step: the trough does not keep it"
    static = (f"static {faults.static_margin:+.3g} N m" if math.isfinite(faults.static_margin)
              else "no static margin at this speed")
    margin, slip_after = outlooks.trip_margins[rotor - 1], outlooks.slip_after[rotor - 1]
    if not math.isfinite(margin):
        return f"rotor {rotor} in step through the trough; look-ahead pending, {static}"
    if math.isfinite(slip_after):
        return (f"rotor {rotor} in step now, out of step in {slip_after:.3g} s by look-ahead: "
                f"maintenance margin {margin:+.3g} N m, {static}")
    return (f"rotor {rotor} kept in step through the trough: maintenance margin {margin:+.3g} N m by look-ahead, "
            f"{static}")


def synchronization_status(status, setpoint: float, hardware_id: str, margin_warn: float,
                           transition_warn_distance: float, name: str = SYNC_STATUS_NAME,
                           analysis_error: str = "", faults: ActiveFaults = ActiveFaults(),
                           outlooks: Outlooks = Outlooks(),
                           rotor_speeds=(math.nan, math.nan)) -> DiagnosticStatus:
    """DiagnosticStatus '<node>: synchronization' from an estimator SyncStatus; without the analysis
    (``analysis_error``) its predictions read 'none'; active faults are named (``with_faults``); the look-ahead's
    trip margins and forecast (``outlooks``) given where the rotors are held; each rotor's speed beside their
    filtered mean (they differ when a motor trips or the pair slips)."""
    level, message = with_faults(*synchronization_level(status, margin_warn, transition_warn_distance,
                                                        analysis_error, outlooks.forecast),
                                 faults, status.state, outlooks)
    held = status.state in HELD_STATES
    values = messages.synchronization_values(status, setpoint, analysis_error, {
        "omega1_rad_s": number(rotor_speeds[0]),
        "omega2_rad_s": number(rotor_speeds[1]),
        "active_faults": ", ".join(faults.active) or "none",
        "tripped_rotor": "none" if not faults.tripped else "in step" if held else "out of step",
        "maintenance_margin_nm": number(maintenance_margin(status.state, faults, outlooks)),
        "static_maintenance_margin_nm": number(faults.static_margin),
        **{f"trip_margin_{i}_nm": number(margin if held else math.nan)
           for i, margin in enumerate(outlooks.trip_margins, start=1)},
        **_forecast_values(outlooks.forecast),
    })
    return diagnostic(name, level, message, hardware_id, values)


def _forecast_values(forecast) -> dict:
    """The look-ahead's forecast (lookahead.Forecast) as diagnostic values; 'none' without one."""
    if forecast is None:
        return {"forecast_state": "none", "forecast_horizon_s": "none", "next_state": "none",
                "next_change_in_s": "none"}
    return {"forecast_state": forecast.state, "forecast_horizon_s": number(forecast.horizon),
            "next_state": forecast.next_state or "none", "next_change_in_s": number(forecast.change_in)}


def simulation_status(figures: RunFigures, hardware_id: str, name: str = SIM_STATUS_NAME,
                      compiled: bool = True) -> DiagnosticStatus:
    """DiagnosticStatus '<node>: simulation': ERROR while halted (with the reason), WARN after overruns;
    ``compiled``: whether the model runs compiled code yet (ConveyorSimulation.compiled)."""
    if figures.halted:
        level, message = DiagnosticStatus.ERROR, figures.halted
    elif figures.new_overruns:
        level, message = (DiagnosticStatus.WARN, f"{figures.new_overruns} overruns: cannot keep the real-time "
                          f"factor {figures.target_rtf:g} (achieved {figures.achieved_rtf:.3g})")
    else:
        level, message = DiagnosticStatus.OK, "running"
    values = {
        "sim_time_s": number(figures.sim_time),
        "real_time_factor_target": "as fast as possible" if figures.target_rtf == 0.0 else number(figures.target_rtf),
        "real_time_factor_achieved": number(figures.achieved_rtf),
        "overruns": str(figures.overruns),
        "lost_time_s": number(figures.lost_time),
        "commands": str(figures.commands),
        "rejected_commands": str(figures.rejected_commands),
        "model_code": "compiled" if compiled else "interpreted while numba compiles (first start after an install)",
    }
    return diagnostic(name, level, message, hardware_id, values)


def diagnostic(name: str, level: bytes, message: str, hardware_id: str, values: dict) -> DiagnosticStatus:
    """A DiagnosticStatus with ``values`` (key → text) as its KeyValue list, in their order."""
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=v) for k, v in values.items()])
