"""``vibsync-sim --mcap``: a scenario's run as the twin would have published it, in a ROS 2 MCAP file.

On the per-sample path (runner.run_scenario_per_sample) each output sample gives rotor_states,
phase_difference and trough/accel, stamped with its simulated time; trough/imu comes from the scenario's IMU
(model/imu.py, parameters ``imu``) at the sensor's own rate, a lost sample not written; /diagnostics holds the
synchronization status (messages.synchronization_values, the twin's keys and levels, status name
``/conveyor_twin: synchronization``) at t = 0, every DIAGNOSTIC_PERIOD of simulated time and at each change of
state; speed_setpoint and load_torques hold the inputs (the setpoint [rad/s], (M_load1, M_load2) [N m]) at the
start and wherever the scenario changes them, stamped at the time they take effect (the twin's inputs as
commands). The topics are in the root namespace; the messages are those of messages.py.
"""
from __future__ import annotations

from pathlib import Path

from . import messages as m
from .mcap_recording import McapRecorder
from .model.imu import ImuSamples, ImuSensor, imu_variances

DIAGNOSTIC_PERIOD = 1.0
"""[s] of simulated time between two /diagnostics messages (the twin's default diagnostic_period)."""
NAMESPACE = "/"
STATUS_NAME = "/conveyor_twin: synchronization"
TROUGH_FRAME_ID, IMU_FRAME_ID = "trough", "trough_imu"
"""The frames of the twin's default parameters trough_frame_id and imu_frame_id."""


class SimRecording:
    """The observers of a per-sample run that write its MCAP file (module docstring); ``close`` finishes it."""

    def __init__(self, path: str | Path, scenario):
        self.recorder = McapRecorder(path)
        self.scenario = scenario
        self.hardware_id = f"vibsync-sim {scenario.name}"
        self.topics = {topic: m.topic_name(NAMESPACE, topic) for topic in m.TOPIC_TYPES}
        for topic, type_name in m.TOPIC_TYPES.items():
            self.recorder.channel(self.topics[topic], type_name)
        self._next_diagnostic = 0.0
        self._state = None
        self._inputs = None                # (setpoint, m_load1, m_load2) last written
        self._previous_t = 0.0             # time of the previous output sample: the inputs apply from there

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic (fully qualified names)."""
        return self.recorder.counts

    def _write(self, topic: str, t: float, message) -> None:
        self.recorder.write_message(self.topics[topic], m.nanoseconds(t), message)

    def on_sample(self, sample, status) -> None:
        """A per-sample observer: the state topics, the inputs when they change, /diagnostics when due."""
        t = sample.t
        inputs = (float(sample.setpoint), *(float(v) for v in sample.rotor_loads))
        if inputs != self._inputs:
            applied = self._previous_t if self._inputs is not None else t
            if self._inputs is None or inputs[0] != self._inputs[0]:
                self._write("speed_setpoint", applied, m.speed_setpoint(inputs[0]))
            if self._inputs is None or inputs[1:] != self._inputs[1:]:
                self._write("load_torques", applied, m.load_torques(*inputs[1:]))
            self._inputs = inputs
        self._write("rotor_states", t, m.rotor_states(sample))
        self._write("phase_difference", t, m.phase_difference(sample))
        self._write("trough/accel", t, m.trough_accel(sample, TROUGH_FRAME_ID))
        if t >= self._next_diagnostic - 1e-9 or status.state != self._state:
            self._next_diagnostic, self._state = t + DIAGNOSTIC_PERIOD, status.state
            self._write(m.DIAGNOSTICS_TOPIC, t, m.diagnostic_array(t, [self._synchronization(sample, status)]))
        self._previous_t = t

    def _synchronization(self, sample, status) -> dict:
        """The twin's level, message and values of the estimator; the active faults named (the twin's look-ahead
        margins and forecast are not part of a recording)."""
        faults = self.scenario.parameters_at(sample.t).faults.active()
        level, message = m.synchronization_level(status, m.MARGIN_WARN, m.TRANSITION_WARN_DISTANCE)
        if faults:
            level, message = max(level, m.WARN), f"{message}; fault: {', '.join(faults)}"
        values = m.synchronization_values(status, sample.setpoint, extra={"active_faults": ", ".join(faults) or "none"})
        return m.diagnostic_status(STATUS_NAME, level, message, self.hardware_id, values)

    def on_imu(self, sensor: ImuSensor, before: float, readings: ImuSamples) -> None:
        """An IMU observer: one trough/imu message per sample the sensor kept, stamped at its time."""
        dt = self.scenario.dt
        for steps, force, rate, orientation, kept in zip(readings.steps.tolist(), readings.specific_force,
                                                         readings.angular_velocity, readings.orientation,
                                                         readings.kept.tolist()):
            if kept:
                t = before + steps * dt
                self._write("trough/imu", t, m.trough_imu(t, force, rate, orientation, IMU_FRAME_ID,
                                                          *imu_variances(sensor)))

    def close(self) -> None:
        self.recorder.close()
