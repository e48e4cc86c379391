"""What the conveyor twin sends: the state topics, /clock, /diagnostics and the Rerun live view.

TwinOutputs is called by the stepping thread only (stepper.Stepper, whose module docstring lists
the calls); it publishes and formats, and never steps or changes the model.
"""
from __future__ import annotations

import math
import threading

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64

from ..messages import nanoseconds, stamp_parts
from ..model import analysis
from ..model.parameters import ParameterError
from ..model.simulation import ConveyorSimulation, Sample
from . import interface as ri
from .state_messages import StateMessages


class TwinOutputs:
    """The twin's publishers (created on ``node``) and its Rerun logger ``rerun`` (or None)."""

    def __init__(self, node: Node, sample: Sample, *, trough_frame_id: str, imu_frame_id: str, margin_warn: float,
                 transition_warn_distance: float, rerun=None, foresight=None, record: str = "",
                 imu_variances: tuple[float, float] = (ri.IMU_COVARIANCE, ri.IMU_COVARIANCE)):
        name = node.get_fully_qualified_name()
        self.logger = node.get_logger()
        self.hardware_id = f"vibsync_ros twin {name}"
        self.status_names = (ri.status_name(name, ri.SYNCHRONIZATION_TASK), ri.status_name(name, ri.SIMULATION_TASK))
        self.margin_warn = margin_warn
        self.transition_warn_distance = transition_warn_distance
        self.rerun = rerun
        self.foresight = foresight  # foresight.Foresight: the look-ahead's outlooks for the diagnostics, or None
        self.maintenance = analysis.MaintenanceTable()  # built at the first diagnostic with a motor off
        # The state messages, serialized once and refilled in place at every publication.
        self.state_messages = StateMessages(sample, trough_frame_id, imu_frame_id, imu_variances)
        self.pub_rotors = node.create_publisher(JointState, "rotor_states", ri.STATE_QOS)
        self.pub_alpha = node.create_publisher(Float64, "phase_difference", ri.STATE_QOS)
        self.pub_accel = node.create_publisher(AccelStamped, "trough/accel", ri.STATE_QOS)
        self.pub_imu = node.create_publisher(Imu, "trough/imu", ri.STATE_QOS)
        self.pub_diagnostics = node.create_publisher(DiagnosticArray, "/diagnostics", ri.STATE_QOS)
        self.pub_clock = node.create_publisher(Clock, "/clock", ri.CLOCK_QOS)
        self.recording = Recording(record, (self.pub_rotors, self.pub_alpha, self.pub_accel, self.pub_imu,
                                            self.pub_diagnostics)) if record else None

    def use_settings(self, names: dict) -> None:
        """Accepted values of the output settings among the parameters ``names``."""
        self.margin_warn = names.get("margin_warn", self.margin_warn)
        self.transition_warn_distance = names.get("transition_warn_distance", self.transition_warn_distance)

    def state(self, sample: Sample, status, time: float) -> None:
        """rotor_states, phase_difference and trough/accel of ``sample`` stamped ``time`` [s] (only finite ones;
        trough/imu is ``imu``), and the live view (``status()``: the estimator's SyncStatus)."""
        if self.rerun is not None:
            self.rerun.log(sample, status())
        rotors, alpha, accel = self.state_messages.serialize(sample, stamp_parts(time))
        for publisher, message, inputs in (
                (self.pub_rotors, rotors, (sample.phi, sample.omega, sample.m_el)),
                (self.pub_alpha, alpha, (sample.alpha,)),
                (self.pub_accel, accel, (sample.body_acceleration,))):
            self._publish(publisher, message, time, sample.finite or ri.finite(*inputs))

    def imu(self, time: float, values: tuple[list, list, list]) -> None:
        """trough/imu: one reading of the IMU (model/imu.py, as messages.imu_values gives it) stamped ``time`` [s]
        (only a finite one)."""
        message = self.state_messages.imu.fill(stamp_parts(time), *values)
        self._publish(self.pub_imu, message, time, all(map(math.isfinite, values[0] + values[1] + values[2])))

    def _publish(self, publisher, message: bytes, time: float, finite: bool) -> None:
        """Publish (and record) a serialized message whose inputs are finite; log the others."""
        if not finite:
            self.logger.error(f"not publishing {publisher.topic_name}: non-finite model output",
                              throttle_duration_sec=1.0)
            return
        publisher.publish(message)
        if self.recording is not None:
            self.recording.write(publisher.topic_name, time, message)

    def clock(self, time: float) -> None:
        """/clock at ``time`` [s]."""
        self.pub_clock.publish(Clock(clock=ri.stamp(time)))

    def diagnostics(self, time: float, status, figures, sim: ConveyorSimulation, analysis_error: str) -> None:
        """/diagnostics stamped ``time`` [s]: '<node>: synchronization' from the estimator's ``status`` (none
        after a reset until the first sample) and '<node>: simulation' from ``figures`` (stepper.RunFigures)."""
        statuses = [ri.simulation_status(figures, self.hardware_id, self.status_names[1], sim.compiled)]
        if status is not None:
            faults = self._faults(sim)
            outlooks = self.foresight.current(sim) if self.foresight is not None else ri.Outlooks()
            statuses.insert(0, ri.synchronization_status(
                status, sim.setpoint, self.hardware_id, self.margin_warn, self.transition_warn_distance,
                self.status_names[0], analysis_error, faults, outlooks, tuple(float(w) for w in sim.rotor_speeds)))
            if self.rerun is not None:       # the live view's Status panel: the faults and the margins /diagnostics has
                self.rerun.set_faults(faults.active, ri.maintenance_margin(status.state, faults, outlooks),
                                      static_margin=faults.static_margin)
        array = DiagnosticArray(status=statuses)
        array.header.stamp = ri.stamp(time)
        self.pub_diagnostics.publish(array)
        if self.recording is not None:
            self.recording.write(self.pub_diagnostics.topic_name, time, serialize_message(array))

    def record_input(self, topic: str, type_name: str, message, time: float) -> None:
        """A command the twin received on ``topic`` (fully qualified, of ``type_name``), at twin time [s]."""
        if self.recording is not None:
            self.recording.write(topic, time, serialize_message(message), type_name)

    def _faults(self, sim: ConveyorSimulation) -> ri.ActiveFaults:
        """The active faults and, with one motor without supply, its rotor's maintenance margin
        (analysis.MaintenanceTable: at the speed of the rotor whose motor runs)."""
        parameters = sim.parameters
        margin = self.maintenance.margin(parameters, sim.rotor_speeds, sim.rotor_loads)
        tripped = analysis.tripped_rotors(parameters)
        return ri.ActiveFaults(parameters.faults.active(), margin, tripped[0] if len(tripped) == 1 else 0)

    def event(self, text: str, level: str) -> None:
        """A line in the live view's text log."""
        if self.rerun is not None:
            self.rerun.event(text, level=level)

    def close(self) -> None:
        """Release the Rerun sink (never blocks long: the logger owns that) and finish the recording."""
        if self.rerun is not None:
            self.rerun.close()
            self.rerun = None
        if self.recording is not None:
            self.recording.close()


class Recording:
    """The twin's ``record`` file (mcap_recording.McapRecorder): what it publishes and the commands it receives,
    from two threads (the stepping thread, the executor's), stamped on the twin clock."""

    def __init__(self, path: str, publishers):
        """ParameterError naming ``record`` when the file cannot be written or the mcap packages are missing."""
        from ..mcap_recording import McapRecorder  # extra 'record'

        try:
            self.recorder = McapRecorder(path)
        except (ImportError, OSError) as error:
            raise ParameterError(f"record = {path!r}: {error}") from None
        self.lock = threading.Lock()
        for publisher in publishers:
            self.recorder.channel(publisher.topic_name, _type_name(publisher.msg_type))

    def write(self, topic: str, time: float, data: bytes, type_name: str = "") -> None:
        with self.lock:
            if type_name:
                self.recorder.channel(topic, type_name)
            self.recorder.write(topic, nanoseconds(time), data)

    def close(self) -> None:
        with self.lock:
            self.recorder.close()


def _type_name(message_type) -> str:
    """'pkg/msg/Type' of an rclpy message class."""
    package = message_type.__module__.split(".")[0]
    return f"{package}/msg/{message_type.__name__}"
