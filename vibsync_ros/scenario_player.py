"""``scenario_player``: play a scenario's setpoint and load programs over topics to a running twin.

    scenario_player fig7                      # or: scenario_player --ros-args -p scenario:=fig7

Before playing it configures the twin (``configure_twin``, default true): it reads the twin's
model parameters, sets those that may change at run time to the scenario's values, refuses to
play (exit code 1) when a read-only one differs (start the twin with the scenario's preset),
sets ``initial_rotor_angles`` to the scenario's initial (phi1, phi2) and calls ``reset``.
The twin starts with its rotors at rest; initial rotor speeds of a scenario are not replayed.

Time: when the twin publishes /clock (its ``real_time_factor`` != 1, or ``use_sim_time`` is set
on the player) the scenario time is the /clock time since the reset and the inputs are sent on
/clock messages, at most ``rate`` times per simulated second; otherwise the player follows its
steady wall clock at ``rate`` [Hz]. Each update publishes ``speed_setpoint`` (omega_s [rad/s])
and ``load_torques`` (M_load1, M_load2) = (common + dM/2, common - dM/2) [N m] (eq 4.5).

Exit codes: 0 at the scenario's end, 1 twin not found or not matching, 2 bad scenario or
option, 130 interrupted (SIGINT, SIGTERM).
"""
from __future__ import annotations

import argparse
import math
import signal
import sys
import time

import rclpy
from rcl_interfaces.msg import Parameter as ParameterMessage, ParameterDescriptor
from rcl_interfaces.srv import GetParameters, SetParametersAtomically
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from .model.parameters import ParameterError, describe, to_dict
from .ros_interface import CLOCK_QOS, COMMANDER_QOS
from .ros_parameters import MODEL_NAMES, ros_name
from .scenario import Scenario, load_scenario, scenario_names


class TwinMismatch(Exception):
    """The twin cannot play this scenario (not found, or a read-only parameter differs)."""


class ScenarioPlayer(Node):
    """Sends a scenario's input programs to the twin (see the module docstring)."""

    def __init__(self, scenario_name: str | None):
        super().__init__("scenario_player")
        self.declare_parameter("scenario", "", _describe("shipped scenario name or scenario file path"))
        self.declare_parameter("rate", 50.0, _describe("input updates per second of the player's clock [Hz]"))
        self.declare_parameter("twin", "conveyor_twin", _describe("node name of the twin (its parameters, reset)"))
        self.declare_parameter("configure_twin", True,
                               _describe("set the twin's run-time parameters and initial angles, then reset it"))
        self.declare_parameter("wait_timeout", 30.0, _describe("wall time to wait for the twin [s]"))
        name = scenario_name or self.get_parameter("scenario").value
        if not name:
            raise ParameterError(f"no scenario: give one, e.g. 'scenario_player fig7' "
                                 f"(shipped: {', '.join(scenario_names())})")
        self.scenario: Scenario = load_scenario(name)
        self.rate = self.get_parameter("rate").value
        if not (math.isfinite(self.rate) and 0.1 <= self.rate <= 10000.0):
            raise ParameterError(f"rate = {self.rate!r} Hz is out of range: allowed [0.1, 10000] Hz")
        self.twin = self.get_parameter("twin").value
        self.timeout = self.get_parameter("wait_timeout").value
        self.pub_setpoint = self.create_publisher(Float64, "speed_setpoint", COMMANDER_QOS)
        self.pub_loads = self.create_publisher(Float64MultiArray, "load_torques", COMMANDER_QOS)
        self.start: float | None = None
        self.sim_time = False
        self.clock_seen = False
        self.playing = False
        self.next_update = 0.0
        self.finished = False
        self.scenario_time = 0.0

    # --- preparation ------------------------------------------------------------------------
    def prepare(self) -> None:
        """Wait for the twin, follow its /clock if it publishes one, configure and reset it."""
        self._wait(lambda: self.pub_setpoint.get_subscription_count() > 0 and
                   self.pub_loads.get_subscription_count() > 0, "the twin's speed_setpoint and load_torques")
        twin_values = self._get_twin_parameters(["real_time_factor"] + [ros_name(*n) for n in MODEL_NAMES])
        self.sim_time = twin_values["real_time_factor"] != 1.0 or self.get_parameter("use_sim_time").value
        if self.sim_time:
            # Subscribe before the reset, so that the first /clock after it starts the scenario.
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
            self.create_subscription(Clock, "/clock", self._on_clock, CLOCK_QOS)
            self._wait(lambda: self.clock_seen, "/clock from the twin")
        if self.get_parameter("configure_twin").value:
            self._configure_twin(twin_values)
        self.playing = True
        if not self.sim_time:
            self.create_timer(1.0 / self.rate, lambda: self._advance(time.monotonic()))

    def _configure_twin(self, twin_values: dict) -> None:
        """Match the twin's parameters to the scenario, with the inputs of t = 0 as the values a reset uses."""
        wanted = to_dict(self.scenario.parameters)
        wanted["inverter"]["omega_setpoint"] = self.scenario.setpoint_at(0.0)
        wanted["loads"]["delta_m_load"], wanted["loads"]["m_load_common"] = self.scenario.loads_at(0.0)
        changes, conflicts = [], []
        for section, name in MODEL_NAMES:
            key, value = ros_name(section, name), wanted[section][name]
            if twin_values[key] == value:
                continue
            if describe(section, name)["runtime"]:
                changes.append(Parameter(key, value=value))
            else:
                conflicts.append(f"{key} = {twin_values[key]!r} (scenario: {value!r})")
        if conflicts:
            raise TwinMismatch(f"the twin's read-only parameters differ from scenario '{self.scenario.name}': "
                               f"{'; '.join(conflicts)}; start the twin with its preset")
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
        deadline = time.monotonic() + self.timeout
        while not condition():
            if time.monotonic() > deadline:
                raise TwinMismatch(f"no {what} after {self.timeout:g} s: is conveyor_twin running in this "
                                   f"ROS_DOMAIN_ID?")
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
        self.next_update = max(self.next_update + 1.0 / self.rate, t)
        if t >= self.scenario.duration:
            self.finished = True
            self.get_logger().info(f"scenario '{self.scenario.name}' done at t = {self.scenario.duration:g} s")

    def _send(self, t: float) -> None:
        delta_m, common = self.scenario.loads_at(t)
        self.pub_setpoint.publish(Float64(data=float(self.scenario.setpoint_at(t))))
        self.pub_loads.publish(Float64MultiArray(data=[common + 0.5 * delta_m, common - 0.5 * delta_m]))


def _describe(text: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=text, read_only=True)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(args=None) -> int:
    """Entry point ``scenario_player``; see the module docstring for arguments and exit codes."""
    argv = sys.argv if args is None else args
    options = argparse.ArgumentParser(prog="scenario_player", description=__doc__.split("\n")[0])
    options.add_argument("scenario", nargs="?", help="shipped scenario name or scenario file path")
    rclpy.init(args=argv)
    signal.signal(signal.SIGTERM, _interrupt)
    cli = options.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    player, code = None, 0
    try:
        player = ScenarioPlayer(cli.scenario)
        player.prepare()
        while not player.finished:
            rclpy.spin_once(player, timeout_sec=0.1)
        linger = time.monotonic() + 0.2  # let the last commands leave before the node goes
        while time.monotonic() < linger:
            rclpy.spin_once(player, timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    except ParameterError as error:
        print(f"scenario_player: {error}", file=sys.stderr)
        code = 2
    except TwinMismatch as error:
        print(f"scenario_player: {error}", file=sys.stderr)
        code = 1
    finally:
        if player is not None:
            player.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
