"""``scenario_player``: play a scenario's setpoint, load and fault programs to a running twin.

Its usage, parameters, time base and exit codes are USAGE (``scenario_player --help``), its
parameters SETTINGS; the scenario format is docs/scenarios.md. Contract: ScenarioPlayer
configures the twin once (its run-time parameters to the scenario's, initial_rotor_angles, reset;
TwinMismatch when a read-only one differs) and then, on each update of its clock (the twin's /clock
if it publishes one, else its steady wall clock), publishes the program values at the scenario
time since the reset; a fault step goes out once, at the first update at or after its time.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import rclpy
from rcl_interfaces.msg import Parameter as ParameterMessage
from rcl_interfaces.srv import GetParameters, SetParametersAtomically
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from ..model.parameters import ParameterError, describe, load_file, load_preset, to_dict
from ..scenario import FAULT_FIELDS, Scenario, load_scenario, scenario_names
from .cli import parse_own_arguments, run_in_ros
from .interface import CLOCK_QOS, COMMANDER_QOS
from .parameters import MODEL_LOOKUP, MODEL_NAMES, Setting, declare_settings, ros_name, settings_help

SETTINGS: tuple[Setting, ...] = (
    Setting("scenario", "", "shipped scenario name or scenario file path (or give it as the argument)"),
    Setting("twin", "conveyor_twin", "node name of the twin whose parameters and reset service it uses"),
    Setting("configure_twin", True, "true: set the twin's run-time parameters and initial rotor angles to the "
            "scenario's and reset it; false: play into the twin as it is"),
    Setting("wait_timeout", 30.0, "wall time to wait for the twin, its /clock and its services [s]", 0.0, 3600.0,
            low_open=True),
    Setting("rate", 50.0, "input updates per second of the player's clock [Hz]", 0.1, 10000.0),
)
"""The player's ROS parameters (start-up only), declared and listed by --help from here."""
WAIT_REPORT = 5.0         # [s] wall time between "still waiting" lines
PROGRESS_STEPS = 10       # progress lines per scenario

USAGE = """\
Plays a scenario's inverter setpoint and load programs (a shipped name from config/scenarios/ or a
file in the format vibsync-sim reads) over the topics to a running conveyor_twin in the same
ROS_DOMAIN_ID and namespace: speed_setpoint (std_msgs/Float64, omega_s [rad/s]) and load_torques
(std_msgs/Float64MultiArray, (M_load1, M_load2) [N m], eq 4.5); its fault program as changes of
the twin's run-time parameters faults.motor_supply, faults.bearing_loss, ... at their times.

Before playing it waits for the twin, reads its parameters and (configure_twin) sets the run-time
ones to the scenario's values, sets initial_rotor_angles and calls its reset service; it refuses
to play when a read-only parameter differs (start the twin with the scenario's preset). The twin
starts with its rotors at rest: a scenario's initial rotor speeds are not replayed.
Time: the twin's /clock when it publishes one (real_time_factor != 1, or use_sim_time:=true on the
player; then at most `rate` updates per simulated second), else the player's steady wall clock.
A fault step goes out at the first update at or after its time, as one change of the twin's
parameters. It says what it waits for, and logs the scenario time, setpoint and load every tenth
of the scenario and each fault step.

parameters (--ros-args -p NAME:=VALUE; doubles need a decimal point, rate:=100.0):
{parameters}

exit codes:
  0    the scenario played to its end
  1    no twin within wait_timeout, the twin does not match the scenario (named), or it refused a
       fault step
  2    bad scenario or option (the key and the allowed range named)
  130  interrupted (SIGINT, SIGTERM)

examples:
  scenario_player fig7
  scenario_player --ros-args -p scenario:=my_ramp.yaml -p wait_timeout:=60.0 -r __ns:=/line1
"""


def usage() -> str:
    """The --help text, its parameter list from SETTINGS."""
    return USAGE.format(parameters=settings_help(SETTINGS))


class TwinMismatch(Exception):
    """The twin cannot play this scenario (not found, or a read-only parameter differs)."""


class ScenarioPlayer(Node):
    """Sends a scenario's input programs to the twin (see the module docstring)."""

    def __init__(self, scenario_name: str | None):
        super().__init__("scenario_player")
        values = declare_settings(self, SETTINGS)
        name = scenario_name or values["scenario"]
        if not name:
            raise ParameterError(f"no scenario: give one, e.g. 'scenario_player fig7' "
                                 f"(shipped: {', '.join(scenario_names())})")
        self.scenario: Scenario = load_scenario(name)
        self.rate, self.twin, self.timeout = values["rate"], values["twin"], values["wait_timeout"]
        self.pub_setpoint = self.create_publisher(Float64, "speed_setpoint", COMMANDER_QOS)
        self.pub_loads = self.create_publisher(Float64MultiArray, "load_torques", COMMANDER_QOS)
        self.start: float | None = None
        self.sim_time = False
        self.clock_seen = False
        self.playing = False
        self.next_update = 0.0
        self.finished = False
        self.scenario_time = 0.0
        self.next_progress = 0.0
        self.faults_sent = self.scenario.parameters.faults   # what the twin has after the configuration
        self.fault_client = None
        self.refused: str | None = None

    # --- preparation ------------------------------------------------------------------------
    def prepare(self) -> None:
        """Wait for the twin, follow its /clock if it publishes one, configure and reset it."""
        self._wait(lambda: self.pub_setpoint.get_subscription_count() > 0 and
                   self.pub_loads.get_subscription_count() > 0,
                   "a twin subscribed to speed_setpoint and load_torques")
        twin_values = self._get_twin_parameters(["real_time_factor"] + [ros_name(*n) for n in MODEL_NAMES])
        self.sim_time = twin_values["real_time_factor"] != 1.0 or self.get_parameter("use_sim_time").value
        if self.sim_time:
            # Subscribe before the reset, so that the first /clock after it starts the scenario.
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
            self.create_subscription(Clock, "/clock", self._on_clock, CLOCK_QOS)
            self._wait(lambda: self.clock_seen, "/clock from the twin")
        if self.get_parameter("configure_twin").value:
            self._configure_twin(twin_values)
        if self.scenario.faults.steps:
            self.fault_client = self.create_client(SetParametersAtomically, f"{self.twin}/set_parameters_atomically")
            self._wait(self.fault_client.service_is_ready, f"service {self.twin}/set_parameters_atomically")
        self.playing = True
        if not self.sim_time:
            self.create_timer(1.0 / self.rate, lambda: self._advance(time.monotonic()))

    def _configure_twin(self, twin_values: dict) -> None:
        """Match the twin's parameters to the scenario, with the inputs of t = 0 as the values a reset uses."""
        wanted = to_dict(self.scenario.parameters)
        wanted["inverter"]["omega_setpoint"] = self.scenario.setpoint_at(0.0)
        wanted["loads"]["delta_m_load"], wanted["loads"]["m_load_common"] = self.scenario.loads_at(0.0)
        changes, conflicts = [], {}
        for section, name in MODEL_NAMES:
            key, value = ros_name(section, name), wanted[section][name]
            if _same(twin_values[key], value):
                continue
            if describe(section, name)["runtime"]:
                changes.append(Parameter(key, value=value))
            else:
                conflicts[key] = (twin_values[key], value)
        if conflicts:
            differ = "; ".join(f"{key} = {twin!r} (scenario: {value!r})" for key, (twin, value) in conflicts.items())
            raise TwinMismatch(f"the twin's read-only parameters differ from scenario '{self.scenario.name}': "
                               f"{differ}; start the twin with them: {restart_command(self.scenario, conflicts)}")
        initial = self.scenario.initial
        if initial.omega1 or initial.omega2 or initial.omega_s:
            self.get_logger().warning("the twin starts with its rotors at rest: the scenario's initial "
                                      "speeds are not replayed")
        changes.append(Parameter("initial_rotor_angles", value=[initial.phi1, initial.phi2]))
        self._set_twin_parameters(changes)
        reply = self._call(Trigger, "reset", Trigger.Request())
        if not reply.success:
            raise TwinMismatch(f"the twin refused to reset: {reply.message}")
        self.get_logger().info(f"twin configured ({len(changes)} parameters) and reset")

    def _get_twin_parameters(self, names: list[str]) -> dict:
        reply = self._call(GetParameters, f"{self.twin}/get_parameters", GetParameters.Request(names=names))
        return {name: Parameter.from_parameter_msg(ParameterMessage(name=name, value=value)).value
                for name, value in zip(names, reply.values)}

    def _set_twin_parameters(self, parameters: list[Parameter]) -> None:
        request = SetParametersAtomically.Request(parameters=[p.to_parameter_msg() for p in parameters])
        reply = self._call(SetParametersAtomically, f"{self.twin}/set_parameters_atomically", request)
        if not reply.result.successful:
            raise TwinMismatch(f"the twin refused the scenario's parameters: {reply.result.reason}")

    def _call(self, kind, name: str, request):
        client = self.create_client(kind, name)
        try:
            self._wait(client.service_is_ready, f"service {name}")
            future = client.call_async(request)
            self._wait(future.done, f"the reply of {name}")
            return future.result()
        finally:
            self.destroy_client(client)

    def _wait(self, condition, what: str) -> None:
        """Spin until ``condition()``; say what it waits for when that takes a while, give up after wait_timeout."""
        start = time.monotonic()
        next_report = start + 0.5           # discovery alone takes 0.2-0.5 s: no line for that
        while not condition():
            now = time.monotonic()
            if now - start > self.timeout:
                raise TwinMismatch(f"gave up after {self.timeout:g} s waiting for {what}: is {self.twin} running in "
                                   f"ROS_DOMAIN_ID {self.context.get_domain_id()}, namespace "
                                   f"{self.get_namespace()}? (wait_timeout sets how long to wait)")
            if now >= next_report:
                self.get_logger().info(
                    f"still waiting for {what} ({int(now - start)} of {self.timeout:g} s)" if now - start > 1.0 else
                    f"waiting up to {self.timeout:g} s for {what} (ROS_DOMAIN_ID {self.context.get_domain_id()}, "
                    f"namespace {self.get_namespace()})")
                next_report = now + WAIT_REPORT
            rclpy.spin_once(self, timeout_sec=0.05)

    # --- playing ----------------------------------------------------------------------------
    def _on_clock(self, message: Clock) -> None:
        self.clock_seen = True
        self._advance(message.clock.sec + 1e-9 * message.clock.nanosec)

    def _advance(self, now: float) -> None:
        """Send the inputs of scenario time ``now - start`` (start: the first call after the reset)."""
        if self.finished or not self.playing:
            return
        if self.start is None:
            self.start = now
            self.get_logger().info(f"playing scenario '{self.scenario.name}' ({self.scenario.duration:g} s)")
        t = now - self.start
        if t < self.next_update:
            return
        self.scenario_time = min(t, self.scenario.duration)
        self._send(self.scenario_time)
        self._send_faults(self.scenario_time)
        self.next_update = max(self.next_update + 1.0 / self.rate, t)
        if self.scenario_time >= self.next_progress and t < self.scenario.duration:
            self._report_progress(self.scenario_time)
        if t >= self.scenario.duration:
            self.finished = True
            self.get_logger().info(f"scenario '{self.scenario.name}' done at t = {self.scenario.duration:g} s")

    def _report_progress(self, t: float) -> None:
        """One line every tenth of the scenario: its time, the setpoint and the loads just sent."""
        step = self.scenario.duration / PROGRESS_STEPS
        self.next_progress = (math.floor(t / step) + 1) * step
        delta_m, common = self.scenario.loads_at(t)
        self.get_logger().info(f"t = {t:.1f} of {self.scenario.duration:g} s "
                               f"({100 * t / self.scenario.duration:.0f} %): "
                               f"setpoint {self.scenario.setpoint_at(t):.2f} rad/s, dM {delta_m:+.3f} N m, "
                               f"common {common:+.3f} N m")

    def _send(self, t: float) -> None:
        delta_m, common = self.scenario.loads_at(t)
        self.pub_setpoint.publish(Float64(data=float(self.scenario.setpoint_at(t))))
        self.pub_loads.publish(Float64MultiArray(data=[common + 0.5 * delta_m, common - 0.5 * delta_m]))


    def _send_faults(self, t: float) -> None:
        """The faults.<field> parameters that the fault program changes by time t, to the twin (not waited for)."""
        faults = self.scenario.faults.at(t)
        if faults == self.faults_sent:
            return
        changed = [name for name in FAULT_FIELDS if getattr(faults, name) != getattr(self.faults_sent, name)]
        parameters = [Parameter(ros_name("faults", name), value=list(getattr(faults, name))) for name in changed]
        request = SetParametersAtomically.Request(parameters=[p.to_parameter_msg() for p in parameters])
        self.fault_client.call_async(request).add_done_callback(lambda future: self._fault_reply(future, t))
        self.faults_sent = faults
        self.get_logger().info(f"t = {t:.2f} s: faults {', '.join(faults.active()) or 'none (healthy)'} "
                               f"({', '.join(p.name for p in parameters)} sent)")

    def _fault_reply(self, future, t: float) -> None:
        result = future.result().result
        if not result.successful:
            self.refused = f"the twin refused the fault step at t = {t:.2f} s: {result.reason}"
            self.get_logger().error(self.refused)


def restart_command(scenario, conflicts: dict) -> str:
    """The conveyor_twin command line that starts the twin with the scenario's read-only parameters: its preset
    (or parameter file), then each value in ``conflicts`` ({ROS name: (twin's, scenario's)}) the preset lacks."""
    arguments, base = [], None
    if scenario.preset:
        arguments.append(f"preset:={scenario.preset}")
        base = to_dict(load_preset(scenario.preset))
    elif scenario.parameter_file:
        arguments.append(f"parameter_file:={scenario.parameter_file}")
        base = to_dict(load_file(scenario.parameter_file))
    for key, (_, value) in conflicts.items():
        section, name = MODEL_LOOKUP[key]
        if base is None or not _same(base[section][name], value):
            arguments.append(f"{key}:={_ros_value(value)}")
    return "conveyor_twin --ros-args " + " ".join(f"-p {argument}" for argument in arguments)


def _ros_value(value) -> str:
    """A value as -p NAME:=VALUE takes it: doubles with a decimal point, booleans and lists as YAML."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_ros_value(v) for v in value) + "]"
    return repr(value)


def _same(twin_value, value) -> bool:
    """A twin's parameter value equals the scenario's (ROS gives a double array as an array.array)."""
    return list(twin_value) == value if isinstance(value, list) else twin_value == value


def main(args=None) -> int:
    """Entry point ``scenario_player``; see the module docstring for arguments and exit codes."""
    argv = sys.argv if args is None else args
    options = argparse.ArgumentParser(prog="scenario_player", usage="scenario_player [SCENARIO] [--ros-args ...]",
                                      description=usage(), formatter_class=argparse.RawDescriptionHelpFormatter)
    options.add_argument("scenario", nargs="?", metavar="SCENARIO",
                         help="shipped scenario name (e.g. fig7) or scenario file path; or the scenario parameter")
    cli = parse_own_arguments(options, argv)

    def play(nodes: list) -> None:
        player = ScenarioPlayer(cli.scenario)
        nodes.append(player)
        player.prepare()
        while not player.finished:
            rclpy.spin_once(player, timeout_sec=0.1)
        linger = time.monotonic() + 0.2  # let the last commands leave before the node goes
        while time.monotonic() < linger:
            rclpy.spin_once(player, timeout_sec=0.05)
        if player.refused:
            raise TwinMismatch(player.refused)

    return run_in_ros("scenario_player", argv, play, {ParameterError: 2, ParameterException: 2, TwinMismatch: 1})


if __name__ == "__main__":
    sys.exit(main())
