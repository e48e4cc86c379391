"""The ROS 2 node ``conveyor_twin``: a thin adapter from topics to ConveyorSimulation and back.

Interface (issue 5, README "ROS interface"): subscriptions ``speed_setpoint``, ``load_torque``,
``load_torques``; publications ``rotor_states``, ``phase_difference``, ``trough/accel``,
``trough/imu`` at ``publish_rate`` of simulated time, ``/diagnostics`` every ``diagnostic_period``
of simulated time and on a change of the synchronization state, ``/clock`` whenever
``real_time_factor`` != 1; service ``reset``. Messages are built in ros_interface.py, parameters
declared and checked in ros_parameters.py, steps paced by pacing.StepPacer.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import NoReturn

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from geometry_msgs.msg import AccelStamped
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from . import ros_interface as ri
from .model.estimator import SynchronizationEstimator
from .model.parameters import ParameterError
from .model.simulation import LOAD_LIMIT, ConveyorSimulation, InputError
from .pacing import StepPacer
from .ros_parameters import (MODEL_LOOKUP, SETTINGS, apply_changes, check_settings, declare_model_parameters,
                             declare_settings, initial_parameters, rerun_sink)
from .scenario import InitialState

MAX_PACED_SLEEP = 0.02
"""Longest sleep of the stepping thread when paced [s]; it wakes once per publish period of wall time
(steps follow measured time, not the sleep)."""
FREE_RUN_TICK = 0.005
"""Wall time of one free-run burst of chunks (10 ms of simulated time each, each followed by /clock)
before the stepping thread lets the executor thread in."""
SIGNAL_POLL = 0.25
"""Longest wait of the executor [s]: the model runs in its own thread, so the executor would else wait
for a command without end and Python would never get to run a signal handler."""
RTF_WINDOW = 1.0
"""Wall time over which the achieved real-time factor is measured [s]."""


class ConveyorTwin(Node):
    """The conveyor twin node."""

    def __init__(self, **kwargs):
        super().__init__("conveyor_twin", **kwargs)
        declare_settings(self)
        self.parameters = declare_model_parameters(self, initial_parameters(self))
        value = lambda name: self.get_parameter(name).value  # noqa: E731
        dt = value("dt")
        self.sim = ConveyorSimulation(self.parameters, dt, value("point_p"), gravity=value("gravity"))
        self.initial_rotor_angles = tuple(value("initial_rotor_angles"))
        self._reset_model()
        self.steps_per_publish = max(1, round(1.0 / (value("publish_rate") * dt)))
        self.estimator = SynchronizationEstimator(self.parameters, self.steps_per_publish * dt)
        self.diagnostic_period = value("diagnostic_period")
        self.trough_frame_id, self.imu_frame_id = value("trough_frame_id"), value("imu_frame_id")
        self.margin_warn = value("margin_warn")
        self.transition_warn_distance = value("transition_warn_distance")
        self.hardware_id = f"vibsync_ros twin {self.get_fully_qualified_name()}"

        real_time_factor = value("real_time_factor")
        self.stamp_origin = 0.0 if real_time_factor != 1.0 else time.time()
        self.step_count = 0  # all steps since start, never reset: the twin time of stamps and /clock
        self.status = None
        self.halted = ""
        self.next_diagnostic = 0.0
        self.rate_mark = (0.0, time.monotonic())  # (twin time, wall time) of the last RTF measurement
        self.diagnosed_overruns = 0
        self.achieved_rtf = float("nan")
        self.recent_overruns = 0

        self._create_interface()
        self.rerun = _open_rerun(self, rerun_sink(value("rerun")))
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        # The model runs in a thread of its own, paced by the steady clock, never by the ROS clock (the twin
        # drives /clock and must not wait on it); the executor thread only serves commands, parameters and
        # the reset service (a timer in the executor cost ~0.5 ms of wait-set building per tick). The lock
        # keeps a command, a parameter change or a reset from landing in the middle of a chunk of steps.
        self.lock = threading.Lock()
        self.stopping = threading.Event()
        self.pacer = StepPacer(dt, real_time_factor)  # last: set-up time is not time due
        self.stepper = threading.Thread(target=self._run, name="conveyor_twin_model", daemon=True)
        self.stepper.start()
        self.get_logger().info(
            f"conveyor twin running: dt = {dt:g} s, real_time_factor = {self.pacer.real_time_factor:g}, "
            f"publishing every {self.steps_per_publish * dt:g} s of simulated time")

    # --- set-up ---------------------------------------------------------------------------
    def _create_interface(self) -> None:
        # Outgoing messages, built once and refilled at every publication (rclpy copies on publish).
        empty = self.sim.sample()
        self.outgoing = (ri.rotor_states(empty, ri.stamp(0.0)), Float64(),
                         ri.trough_accel(empty, ri.stamp(0.0), self.trough_frame_id),
                         ri.trough_imu(empty, ri.stamp(0.0), self.imu_frame_id))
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

    # --- inputs -----------------------------------------------------------------------------
    def _command(self, topic: str, apply, *values) -> None:
        """Apply a command from ``topic``, or log why it was rejected (the last good input stays)."""
        try:
            with self.lock:
                apply(*values)
        except InputError as error:
            text = str(error) if str(error).startswith(topic) else f"{topic}: {error}"
            self._reject(f"rejected {text}; keeping the last good value")

    def _reject(self, text: str) -> None:
        self.get_logger().warning(text)
        if self.rerun is not None:
            self.rerun.event(text, level="warning")

    def _on_speed_setpoint(self, message: Float64) -> None:
        self._command("speed_setpoint", self.sim.set_speed_setpoint, message.data)

    def _on_load_torque(self, message: Float64) -> None:
        self._command("load_torque", self.sim.set_loads, message.data)

    def _on_load_torques(self, message: Float64MultiArray) -> None:
        if len(message.data) != 2:
            self._reject(f"rejected load_torques with {len(message.data)} values: expected 2 (M_load1, M_load2) "
                         f"[N m], each in [-{LOAD_LIMIT:g}, {LOAD_LIMIT:g}] N m; keeping the last good value")
            return
        self._command("load_torques", self.sim.set_rotor_loads, *(float(v) for v in message.data))

    def _reset_model(self) -> None:
        """Rotors at rest at ``initial_rotor_angles``, body at equilibrium, inverter at 0 Hz (t = 0)."""
        phi1, phi2 = self.initial_rotor_angles
        InitialState(phi1=phi1, phi2=phi2).apply(self.sim)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self.lock:
            self._reset_model()
            self.estimator.reset()
            self.status, self.halted = None, ""
        response.success = True
        response.message = (f"reset: rotors at rest at {self.initial_rotor_angles} rad, inverter at 0 Hz, "
                            f"setpoint and loads from the parameters")
        self.get_logger().info(response.message)
        if self.rerun is not None:
            self.rerun.event(response.message)
        return response

    # --- parameters -------------------------------------------------------------------------
    def _check_parameters(self, changes) -> SetParametersResult:
        try:
            for change in changes:
                if change.name == "initial_rotor_angles":
                    check_settings({**self._settings(), change.name: change.value})
            if any(change.name in MODEL_LOOKUP for change in changes):
                apply_changes(self.parameters, changes)
        except ParameterError as error:
            self.get_logger().warning(f"rejected {error}")
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, changes) -> None:
        with self.lock:
            self._apply_locked(changes)

    def _apply_locked(self, changes) -> None:
        names = {change.name: change.value for change in changes}
        if any(name in MODEL_LOOKUP for name in names):
            self.parameters = apply_changes(self.parameters, changes)
            self.sim.set_parameters(self.parameters)
            self.estimator.set_parameters(self.parameters)
            self.halted = ""
            loads = self.parameters.loads
            if {"loads.delta_m_load", "loads.m_load_common"} & names.keys():
                self.sim.set_loads(loads.delta_m_load, loads.m_load_common)
            if "inverter.omega_setpoint" in names:
                self.sim.set_speed_setpoint(self.parameters.inverter.omega_setpoint)
        self.initial_rotor_angles = tuple(names.get("initial_rotor_angles", self.initial_rotor_angles))
        self.margin_warn = names.get("margin_warn", self.margin_warn)
        self.transition_warn_distance = names.get("transition_warn_distance", self.transition_warn_distance)
        if "real_time_factor" in names:
            self.pacer.set_real_time_factor(names["real_time_factor"])

    @property
    def clock_time(self) -> float:
        """Twin time [s]: all steps since start (a reset does not turn it back)."""
        return self.step_count * self.sim.dt

    def _settings(self) -> dict:
        return {setting.name: self.get_parameter(setting.name).value for setting in SETTINGS}

    # --- stepping and outputs -------------------------------------------------------------------
    def _run(self) -> None:
        """The stepping thread: ticks until ``close``; paced, it sleeps to the next publish boundary."""
        while not self.stopping.is_set():
            with self.lock:
                try:
                    self._tick()
                except RCLError:
                    if self.context.ok():
                        raise
                    return  # a signal shut ROS down between two publications: main() cleans up
                paced = self.pacer.real_time_factor != 0.0
                sleep = self._sleep_to_next_publish() if paced else 0.0
            if paced or self.halted:
                self.stopping.wait(sleep if not self.halted else MAX_PACED_SLEEP)
            else:
                time.sleep(0)  # free run: let the executor thread serve commands between bursts

    def _sleep_to_next_publish(self) -> float:
        """Wall time until the next publish boundary is due [s], at most MAX_PACED_SLEEP."""
        steps = self.steps_per_publish - self.step_count % self.steps_per_publish
        wall = (steps * self.sim.dt - self.pacer.due) / self.pacer.real_time_factor
        return min(max(wall, 0.0), MAX_PACED_SLEEP)

    def _tick(self) -> None:
        """Take the steps due now, then /clock; in free run, chunks for up to FREE_RUN_TICK of wall time."""
        started = time.monotonic()
        while not self.halted:
            self._advance(self.pacer.steps_due())
            if self.pacer.real_time_factor != 1.0:
                self.pub_clock.publish(Clock(clock=ri.stamp(self.stamp_origin + self.clock_time)))
            if self.pacer.real_time_factor != 0.0 or time.monotonic() - started >= FREE_RUN_TICK:
                break
        self._measure_real_time_factor()

    def _advance(self, due: int) -> None:
        """Take ``due`` steps, publishing the state at every publish boundary."""
        while due > 0:
            steps = min(due, self.steps_per_publish - self.step_count % self.steps_per_publish)
            try:
                self.sim.step(steps)
            except FloatingPointError as error:
                self.halted = f"{error}; halted until reset or a parameter change"
                self.get_logger().error(self.halted)
                return
            due -= steps
            self.step_count += steps
            if self.step_count % self.steps_per_publish == 0:
                self._publish_state()

    def _publish_state(self) -> None:
        sample = self.sim.sample()
        previous = self.status.state if self.status is not None else None
        self.status = self.estimator.update(sample)
        if self.rerun is not None:
            self.rerun.log(sample, self.status)
        stamp = ri.stamp(self.stamp_origin + self.clock_time)
        rotors, alpha, accel, imu = self.outgoing
        alpha.data = float(sample.alpha)
        messages = (
            (self.pub_rotors, ri.rotor_states(sample, stamp, rotors), (sample.phi, sample.omega, sample.m_el)),
            (self.pub_alpha, alpha, (sample.alpha,)),
            (self.pub_accel, ri.trough_accel(sample, stamp, self.trough_frame_id, accel), (sample.body_acceleration,)),
            (self.pub_imu, ri.trough_imu(sample, stamp, self.imu_frame_id, imu),
             (sample.imu_orientation, sample.imu_angular_velocity, sample.imu_specific_force)),
        )
        for publisher, message, inputs in messages:
            if sample.finite or ri.finite(*inputs):
                publisher.publish(message)
            else:
                self.get_logger().error(f"not publishing {publisher.topic_name}: non-finite model output",
                                        throttle_duration_sec=1.0)
        if self.clock_time >= self.next_diagnostic - 1e-9 or self.status.state != previous:
            self._publish_diagnostics(stamp)

    def _publish_diagnostics(self, stamp) -> None:
        if self.clock_time >= self.next_diagnostic - 1e-9:
            self.next_diagnostic = self.clock_time + self.diagnostic_period
            self.recent_overruns = self.pacer.overruns - self.diagnosed_overruns
            self.diagnosed_overruns = self.pacer.overruns
        array = DiagnosticArray()
        array.header.stamp = stamp
        array.status = [
            ri.synchronization_status(self.status, self.sim.setpoint, self.hardware_id, self.margin_warn,
                                      self.transition_warn_distance),
            ri.simulation_status(self.sim.t, self.pacer.real_time_factor, self.achieved_rtf, self.pacer.overruns,
                                 self.recent_overruns, self.halted, self.hardware_id),
        ]
        self.pub_diagnostics.publish(array)

    def _measure_real_time_factor(self) -> None:
        """Achieved real-time factor over the last RTF_WINDOW of wall time, measured at the end of a tick."""
        twin, wall = self.rate_mark
        now = time.monotonic()
        if now - wall >= RTF_WINDOW:
            self.achieved_rtf = (self.clock_time - twin) / (now - wall)
            self.rate_mark = (self.clock_time, now)

    def close(self) -> None:
        """Stop the stepping thread and release the Rerun sink (never blocks long: the logger owns that)."""
        self.stopping.set()
        self.stepper.join(timeout=1.0)
        if self.rerun is not None:
            self.rerun.close()
            self.rerun = None


def _open_rerun(node: Node, sink: str):
    """The Rerun logger for ``sink``, or None (off, or rerun-sdk / the logger module not available)."""
    if sink == "off":
        return None
    try:
        from .rerun_logger import RerunLogger
    except ImportError as error:
        node.get_logger().info(f"rerun = {sink!r}: live view not available ({error})")
        return None
    try:
        logger = RerunLogger.open(sink, node.parameters, node.sim.point_p)
    except ValueError as error:
        raise ParameterError(f"rerun = {sink!r}: {error}") from None
    node.get_logger().info(f"rerun = {sink!r}: " + (f"logging to {logger.description}" if logger else "live view off"))
    return logger


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(args=None) -> NoReturn:
    """Entry point ``conveyor_twin``: spin until SIGINT or SIGTERM (exit code 0); 1 on a bad configuration.

    After the node and the ROS context are shut down cleanly the process ends at once (``os._exit``):
    the interpreter's own finalization of numba, numpy and the DDS libraries took 0.3 s on an idle
    machine and over 2 s on a loaded one, and there is nothing left for it to do.
    """
    rclpy.init(args=args)
    signal.signal(signal.SIGTERM, _interrupt)
    node = None
    code = 0
    try:
        node = ConveyorTwin()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok():  # wake now and then, so that Python runs the signal handlers promptly
            executor.spin_once(timeout_sec=SIGNAL_POLL)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():  # not the shutdown a signal started: a real error
            raise
    except (ParameterError, ParameterException, InputError) as error:
        print(f"conveyor_twin: {error}", file=sys.stderr)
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


if __name__ == "__main__":
    sys.exit(main())
