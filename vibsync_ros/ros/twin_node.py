"""The ROS 2 node ``conveyor_twin``: a thin adapter from topics to ConveyorSimulation and back.

Interface (README "ROS interface", ``conveyor_twin --help``): subscriptions ``speed_setpoint``,
``load_torque``, ``load_torques``; publications ``rotor_states``, ``phase_difference``,
``trough/accel``, ``trough/imu`` at ``publish_rate`` of simulated time, ``/diagnostics`` every
``diagnostic_period`` of simulated time and on a change of the synchronization state, ``/clock``
while ``real_time_factor`` != 1 (pacing.TwinClock); service ``reset``. Messages are built in
ros_interface.py, parameters declared and checked in ros_parameters.py, steps paced by
pacing.StepPacer.

Threads: the executor thread serves subscriptions, services and parameters and never waits for
the model: it validates what it can and leaves the rest in the stepping thread's inbox. The
stepping thread owns the model, the estimator and every publication, and applies its inbox
between chunks of steps. A third thread builds the estimator's analysis tables after a
parameter change (0.1-1 s), which the stepping thread swaps in when they are ready.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
from collections import deque
from typing import NoReturn

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from ..model import analysis, lookahead
from ..model.equations import N_DOF, ROTOR_INDEX
from ..model.estimator import (
    FAULTS_OUTSIDE_THE_ANALYSIS,
    AnalysisTables,
    SynchronizationEstimator,
    analysis_tables,
    unknown_tables,
)
from ..model.parameters import ParameterError, Parameters
from ..model.simulation import LOAD_LIMIT, ConveyorSimulation, InputError
from ..scenario import InitialState
from . import interface as ri
from .foresight import Foresight
from .pacing import StepPacer, TwinClock
from .parameters import (
    MODEL_LOOKUP,
    SETTINGS,
    apply_changes,
    check_settings,
    declare_model_parameters,
    declare_settings,
    initial_parameters,
    overrides,
    rerun_sink,
    ros_name,
    settings_help,
)
from .state_messages import StateMessages

MAX_PACED_SLEEP = 0.02
"""Longest sleep of the stepping thread [s]: paced, it wakes at each publish boundary (steps follow
measured time, not the sleep); halted, it looks at its inbox this often."""
TICK_BUDGET = 0.005
"""Wall time of stepping after which the stepping thread looks at its inbox again [s]: a run far ahead
of the wall (factor 1000) works in slices and drops what it cannot do as overruns."""
SIGNAL_POLL = 0.25
"""Longest wait of the executor [s]: Python runs signal handlers only between callbacks."""
RTF_WINDOW = 1.0
"""Wall time over which the achieved real-time factor is measured [s]."""
ANALYSIS_FREE = frozenset({"loads.delta_m_load", "loads.m_load_common", "inverter.omega_setpoint"}
                          | {ros_name("faults", name) for name in FAULTS_OUTSIDE_THE_ANALYSIS})
"""Model parameters the estimator's analysis tables do not depend on: changing them builds no tables (a motor
trip, a bearing loss, a motor factor: estimator.analysis_parameters)."""
MAINTENANCE_SPEEDS = 513
"""Speeds in [0, 1.05 omega_max] of the maintenance-margin table built once per parameter set with a motor off."""


class ConveyorTwin(Node):
    """The conveyor twin node."""

    def __init__(self, **kwargs):
        # Undeclared names reach _check_parameters, which refuses them with a reason (rclpy's own refusal
        # names none: "undeclared parameter(s): []", and lets the empty name through).
        super().__init__("conveyor_twin", allow_undeclared_parameters=True, **kwargs)
        declare_settings(self)
        loaded, source = initial_parameters(self)
        self.parameters = declare_model_parameters(self, loaded)  # accepted by the executor thread
        value = lambda name: self.get_parameter(name).value  # noqa: E731
        self._log_configuration(source, overrides(loaded, self.parameters))
        dt = value("dt")
        self.sim = ConveyorSimulation(self.parameters, dt, value("point_p"), gravity=value("gravity"))
        self.initial_rotor_angles = tuple(value("initial_rotor_angles"))
        self._reset_model()
        self.steps_per_publish = max(1, round(1.0 / (value("publish_rate") * dt)))
        tables, self.analysis_error = safe_analysis_tables(self.parameters)
        if self.analysis_error:
            self._report_analysis(self.analysis_error)
        self.estimator = SynchronizationEstimator(self.parameters, self.steps_per_publish * dt, tables=tables)
        self.estimator.update(self.sim.sample())  # compiles its state machine now (~2 s on a cold numba cache),
        self.estimator.reset()                    # not in the first chunk, where it was an overrun of ~2 s
        self.diagnostic_period = value("diagnostic_period")
        self.trough_frame_id, self.imu_frame_id = value("trough_frame_id"), value("imu_frame_id")
        self.margin_warn = value("margin_warn")
        self.transition_warn_distance = value("transition_warn_distance")
        self.publish_clock = value("publish_clock")
        name = self.get_fully_qualified_name()
        self.hardware_id = f"vibsync_ros twin {name}"
        self.status_names = (ri.status_name(name, ri.SYNCHRONIZATION_TASK), ri.status_name(name, ri.SIMULATION_TASK))

        real_time_factor = value("real_time_factor")
        self.step_count = 0  # all steps since start, never reset: the twin time of stamps and /clock
        self.clock = TwinClock(dt, real_time_factor)
        self.wall_offset = time.time() - time.monotonic()  # steady clock -> ROS wall clock, renewed every tick
        self.status = None
        self.halted = ""
        self.next_diagnostic = 0.0           # twin time of the next periodic /diagnostics [s]
        self.next_halted_diagnostic = 0.0    # steady-clock time of the next /diagnostics while halted [s]
        self.diagnosed_overruns = 0
        self.recent_overruns = 0
        self.achieved_rtf = math.nan
        self.commands = self.rejected_commands = 0
        self.inbox = deque()  # (function, command topic or None, arguments), applied by the stepping thread
        self.set_rotor_loads = _rotor_loads_command(self.sim)
        self.tables_wanted = self.parameters  # the newest parameter set whose analysis tables are wanted
        self.maintenance = None  # (parameters, speeds, margins) of the motor-off rotor at no resistance
        self.checked = (None, None)  # (changes, their Parameters) from the last check, for its acceptance
        self.foresight = Foresight(self._deliver_outlooks, forecast_horizon=value("forecast_horizon"),
                                   forecast_period=value("forecast_period"),
                                   trip_period=value("trip_lookahead_period")) if value("lookahead") else None
        self.outlooks = (None, ri.Outlooks())  # (the inputs they were made for, the look-ahead's latest outlooks)

        self._create_interface()
        self.rerun = _open_rerun(self, rerun_sink(value("rerun")))
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._accept_parameters)
        self.tables_builder = TablesBuilder(self._deliver_tables)
        self.stopping = threading.Event()
        self.pacer = StepPacer(dt, real_time_factor)  # last: set-up time is not time due
        self.rate_mark = (0, time.monotonic())  # (step, steady time) of the last RTF measurement
        self.stepper = threading.Thread(target=self._run, name="conveyor_twin_model", daemon=True)
        self.stepper.start()
        self.get_logger().info(
            f"conveyor twin {name} running: dt = {dt:g} s, real_time_factor = {real_time_factor:g}, "
            f"publishing every {self.steps_per_publish * dt:g} s of simulated time, "
            f"/clock {'on' if self.publish_clock else 'off'} while real_time_factor != 1")

    # --- set-up ---------------------------------------------------------------------------
    def _log_configuration(self, source: str, changed: list[str]) -> None:
        """INFO: which preset or file was loaded, and what -p / --params-file changed in it; WARN: what they
        gave that is no parameter of the twin (a typo is otherwise silently ignored)."""
        self.get_logger().info(f"model parameters from {source}")
        if changed:
            self.get_logger().info(f"overridden by -p / --params-file: {'; '.join(changed)}")
        unknown = sorted(name for name in self._parameter_overrides if not self.has_parameter(name))
        if unknown:
            self.get_logger().warning(f"ignored, not a parameter of conveyor_twin: {', '.join(unknown)}")

    def _create_interface(self) -> None:
        # The state messages, serialized once and refilled in place at every publication.
        self.stamp = ri.stamp(0.0)
        self.state_messages = StateMessages(self.sim.sample(), self.trough_frame_id, self.imu_frame_id)
        self.pub_rotors = self.create_publisher(JointState, "rotor_states", ri.STATE_QOS)
        self.pub_alpha = self.create_publisher(Float64, "phase_difference", ri.STATE_QOS)
        self.pub_accel = self.create_publisher(AccelStamped, "trough/accel", ri.STATE_QOS)
        self.pub_imu = self.create_publisher(Imu, "trough/imu", ri.STATE_QOS)
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", ri.STATE_QOS)
        self.pub_clock = self.create_publisher(Clock, "/clock", ri.CLOCK_QOS)
        self.create_subscription(Float64, "speed_setpoint", self._on_speed_setpoint, ri.COMMAND_QOS)
        self.create_subscription(Float64, "load_torque", self._on_load_torque, ri.COMMAND_QOS)
        self.create_subscription(Float64MultiArray, "load_torques", self._on_load_torques, ri.COMMAND_QOS)
        self.create_service(Trigger, "reset", self._on_reset)

    # --- inputs (executor thread: no model access, the stepping thread applies them in order) ----------
    def _on_speed_setpoint(self, message: Float64) -> None:
        self.inbox.append((self.sim.set_speed_setpoint, "speed_setpoint", (message.data,)))

    def _on_load_torque(self, message: Float64) -> None:
        self.inbox.append((self.sim.set_loads, "load_torque", (message.data,)))

    def _on_load_torques(self, message: Float64MultiArray) -> None:
        self.inbox.append((self.set_rotor_loads, "load_torques", tuple(message.data)))

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.inbox.append((self._reset, None, ()))
        response.success = True
        response.message = (f"reset: rotors at rest at {self.initial_rotor_angles} rad, inverter at 0 Hz, "
                            f"setpoint and loads from the parameters")
        return response

    # --- parameters (executor thread) -------------------------------------------------------
    def _check_parameters(self, changes) -> SetParametersResult:
        try:
            for change in changes:
                if not change.name or not self.has_parameter(change.name):
                    raise ParameterError(f"{change.name!r} is not a parameter of conveyor_twin")
            settings = {change.name: change.value for change in changes if change.name not in MODEL_LOOKUP}
            if settings:
                check_settings({setting.name: settings.get(setting.name, self.get_parameter(setting.name).value)
                                for setting in SETTINGS})
            model = any(change.name in MODEL_LOOKUP for change in changes)
            self.checked = (changes, apply_changes(self.parameters, changes) if model else None)
        except ParameterError as error:
            self.get_logger().warning(f"rejected {error}")
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _accept_parameters(self, changes) -> None:
        """Hand accepted changes to the stepping thread; new analysis tables are built on the side."""
        checked, parameters = self.checked
        names = {change.name: change.value for change in changes}
        model = [name for name in names if name in MODEL_LOOKUP]
        if model:
            self.parameters = parameters if checked is changes else apply_changes(self.parameters, changes)
            if not ANALYSIS_FREE.issuperset(model):
                self.tables_wanted = self.parameters
                self.tables_builder.request(self.parameters)
        self.inbox.append((self._use_parameters, None, (self.parameters if model else None, names)))
        shown = ", ".join(f"{name} = {_shown(value)!r}" for name, value in names.items())
        self.get_logger().info(f"parameters set: {shown}")

    # --- the stepping thread's inbox ---------------------------------------------------------
    def _serve_inbox(self) -> None:
        while self.inbox:
            apply, topic, arguments = self.inbox.popleft()
            try:
                apply(*arguments)
            except InputError as error:
                label = topic or apply.__name__
                self.rejected_commands += topic is not None
                text = str(error) if str(error).startswith(label) else f"{label}: {error}"
                self._reject(f"rejected {text}; keeping the last good value")
                continue
            except Exception as error:  # noqa: BLE001 - the twin reports any failure and runs on
                self.get_logger().error(f"could not apply {topic or apply.__name__}: {type(error).__name__}: {error}")
                continue
            if topic is not None:
                self.commands += 1

    def _reject(self, text: str) -> None:
        self.get_logger().warning(text)
        if self.rerun is not None:
            self.rerun.event(text, level="warning")

    def _reset_model(self) -> None:
        """Rotors at rest at ``initial_rotor_angles``, body at equilibrium, inverter at 0 Hz (t = 0)."""
        phi1, phi2 = self.initial_rotor_angles
        InitialState(phi1=phi1, phi2=phi2).apply(self.sim)

    def _reset(self) -> None:
        self._reset_model()
        self.estimator.reset()
        self.status = None
        self.outlooks = (None, ri.Outlooks())
        self._resume()
        text = (f"reset: rotors at rest at {self.initial_rotor_angles} rad, inverter at 0 Hz, "
                f"setpoint and loads from the parameters")
        self.get_logger().info(text)
        if self.rerun is not None:
            self.rerun.event(text)

    def _use_parameters(self, parameters: Parameters | None, names: dict) -> None:
        if parameters is not None:
            self.sim.set_parameters(parameters)
            loads = parameters.loads
            if {"loads.delta_m_load", "loads.m_load_common"} & names.keys():
                self.sim.set_loads(loads.delta_m_load, loads.m_load_common)
            if "inverter.omega_setpoint" in names:
                self.sim.set_speed_setpoint(parameters.inverter.omega_setpoint)
        self.initial_rotor_angles = tuple(names.get("initial_rotor_angles", self.initial_rotor_angles))
        self.margin_warn = names.get("margin_warn", self.margin_warn)
        self.transition_warn_distance = names.get("transition_warn_distance", self.transition_warn_distance)
        self.publish_clock = names.get("publish_clock", self.publish_clock)
        if "real_time_factor" in names:
            factor = names["real_time_factor"]
            self.clock.set_real_time_factor(factor, self.step_count, self._stamp_time())
            self.pacer.set_real_time_factor(factor, self.step_count)
        self._resume()  # a halted model runs again after any accepted change

    def _deliver_tables(self, parameters: Parameters, tables: AnalysisTables, error: str) -> None:
        """From the tables builder: hand the tables to the stepping thread."""
        self.inbox.append((self._use_tables, None, (parameters, tables, error)))

    def _use_tables(self, parameters: Parameters, tables: AnalysisTables, error: str) -> None:
        if parameters is not self.tables_wanted:
            return  # a newer parameter set is on its way
        self.estimator.set_tables(tables)
        if error != self.analysis_error:
            self._report_analysis(error)
        self.analysis_error = error

    def _report_analysis(self, error: str) -> None:
        if error:
            self.get_logger().warning(f"analysis not available for these parameters ({error}): the twin runs on, "
                                      f"its diagnostics give no M_sync,max, margin or predicted state")
        else:
            self.get_logger().info("analysis available again")

    def _deliver_outlooks(self, outlooks: ri.Outlooks, key, with_trips: bool) -> None:
        """From the look-ahead thread: hand its outlooks to the stepping thread."""
        self.inbox.append((self._use_outlooks, None, (outlooks, key, with_trips)))

    def _use_outlooks(self, outlooks: ri.Outlooks, key, with_trips: bool) -> None:
        """A forecast alone keeps the trip margins made for the same inputs."""
        kept, previous = self.outlooks
        if not with_trips and kept == key:
            outlooks = ri.Outlooks(previous.trip_margins, previous.slip_after, outlooks.forecast)
        self.outlooks = (key, outlooks)

    def _look_ahead(self) -> None:
        """Hand the look-ahead thread a copy of the model and estimator when it wants one (foresight.py)."""
        key, held = (self.sim.parameters, tuple(self.sim.rotor_loads)), self.status.state in ri.HELD_STATES
        if self.foresight is not None and self.foresight.wanted(self.sim.t, key, held):
            self.foresight.request(lookahead.Snapshot.of(self.sim, estimator=self.estimator), key, held,
                                   self.sim.parameters.faults.motor_supply)

    def _current_outlooks(self) -> ri.Outlooks:
        """The latest outlooks if made for the present inputs, else none."""
        key, outlooks = self.outlooks
        return outlooks if key == (self.sim.parameters, tuple(self.sim.rotor_loads)) else ri.Outlooks()

    # --- stepping and outputs (stepping thread) -------------------------------------------------
    def _run(self) -> None:
        """The stepping thread: ticks until ``close``; paced, it sleeps to the next publish boundary."""
        try:
            while not self.stopping.is_set():
                try:
                    self._step_or_wait()
                except RCLError:
                    raise
                except Exception as error:  # noqa: BLE001 - never silent: halt, and say why in /diagnostics
                    self._halt(f"internal error {type(error).__name__}: {error}")
                    self.stopping.wait(MAX_PACED_SLEEP)
        except RCLError:
            if self.context.ok():
                raise
            # a signal shut ROS down between two publications: main() cleans up

    def _step_or_wait(self) -> None:
        """Apply the inbox, then take the steps due and sleep to the next publish boundary (halted: report)."""
        self._serve_inbox()
        if self.halted:
            self._diagnose_halted()
            self.stopping.wait(MAX_PACED_SLEEP)
            return
        self._tick()
        wait = self._wait_for_next_publish()
        if wait > 0.0:
            self.stopping.wait(wait)

    def _wait_for_next_publish(self) -> float:
        """Wall time until the next publish boundary is due [s] (0 in free run), at most MAX_PACED_SLEEP."""
        if self.pacer.real_time_factor == 0.0 or self.halted or self.inbox:
            return 0.0
        steps = self.steps_per_publish - self.step_count % self.steps_per_publish
        wall = self.pacer.wall_time(self.step_count + steps) - time.monotonic()
        return min(max(wall, 0.0), MAX_PACED_SLEEP)

    def _tick(self) -> None:
        """The whole chunks due now (ending at publish boundaries), for at most TICK_BUDGET of wall time."""
        started = time.monotonic()
        self.wall_offset = time.time() - started  # steady clock -> ROS wall clock, for the stamps
        due = self.pacer.steps_due(self.step_count)
        while not self.halted:
            steps = min(self.pacer.chunk_steps, self.steps_per_publish - self.step_count % self.steps_per_publish)
            if due < steps:
                break  # the rest of a chunk stays due: one model call per chunk
            self._advance(steps)
            due -= steps
            if self.pacer.real_time_factor == 0.0:
                due = self.pacer.steps_due(self.step_count)
            if time.monotonic() - started >= TICK_BUDGET or self.inbox:
                break
        self._measure_real_time_factor(time.monotonic())

    def _advance(self, steps: int) -> None:
        """Take ``steps`` steps (not past a publish boundary); publish there and on /clock."""
        try:
            self.sim.step(steps)
        except Exception as error:  # noqa: BLE001 - FloatingPointError when it diverges; anything else alike
            self._halt(f"{error}" if isinstance(error, FloatingPointError) else f"{type(error).__name__}: {error}")
            return
        self.step_count += steps
        if self.step_count % self.steps_per_publish == 0:
            self._publish_state()
        if self.publish_clock and self.clock.in_use:
            self._publish_clock()

    def _stamp_time(self) -> float:
        """The twin clock at the current step [s] (pacing.TwinClock)."""
        wall = self.wall_offset + self.pacer.wall_time(self.step_count) if self.clock.real_time else 0.0
        return self.clock.at(self.step_count, wall)

    def _publish_clock(self) -> None:
        now = self._stamp_time()
        if self.clock.clock_message_due(now):
            self.pub_clock.publish(Clock(clock=ri.stamp(now)))

    def _publish_state(self) -> None:
        try:
            sample = self.sim.sample()
            previous = self.status.state if self.status is not None else None
            self.status = self.estimator.update(sample)
        except Exception as error:  # noqa: BLE001 - a model or estimator failure halts the twin, loudly
            self._halt(f"{type(error).__name__}: {error}")
            return
        if self.rerun is not None:
            self.rerun.log(sample, self.status)
        self._look_ahead()
        stamp = ri.stamp(self._stamp_time(), self.stamp)
        rotors, alpha, accel, imu = self.state_messages.serialize(sample, stamp)
        if sample.finite:
            self.pub_rotors.publish(rotors)
            self.pub_alpha.publish(alpha)
            self.pub_accel.publish(accel)
            self.pub_imu.publish(imu)
        else:
            self._publish_finite(sample, rotors, alpha, accel, imu)
        if self.status.state != previous:
            self._log_state_change(previous)
        if self.clock_time >= self.next_diagnostic - 1e-9 or self.status.state != previous:
            self._publish_diagnostics(stamp)

    def _publish_finite(self, sample, rotors: bytes, alpha: bytes, accel: bytes, imu: bytes) -> None:
        """Publish only the (serialized) messages whose inputs are finite; log the others."""
        for publisher, message, inputs in (
                (self.pub_rotors, rotors, (sample.phi, sample.omega, sample.m_el)),
                (self.pub_alpha, alpha, (sample.alpha,)),
                (self.pub_accel, accel, (sample.body_acceleration,)),
                (self.pub_imu, imu, (sample.imu_orientation, sample.imu_angular_velocity, sample.imu_specific_force))):
            if ri.finite(*inputs):
                publisher.publish(message)
            else:
                self.get_logger().error(f"not publishing {publisher.topic_name}: non-finite model output",
                                        throttle_duration_sec=1.0)

    def _log_state_change(self, previous: str | None) -> None:
        status = self.status
        self.get_logger().info(f"synchronization: {previous or 'reset'} -> {status.state} at t = {status.t:.3f} s "
                               f"(omega = {status.omega:.4g} rad/s, alpha = {status.alpha:.3f} rad)")

    @property
    def clock_time(self) -> float:
        """Simulated time of all steps since start [s] (a reset does not turn it back)."""
        return self.step_count * self.sim.dt

    def _publish_diagnostics(self, stamp) -> None:
        if self.clock_time >= self.next_diagnostic - 1e-9:
            self.next_diagnostic = self.clock_time + self.diagnostic_period
            self.recent_overruns = self.pacer.overruns - self.diagnosed_overruns
            self.diagnosed_overruns = self.pacer.overruns
        self._send_diagnostics(stamp)

    def _send_diagnostics(self, stamp) -> None:
        figures = ri.RunFigures(
            sim_time=self.sim.t, target_rtf=self.pacer.real_time_factor, achieved_rtf=self.achieved_rtf,
            overruns=self.pacer.overruns, new_overruns=self.recent_overruns, lost_time=self.pacer.lost_time,
            commands=self.commands, rejected_commands=self.rejected_commands, halted=self.halted)
        statuses = [ri.simulation_status(figures, self.hardware_id, self.status_names[1])]
        if self.status is not None:
            statuses.insert(0, ri.synchronization_status(
                self.status, self.sim.setpoint, self.hardware_id, self.margin_warn, self.transition_warn_distance,
                self.status_names[0], self.analysis_error, self._faults(), self._current_outlooks()))
        array = DiagnosticArray(status=statuses)
        array.header.stamp = stamp
        self.pub_diagnostics.publish(array)

    def _faults(self) -> ri.ActiveFaults:
        """The active faults and, with one motor without supply, its rotor's maintenance margin (analysis.
        maintenance_margin less analysis.rotor_resistance, eq 4.2) at the speed of the rotor whose motor runs:
        the pair's speed while it is in step, the speed the tripped rotor would have to keep once it is not.
        From a table over the speed built once per parameter set (~4 ms, at the first diagnostic after the
        change), then an interpolation."""
        parameters = self.sim.parameters
        tripped = [rotor for rotor, supplied in enumerate(parameters.faults.motor_supply, start=1) if not supplied]
        margin = math.nan
        if len(tripped) == 1:
            if self.maintenance is None or self.maintenance[0] is not parameters:
                speeds = np.linspace(0.0, 1.05 * parameters.omega_max, MAINTENANCE_SPEEDS)
                self.maintenance = (parameters, speeds,
                                    analysis.maintenance_margin(parameters, speeds, 0.0, rotor=tripped[0]))
            _, speeds, margins = self.maintenance
            omega = float(self.sim.y[N_DOF + ROTOR_INDEX[2 - tripped[0]]])     # the running rotor's speed
            resistance = analysis.rotor_resistance(parameters, omega, self.sim.rotor_loads)[tripped[0] - 1]
            margin = float(np.interp(omega, speeds, margins, left=math.nan)) - float(resistance)
        return ri.ActiveFaults(parameters.faults.active(), margin, tripped[0] if len(tripped) == 1 else 0)

    def _halt(self, reason: str) -> None:
        self.halted = f"{reason}; halted until reset or a parameter change"
        self.get_logger().error(self.halted)
        self.achieved_rtf = 0.0
        self.next_halted_diagnostic = 0.0

    def _diagnose_halted(self) -> None:
        """While halted: /diagnostics with the ERROR and its reason every diagnostic_period of wall time."""
        now = time.monotonic()
        if now >= self.next_halted_diagnostic:
            self.next_halted_diagnostic = now + self.diagnostic_period
            self.wall_offset = time.time() - now
            self._send_diagnostics(ri.stamp(self.wall_offset + now if self.clock.real_time else self._stamp_time()))

    def _resume(self) -> None:
        if self.halted:
            self.halted = ""
            self.get_logger().info("resumed")
            self.pacer.restart(self.step_count)
            self.rate_mark = (self.step_count, time.monotonic())

    def _measure_real_time_factor(self, now: float) -> None:
        """Achieved real-time factor over the last RTF_WINDOW of wall time, measured at the end of a tick."""
        step, wall = self.rate_mark
        if now - wall >= RTF_WINDOW:
            self.achieved_rtf = (self.step_count - step) * self.sim.dt / (now - wall)
            self.rate_mark = (self.step_count, now)

    def close(self) -> None:
        """Stop the threads and release the Rerun sink (never blocks long: the logger owns that)."""
        self.stopping.set()
        self.stepper.join(timeout=1.0)
        self.tables_builder.close()
        if self.foresight is not None:
            self.foresight.close()
        if self.rerun is not None:
            self.rerun.close()
            self.rerun = None


def _shown(value):
    """A parameter value as the user wrote it: rclpy hands double and integer arrays over as array.array."""
    return value.tolist() if hasattr(value, "tolist") else value


def _rotor_loads_command(sim: ConveyorSimulation):
    """The load_torques command: exactly two values (M_load1, M_load2) [N m]."""
    def apply(*values) -> None:
        if len(values) != 2:
            raise InputError(f"load_torques with {len(values)} values: expected 2 (M_load1, M_load2) [N m], "
                             f"each in [-{LOAD_LIMIT:g}, {LOAD_LIMIT:g}] N m")
        sim.set_rotor_loads(*values)
    return apply


def safe_analysis_tables(parameters: Parameters) -> tuple[AnalysisTables, str]:
    """The estimator's analysis tables and '' or, when the analysis raises, stand-in tables without it
    (estimator.unknown_tables) and the error: the twin runs whatever the analysis does."""
    try:
        return analysis_tables(parameters), ""
    except Exception as error:  # noqa: BLE001 - any failure of the analysis
        return unknown_tables(parameters), f"{type(error).__name__}: {error}"


class TablesBuilder:
    """Builds analysis tables in a thread of its own and hands each set to ``deliver(parameters, tables,
    error)``; of the requests made while it builds, only the newest is built next."""

    def __init__(self, deliver):
        self.deliver = deliver
        self.wanted: Parameters | None = None
        self.closing = False
        self.condition = threading.Condition()
        self.thread = threading.Thread(target=self._run, name="conveyor_twin_analysis", daemon=True)
        self.thread.start()

    def request(self, parameters: Parameters) -> None:
        with self.condition:
            self.wanted = parameters
            self.condition.notify()

    def _run(self) -> None:
        while True:
            with self.condition:
                self.condition.wait_for(lambda: self.wanted is not None or self.closing)
                if self.closing:
                    return
                parameters, self.wanted = self.wanted, None
            self.deliver(parameters, *safe_analysis_tables(parameters))

    def close(self) -> None:
        with self.condition:
            self.closing = True
            self.condition.notify()


def _open_rerun(node: Node, sink: str):
    """The Rerun logger for ``sink``, or None (off, or rerun-sdk / the logger module not available)."""
    if sink == "off":
        return None
    try:
        from ..rerun_logger import RerunLogger
    except ImportError as error:
        node.get_logger().info(f"rerun = {sink!r}: live view not available ({error})")
        return None
    try:
        logger = RerunLogger.open(sink, node.parameters, node.sim.point_p)
    except ValueError as error:
        raise ParameterError(f"rerun = {sink!r}: {error}") from None
    node.get_logger().info(f"rerun = {sink!r}: " + (f"logging to {logger.description}" if logger else "live view off"))
    return logger


USAGE = """\
The conveyor twin: a vibratory conveyor with two self-synchronizing inertial vibrators, simulated
and published over ROS 2 (README "ROS interface").

topics (relative names: --ros-args -r __ns:=/line1 moves them and the service):
  in   speed_setpoint   std_msgs/Float64             inverter setpoint omega_s = 2 pi f / p [rad/s]
       load_torque      std_msgs/Float64             differential load dM [N m] (eq 4.5)
       load_torques     std_msgs/Float64MultiArray   (M_load1, M_load2) [N m]
  out  rotor_states     sensor_msgs/JointState       rotor angles [rad], speeds [rad/s], torques [N m]
       phase_difference std_msgs/Float64             alpha = phi2 - phi1 [rad]
       trough/accel     geometry_msgs/AccelStamped   acceleration of the trough's centre C
       trough/imu       sensor_msgs/Imu              virtual IMU at point_p (REP-145)
       /diagnostics     diagnostic_msgs/DiagnosticArray  '<node>: synchronization', '<node>: simulation'
       /clock           rosgraph_msgs/Clock          the twin's time, while real_time_factor != 1
services:
  reset (std_srvs/Trigger), and the parameter services (ros2 param list/describe/get/set)

parameters (--ros-args -p NAME:=VALUE or --params-file FILE; doubles need a decimal point):
{settings}
  <section>.<name>: every model parameter, e.g. conveyor.k_x, inverter.ramp_up, loads.delta_m_load
  (ros2 param describe /conveyor_twin NAME gives its unit and range)

exit codes: 0 stopped by SIGINT or SIGTERM (or --help), 1 unusable configuration (the reason is
printed), 2 bad command line"""


def _command_line() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(prog="conveyor_twin", usage="conveyor_twin [-h] [--ros-args ...]",
                                   description=USAGE.format(settings=settings_help()),
                                   formatter_class=argparse.RawDescriptionHelpFormatter)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(args=None) -> NoReturn:
    """Entry point ``conveyor_twin``: spin until SIGINT or SIGTERM (exit code 0); 1 on an unusable
    configuration, 2 on a bad command line; ``--help`` prints the usage and starts nothing.

    After the node and the ROS context are shut down cleanly the process ends at once (``os._exit``):
    the interpreter's own finalization of numba, numpy and the DDS libraries took 0.3 s on an idle
    machine and over 2 s on a loaded one, and there is nothing left for it to do.
    """
    argv = sys.argv if args is None else args
    _command_line().parse_args(remove_ros_args(argv)[1:])  # exits here on --help (0) or a bad argument (2)
    rclpy.init(args=argv)
    signal.signal(signal.SIGTERM, _interrupt)
    node = None
    code = 0
    try:
        node = ConveyorTwin()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok():  # wake now and then, so that Python runs the signal handlers promptly
            _spin_once(executor, node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError as error:
        if rclpy.ok():  # not the shutdown a signal started: a real error
            print(f"conveyor_twin: {error}", file=sys.stderr)
            code = 1
    except (ParameterError, ParameterException, InputError) as error:
        print(f"conveyor_twin: {error}", file=sys.stderr)
        code = 1
    except Exception as error:  # noqa: BLE001 - one line, not a traceback, for any other start-up failure
        print(f"conveyor_twin: cannot start: {type(error).__name__}: {error}", file=sys.stderr)
        code = 1
    finally:
        # ros2 launch forwards Ctrl-C to the whole group: a second signal must not break the clean-up.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _spin_once(executor: SingleThreadedExecutor, node: ConveyorTwin) -> None:
    """One executor callback; a callback that fails is logged and the twin serves on."""
    try:
        executor.spin_once(timeout_sec=SIGNAL_POLL)
    except (KeyboardInterrupt, ExternalShutdownException, RCLError):
        raise
    except Exception as error:  # noqa: BLE001
        node.get_logger().error(f"callback failed: {type(error).__name__}: {error}")


if __name__ == "__main__":
    sys.exit(main())
