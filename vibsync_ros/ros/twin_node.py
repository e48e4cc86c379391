"""The ROS 2 node ``conveyor_twin``: a thin adapter from topics to ConveyorSimulation and back.

Interface (docs/ros_interface.md, ``conveyor_twin --help``): subscriptions ``speed_setpoint``,
``load_torque``, ``load_torques``; publications ``rotor_states``, ``phase_difference``,
``trough/accel``, ``trough/imu`` at ``publish_rate`` of simulated time, ``/diagnostics`` every
``diagnostic_period`` of simulated time and on a change of the synchronization state, ``/clock``
while ``real_time_factor`` != 1 (pacing.TwinClock); service ``reset``.

Threads and modules: the executor thread runs this node (parameters.py declares and checks the
parameters) and never waits for the model: it validates what it can and leaves the rest in the
stepping thread's inbox. The stepping thread (stepper.Stepper) owns the model and the estimator and
calls the outputs (outputs.TwinOutputs: publishers, /clock, /diagnostics, Rerun). A third thread
(stepper.TablesBuilder) builds the estimator's analysis tables after a parameter change.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path
from typing import NoReturn

import rclpy
import yaml
from rcl_interfaces.msg import SetParametersResult
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from ..model import precompile
from ..model.drive import frequency_to_omega_s, hz_typed_as_rad_s
from ..model.estimator import FAULTS_OUTSIDE_THE_ANALYSIS, SynchronizationEstimator, unknown_tables
from ..model.imu import ImuSensor, imu_variances
from ..model.parameters import ParameterError, did_you_mean, yaml_error
from ..model.simulation import ConveyorSimulation, InputError
from . import interface as ri
from .cli import parse_own_arguments, run_in_ros
from .foresight import Foresight
from .outputs import TwinOutputs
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
from .stepper import (
    Stepper,
    TablesBuilder,
    report_analysis,
    reset_model,
    reset_text,
    rotor_loads_command,
    safe_analysis_tables,
)

SIGNAL_POLL = 0.25
"""Longest wait of the executor [s]: Python runs signal handlers only between callbacks."""
ANALYSIS_FREE = frozenset({"loads.delta_m_load", "loads.m_load_common", "inverter.omega_setpoint"}
                          | {ros_name("faults", name) for name in FAULTS_OUTSIDE_THE_ANALYSIS})
"""Model parameters the estimator's analysis tables do not depend on: changing them builds no tables (a motor
trip, a bearing loss, a motor factor: estimator.analysis_parameters)."""


class ConveyorTwin(Node):
    """The conveyor twin node: parameters, subscriptions and the reset service (executor thread).

    The model, the estimator and the outputs belong to ``stepper`` (stepper.Stepper, its own thread);
    ``outputs`` (outputs.TwinOutputs) publishes. Undeclared parameter names reach ``_check_parameters``,
    which refuses them with a reason.
    """

    def __init__(self, start: bool = True, **kwargs):
        """``start``: step at once; else at ``start()`` (the executable's main registers the node for its
        shutdown first, so that a signal in the first moments still closes it). ``kwargs`` go to rclpy's Node."""
        super().__init__("conveyor_twin", allow_undeclared_parameters=True, **kwargs)
        check_settings(declare_settings(self, SETTINGS))  # before the model parameters: preset picks those
        loaded, source = initial_parameters(self)
        self.parameters = declare_model_parameters(self, loaded)  # accepted by the executor thread
        self._log_configuration(source, overrides(loaded, self.parameters))
        value = self.value
        dt = value("dt")
        compiler = precompile.background()  # the twin steps while numba compiles (~10 s after an install)
        sim = ConveyorSimulation(self.parameters, dt, value("point_p"), gravity=value("gravity"), compiler=compiler)
        reset_model(sim, tuple(value("initial_rotor_angles")))
        steps_per_publish = max(1, round(1.0 / (value("publish_rate") * dt)))
        compiler.looked.wait()              # the closed form compiled or loaded: is the rest in the cache?
        first_start = not compiler.from_cache   # then the tables' Floquet runs wait for the compiled model
        tables, analysis_error = (unknown_tables(self.parameters), "") if first_start else \
            safe_analysis_tables(self.parameters)
        if analysis_error:
            report_analysis(self.get_logger(), analysis_error)
        estimator = SynchronizationEstimator(self.parameters, steps_per_publish * dt, tables=tables, compiler=compiler)
        estimator.update(sim.sample())  # waits for the closed form (compiled first, ~1 s on an empty numba cache)
        estimator.reset()               # here, not in the first chunk of steps
        self.foresight = Foresight(forecast_horizon=value("forecast_horizon"), forecast_period=value("forecast_period"),
                                   trip_period=value("trip_lookahead_period"),
                                   compiled=compiler.done) if value("lookahead") else None
        imu = ImuSensor(self.parameters.imu, dt, steps_per_publish)
        self.outputs = TwinOutputs(self, sim.sample(), trough_frame_id=value("trough_frame_id"),
                                   imu_frame_id=value("imu_frame_id"), margin_warn=value("margin_warn"),
                                   transition_warn_distance=value("transition_warn_distance"),
                                   rerun=_open_rerun(self, sim, rerun_sink(value("rerun"))), foresight=self.foresight,
                                   record=value("record"), imu_variances=imu_variances(imu))
        self.stepper = Stepper(sim, estimator, self.outputs, self.get_logger(), steps_per_publish=steps_per_publish,
                               real_time_factor=value("real_time_factor"),
                               diagnostic_period=value("diagnostic_period"), publish_clock=value("publish_clock"),
                               initial_rotor_angles=tuple(value("initial_rotor_angles")),
                               analysis_error=analysis_error, fatal=(RCLError,), alive=self.context.ok,
                               foresight=self.foresight, imu=imu)
        self.closed = False
        self.checked = (None, None)  # (changes, their Parameters) from the last check, for its acceptance
        self._create_inputs(sim)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._accept_parameters)
        self.tables_builder = TablesBuilder(self.stepper.deliver_tables)
        if first_start:                     # stand-in tables until these are built (as after a parameter change)
            self.stepper.tables_wanted = self.parameters
            self.tables_builder.request(self.parameters)
        self.get_logger().info(
            f"conveyor twin {self.get_fully_qualified_name()} running: dt = {dt:g} s, "
            f"real_time_factor = {value('real_time_factor'):g}, "
            f"publishing every {steps_per_publish * dt:g} s of simulated time, "
            f"/clock {'on' if value('publish_clock') else 'off'} while real_time_factor != 1")
        if start:
            self.start()

    def start(self) -> None:
        """Start stepping and publishing; last, as set-up time is not time due."""
        self.stepper.start()

    def value(self, name: str):
        """The current value of parameter ``name``."""
        return self.get_parameter(name).value

    # --- set-up ---------------------------------------------------------------------------
    def _log_configuration(self, source: str, changed: list[str]) -> None:
        """INFO: which preset or file was loaded, and what -p / --params-file changed in it; WARN: what they
        gave that is no parameter of the twin (a typo is otherwise silently ignored)."""
        self.get_logger().info(f"model parameters from {source}")
        if changed:
            self.get_logger().info(f"overridden by -p / --params-file: {'; '.join(changed)}")
        unknown = sorted(name for name in self._parameter_overrides if not self.has_parameter(name))
        if unknown:   # a typo would run the twin on the preset's value: refuse to start (exit 1)
            named = ", ".join(name + did_you_mean(name, self._parameters) for name in unknown)
            raise ParameterError(f"not a parameter of conveyor_twin: {named} (conveyor_twin --help lists them)")
        self._warn_hz("inverter.omega_setpoint", self.parameters.inverter.omega_setpoint)

    def _warn_hz(self, name: str, omega_s: float) -> None:
        """WARN where a speed [rad/s] looks like a frequency [Hz] typed in its place (drive.hz_typed_as_rad_s)."""
        warning = hz_typed_as_rad_s(omega_s, self.parameters, name)
        if warning:
            as_hz = frequency_to_omega_s(omega_s, self.parameters.motor.pole_pairs)
            self.get_logger().warning(f"{warning}: write -p {name}:={as_hz:.6g}")

    def _create_inputs(self, sim: ConveyorSimulation) -> None:
        """Command subscriptions and the reset service: no model access here, the stepper applies them in order."""
        inbox, loads = self.stepper.inbox, rotor_loads_command(sim)

        def command(topic: str, type_name: str, message, apply, *arguments) -> None:
            self.outputs.record_input(self.resolve_topic_name(topic), type_name, message, self.stepper.stamp_time())
            inbox.command(topic, apply, *arguments)

        self.create_subscription(Float64, "speed_setpoint", lambda m: command(
            "speed_setpoint", "std_msgs/msg/Float64", m, sim.set_speed_setpoint, m.data), ri.INPUT_QOS)
        self.create_subscription(Float64, "load_torque", lambda m: command(
            "load_torque", "std_msgs/msg/Float64", m, sim.set_loads, m.data), ri.INPUT_QOS)
        self.create_subscription(Float64MultiArray, "load_torques", lambda m: command(
            "load_torques", "std_msgs/msg/Float64MultiArray", m, loads, *m.data), ri.INPUT_QOS)
        self.create_service(Trigger, "reset", self._on_reset)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.stepper.inbox.request(self.stepper.reset)
        response.success = True
        response.message = reset_text(self.stepper.initial_rotor_angles)
        return response

    # --- parameters (executor thread) -------------------------------------------------------
    def _check_parameters(self, changes) -> SetParametersResult:
        try:
            for change in changes:
                if not change.name or not self.has_parameter(change.name):
                    raise ParameterError(f"{change.name!r} is not a parameter of conveyor_twin"
                                         f"{did_you_mean(change.name, self._parameters)}")
            settings = {change.name: change.value for change in changes if change.name not in MODEL_LOOKUP}
            if settings:
                check_settings({setting.name: settings.get(setting.name, self.value(setting.name))
                                for setting in SETTINGS})
            model = any(change.name in MODEL_LOOKUP for change in changes)
            self.checked = (changes, apply_changes(self.parameters, changes) if model else None)
        except ParameterError as error:
            self.get_logger().warning(f"rejected: {error}")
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
                self.stepper.tables_wanted = self.parameters
                self.tables_builder.request(self.parameters)
        self.stepper.inbox.request(self.stepper.use_parameters, self.parameters if model else None, names)
        shown = ", ".join(f"{name} = {_shown(value)!r}" for name, value in names.items())
        self.get_logger().info(f"parameters set: {shown}")
        if "inverter.omega_setpoint" in names:
            self._warn_hz("inverter.omega_setpoint", names["inverter.omega_setpoint"])

    def close(self) -> None:
        """Stop the threads and release the Rerun sink (never blocks long: the logger owns that); one line
        says where the twin stopped. Again: nothing."""
        if self.closed:
            return
        self.closed = True
        self.stepper.close()
        self.tables_builder.close()
        if self.foresight is not None:
            self.foresight.close()
        self.outputs.close()
        # on stderr from Python, flushed before the process ends (os._exit): a signal may have shut the context
        # down (no /rosout), and rcutils' buffered console output would be lost
        print(f"conveyor_twin: {stop_summary(self.stepper)}", file=sys.stderr, flush=True)

    def destroy_node(self) -> None:
        """``close``, then rclpy's own clean-up of the node."""
        self.close()
        super().destroy_node()


def stop_summary(stepper: Stepper) -> str:
    """One line at the stop: model time, state and slips, commands and overruns since the start."""
    status, sim, inbox = stepper.sync_status(), stepper.sim, stepper.inbox
    state = f"{status.state}, {status.slip_count} slips" if status is not None else "no status yet"
    return (f"stopped at t = {sim.t:.2f} s of model time ({stepper.step_count * sim.dt:.2f} s since start): {state}; "
            f"omega1 {sim.rotor_speeds[0]:.1f} rad/s, omega2 {sim.rotor_speeds[1]:.1f} rad/s; {inbox.commands} "
            f"commands ({inbox.rejected_commands} rejected), {stepper.pace.pacer.overruns} overruns")


def _shown(value):
    """A parameter value as the user wrote it: rclpy hands double and integer arrays over as array.array."""
    return value.tolist() if hasattr(value, "tolist") else value


def _open_rerun(node: Node, sim: ConveyorSimulation, sink: str):
    """The Rerun logger for ``sink``, or None (off, or rerun-sdk / the logger module not available)."""
    if sink == "off":
        return None
    try:
        from ..rerun_logger import RerunLogger
    except ImportError as error:
        node.get_logger().info(f"rerun = {sink!r}: live view not available ({error})")
        return None
    try:
        logger = RerunLogger.open(sink, sim.parameters, sim.point_p)
    except ValueError as error:
        raise ParameterError(f"rerun = {sink!r}: {error}") from None
    node.get_logger().info(f"rerun = {sink!r}: " + (f"logging to {logger.description}" if logger else "live view off"))
    return logger


USAGE = """\
The conveyor twin: a vibratory conveyor with two self-synchronizing inertial vibrators, simulated
and published over ROS 2 (docs/ros_interface.md).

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
                                   description=USAGE.format(settings=settings_help(SETTINGS)),
                                   formatter_class=argparse.RawDescriptionHelpFormatter)


def main(args=None) -> NoReturn:
    """Entry point ``conveyor_twin``: spin until SIGINT or SIGTERM (exit code 0); 1 on an unusable
    configuration, 2 on a bad command line; ``--help`` prints the usage and starts nothing.

    After the node and the ROS context are shut down cleanly the process ends at once (``os._exit``):
    the interpreter's own finalization of numba, numpy and the DDS libraries is slow and has nothing
    left to do.
    """
    argv = sys.argv if args is None else args
    try:
        check_params_files(argv)
    except ParameterError as error:
        print(f"conveyor_twin: {error}", file=sys.stderr)
        os._exit(1)
    parse_own_arguments(_command_line(), argv)  # exits here on --help (0) or a bad argument (2)
    code = run_in_ros("conveyor_twin", argv, _spin, {ParameterError: 1, ParameterException: 1, InputError: 1},
                      interrupted=0)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def check_params_files(argv: list[str]) -> None:
    """Each ``--params-file FILE`` among the ROS arguments exists and is a ROS 2 parameter file (a node name,
    then ``ros__parameters``); else ParameterError, one line naming the fix (a preset or parameter file goes in
    with -p parameter_file:=FILE, a scenario is played by scenario_player)."""
    files = [argv[i + 1] for i, argument in enumerate(argv[:-1]) if argument == "--params-file"]
    for name in files:
        path = Path(name)
        if not path.is_file():
            raise ParameterError(f"--params-file {name}: no such file")
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as error:
            raise ParameterError(f"--params-file {yaml_error(name, error)}") from None
        except OSError as error:
            raise ParameterError(f"--params-file {name}: cannot read: {error.strerror}") from None
        if not (isinstance(data, dict) and data and all(isinstance(v, dict) and "ros__parameters" in v
                                                        for v in data.values())):
            use = (f"a scenario is played with scenario_player {name}" if isinstance(data, dict) and "duration" in data
                   else f"a preset or parameter file is given with -p parameter_file:={name}")
            raise ParameterError(f"--params-file {name} is not a ROS 2 parameter file (expected 'conveyor_twin:' or "
                                 f"'/**:' with 'ros__parameters:' under it); {use}")


def _integer_hint(error: Exception) -> str:
    """'; write 0.0' where rclpy refused an integer for a double parameter (-p real_time_factor:=0)."""
    found = re.search(r"to '(-?\d+)' of type 'INTEGER', expecting type 'DOUBLE'", str(error))
    return f"; write {found.group(1)}.0 (a double needs a decimal point)" if found else ""


def _spin(nodes: list) -> None:
    """Serve the twin until ROS shuts down; a callback that fails is logged and the twin serves on. The
    executor wakes every SIGNAL_POLL, so that Python runs the signal handlers promptly."""
    try:
        node = ConveyorTwin(start=False)
    except ParameterException as error:     # rclpy's text, and what to type instead
        raise ParameterError(f"{error}{_integer_hint(error)}") from None
    nodes.append(node)   # before it publishes: a signal from then on reaches run_in_ros with the node to close
    node.start()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while rclpy.ok():
        try:
            executor.spin_once(timeout_sec=SIGNAL_POLL)
        except (KeyboardInterrupt, ExternalShutdownException, RCLError):
            raise
        except Exception as error:  # noqa: BLE001
            node.get_logger().error(f"callback failed: {type(error).__name__}: {error}")


if __name__ == "__main__":
    sys.exit(main())
