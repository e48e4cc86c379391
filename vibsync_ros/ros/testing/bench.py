"""Real twins and monitors on one ROS domain, driven and watched from one in-process probe.

``Bench`` is the context-manager API; the pytest fixtures (plugin.py) are thin wrappers of it.
"""
from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

from std_srvs.srv import Trigger

from ...model.parameters import DEFAULT_PRESET, load_preset, to_dict
from .. import interface
from .. import parameters as twin_parameters
from .. import sync_monitor as monitor_node
from .domains import DomainLease, lease_domain
from .probe import Probe
from .processes import RosProcess
from .values import as_declared, ros_argument, status_values
from .waiting import wait_until

START_TIMEOUT = 120.0
"""Wall time a node gets to start [s]: a first start after an install compiles the model (15-30 s, more
on a loaded machine)."""
WAIT_TIMEOUT = 60.0
"""Default wall time of ``wait_for_state`` [s]."""
SERVICE_TIMEOUT = 30.0
"""Wall time for a service (parameters, reset) to answer [s]."""
PLAY_TIMEOUT = 600.0
"""Default wall time a scenario gets to play to its end [s]."""
INTERRUPTED = 130
"""scenario_player's exit code when it is stopped by a signal."""
COMMAND_RETRY = 0.5
"""[s] wall time between two sends of a first command that the twin has not counted yet (TwinHandle._command)."""


def twin_defaults() -> dict:
    """Every parameter of conveyor_twin with a default of its declared type (the model's from the default preset)."""
    model = to_dict(load_preset(DEFAULT_PRESET))
    defaults = {setting.name: setting.default for setting in twin_parameters.SETTINGS}
    defaults.update({twin_parameters.ros_name(section, name): model[section][name]
                     for section, name in twin_parameters.MODEL_NAMES})
    return defaults


def start_arguments(node: str, values: dict, defaults: dict) -> list[str]:
    """``-p`` arguments for ``values`` in their declared types; ValueError naming an unknown parameter."""
    unknown = [name for name in values if name not in defaults and not name.startswith("qos_overrides.")
               and name != "use_sim_time"]
    if unknown:
        raise ValueError(f"not a parameter of {node}: {', '.join(sorted(unknown))}")
    arguments = []
    for name, value in values.items():
        arguments += ros_argument(name, as_declared(name, value, defaults.get(name)))
    return arguments


def namespaced(namespace: str | None) -> str:
    """'' for the root namespace, else '/name' (a leading slash added, a trailing one dropped)."""
    text = (namespace or "").strip("/")
    return f"/{text}" if text else ""


def namespace_remap(namespace: str) -> list[str]:
    """The ROS arguments that put a node into ``namespace`` ('' for the root namespace: none)."""
    return ["-r", f"__ns:={namespace}"] if namespace else []


class NodeHandle:
    """A running node of the bench: its process, log, and its synchronization status on /diagnostics."""

    def __init__(self, bench: Bench, process: RosProcess, namespace: str, name: str):
        self.bench, self.process, self.namespace = bench, process, namespace
        self.node_name = f"{namespace}/{name}"
        self._since = -math.inf   # statuses received before this wall time are stale (reset)

    @property
    def log(self) -> str:
        """Everything the node printed so far."""
        return self.process.log()

    @property
    def domain_id(self) -> int:
        return self.bench.domain_id

    def topic(self, name: str) -> str:
        """The absolute name of the node's topic ``name`` (``trough/imu`` -> ``/line1/trough/imu``)."""
        return name if name.startswith("/") else f"{self.namespace}/{name}"

    def status_name(self, task: str = interface.SYNCHRONIZATION_TASK) -> str:
        """``<fully qualified node name>: <task>`` (interface.status_name, both nodes)."""
        return interface.status_name(self.node_name, task)

    def diagnostics(self, task: str = interface.SYNCHRONIZATION_TASK) -> dict | None:
        """The newest status of ``task`` as a dict of typed values (values.status_values), None before the first."""
        newest = self.bench.probe.newest_status(self.status_name(task), self._since)
        return None if newest is None else status_values(newest[1], newest[0])

    def wait_for_state(self, state: str, timeout: float = WAIT_TIMEOUT) -> dict:
        """The synchronization status values (typed) of the first status that says ``state`` (wait_for_status)."""
        return self.wait_for_status(lambda values: values.get("state") == state, timeout, f"state {state!r}")

    def wait_for_status(self, condition, timeout: float = WAIT_TIMEOUT, what: str = "the condition") -> dict:
        """The values (typed) of the first synchronization status that meets ``condition(values)``: the newest one
        at the call, else the first received after it (none is skipped, however briefly it holds). AssertionError
        with the last state and the log's tail after ``timeout`` wall seconds, or when the node ends."""
        records = self._records()
        cursor = max(len(records) - 1, 0)

        def reached():
            nonlocal records, cursor
            self._check_running()
            if not records:   # no status yet: the probe's list of this name begins with the first
                records = self._records()
            for when, stamp, status in records[cursor:]:
                cursor += 1
                if when > self._since and condition(values := status_values(status, stamp)):
                    return values
            return None
        return wait_until(reached, timeout, f"{self.status_name()!r} to say {what}",
                          details=lambda: f"last: {self._last_state()}\n{self.process.tail()}")

    def _records(self) -> list:
        """[(wall time, stamp, DiagnosticStatus)] of the synchronization status, as the probe appends them."""
        return self.bench.probe.statuses_by_name.get(self.status_name(), [])

    def _last_state(self) -> str:
        status = self.diagnostics()
        return "nothing yet" if status is None else f"{status.get('state')!r}, {status['message']!r}"

    def _check_running(self) -> None:
        if not self.process.running:
            raise AssertionError(f"{self.node_name} ended with exit code {self.process.process.poll()}\n"
                                 f"{self.process.tail()}")

    def _wait_started(self, task: str, timeout: float) -> None:
        def started():
            self._check_running()
            return self.bench.probe.newest_status(self.status_name(task)) is not None
        wait_until(started, timeout, f"{self.node_name} to start (its first status {self.status_name(task)!r})",
                   details=self.process.tail)


class TwinHandle(NodeHandle):
    """A running ``conveyor_twin``: commands, parameters, faults, scenarios, reset and its status."""

    def __init__(self, bench: Bench, process: RosProcess, namespace: str):
        super().__init__(bench, process, namespace, "conveyor_twin")
        self._pole_pairs = None
        self._taken_topics: set[str] = set()   # command topics on which the twin has counted one of ours

    # --- commands (topics) ------------------------------------------------------------------------
    def set_speed(self, hz: float | None = None, rad_s: float | None = None) -> None:
        """The inverter setpoint, as a supply frequency f [Hz] or a synchronous speed omega_s = 2 pi f / p [rad/s];
        the twin's inverter ramps to it (inverter.ramp_up / ramp_down)."""
        if (hz is None) == (rad_s is None):
            raise ValueError("set_speed: give exactly one of hz or rad_s")
        if hz is not None:
            rad_s = 2.0 * math.pi * hz / self.pole_pairs
        self._command("speed_setpoint", rad_s)

    def set_loads(self, delta_m_load: float | None = None, loads=None) -> None:
        """The load torques: the difference dM = M_load1 - M_load2 [N m] (eq 4.5, the common part kept), or
        both ``loads`` = (M_load1, M_load2) [N m]."""
        if (delta_m_load is None) == (loads is None):
            raise ValueError("set_loads: give exactly one of delta_m_load or loads")
        if loads is None:
            self._command("load_torque", delta_m_load)
        else:
            self._command("load_torques", list(loads))

    def _command(self, topic: str, value) -> None:
        """Publish a command. The first on each topic is sent again every COMMAND_RETRY wall seconds until the
        twin's simulation status counts a new command, applied or rejected: the twin's best-effort reader drops
        what a writer sends before the reader has matched it, and the writer's side of that match
        (wait_for_subscribers) may come first (a lone setpoint was lost so on a loaded machine). Commands are
        values, so a second is harmless."""
        name, probe = self.topic(topic), self.bench.probe
        probe.wait_for_subscribers(name, SERVICE_TIMEOUT)
        if name in self._taken_topics:
            probe.publish(name, value)
            return
        counted, next_send = self._commands_counted(), 0.0

        def taken():
            nonlocal next_send
            self._check_running()
            if self._commands_counted() > counted:
                return True
            if time.monotonic() >= next_send:
                probe.publish(name, value)
                next_send = time.monotonic() + COMMAND_RETRY
            return False
        wait_until(taken, SERVICE_TIMEOUT, f"{self.node_name} to count a command on {name}",
                   details=self.process.tail)
        self._taken_topics.add(name)

    def _commands_counted(self) -> int:
        """The commands the twin's newest simulation status counts since its start, applied and rejected."""
        newest = self.bench.probe.newest_status(self.status_name(interface.SIMULATION_TASK))
        if newest is None:
            return -1
        values = status_values(newest[1], newest[0])
        return values["commands"] + values["rejected_commands"]

    @property
    def pole_pairs(self) -> int:
        """The motors' pole pairs p (read-only in the twin: asked once)."""
        if self._pole_pairs is None:
            self._pole_pairs = self.get_parameters("motor.pole_pairs")[0]
        return self._pole_pairs

    # --- parameters and faults -----------------------------------------------------------------------
    def get_parameters(self, *names: str) -> list:
        return self.bench.probe.get_parameters(self.node_name, *names)

    def set_parameters(self, values: dict, check: bool = True) -> list:
        """Set parameters {dotted name: value} in one call (an int for a double is sent as a float). Returns the
        SetParametersResult of each; ``check``: AssertionError with the twin's reasons when one is refused."""
        probe = self.bench.probe
        results = probe.set_parameters(*probe.typed_parameters(self.node_name, values), node=self.node_name)
        refused = [f"{name}: {result.reason}" for name, result in zip(values, results) if not result.successful]
        if check and refused:
            raise AssertionError(f"{self.node_name} refused " + "; ".join(refused))
        return results

    def trip(self, rotor: int) -> None:
        """Motor ``rotor`` (1 or 2) loses its supply (faults.motor_supply): no torque, the rotor coasts."""
        self._supply(rotor, False)

    def restore(self, rotor: int) -> None:
        """Motor ``rotor`` (1 or 2) has its supply again."""
        self._supply(rotor, True)

    def _supply(self, rotor: int, supplied: bool) -> None:
        if rotor not in (1, 2):
            raise ValueError(f"rotor {rotor!r}: expected 1 or 2")
        supply = list(self.get_parameters("faults.motor_supply")[0])
        supply[rotor - 1] = supplied
        self.set_parameters({"faults.motor_supply": supply})

    # --- scenarios and reset ------------------------------------------------------------------------------
    def play(self, scenario: str, timeout: float = PLAY_TIMEOUT, wait: bool = True):
        """Play ``scenario`` (a shipped name or a file) into this twin with the real ``scenario_player`` (it
        configures and resets the twin first). ``wait``: until it ends, AssertionError unless it ends with exit
        code 0; returns its log. Else returns its RosProcess at once (stopped at the bench's close)."""
        player = self.bench.start_process("scenario_player", "vibsync_ros.ros.scenario_player",
                                          namespace_remap(self.namespace), args=[str(scenario)])
        if not wait:
            return player
        wait_until(lambda: not player.running, timeout, f"scenario {scenario} to end", details=player.tail)
        code, _ = player.stop()
        if code != 0:
            raise AssertionError(f"scenario_player {scenario} ended with exit code {code}\n{player.tail()}")
        return player.log()

    def reset(self) -> dict:
        """The twin's reset service (rotors at rest, inverter at 0 Hz, setpoint and loads from the parameters).
        Returns the first status from the reset state (typed); statuses from before are no longer seen."""
        called = time.monotonic()
        response = self.bench.probe.call(Trigger, self.topic("reset"), Trigger.Request(), SERVICE_TIMEOUT)
        if not response.success:
            raise AssertionError(f"{self.node_name} refused the reset: {response.message}")
        name = self.status_name()

        def restarted():
            self._check_running()
            for when, stamp, status in reversed(list(self.bench.probe.statuses_by_name.get(name, ()))):
                if when <= called:
                    return None
                values = status_values(status, stamp)
                if values.get("state") == "starting" and values.get("sim_time_s", math.inf) < 0.5:
                    return when, values
            return None
        when, values = wait_until(restarted, WAIT_TIMEOUT, f"{name!r} from the reset state",
                                  details=self.process.tail)
        self._since = when - 1e-9
        return values


class MonitorHandle(NodeHandle):
    """A running ``sync_monitor`` on a twin's IMU: its synchronization status (``wait_for_state``, ``diagnostics``)."""

    def __init__(self, bench: Bench, process: RosProcess, twin: TwinHandle):
        super().__init__(bench, process, twin.namespace, "sync_monitor")
        self.twin = twin


class Bench:
    """Twins and monitors on one ROS domain (``domain_id``, else the user's ROS_DOMAIN_ID, else a free one of
    ``domains``, domains.lease_domain) with their logs in ``log_dir``; ``close`` stops every node with SIGINT
    and returns what went wrong (a non-zero exit, a traceback), each with its log's tail. As a context manager
    it raises AssertionError with those at the end."""

    def __init__(self, domain_id: int | None = None, log_dir: Path | str | None = None, domains=None):
        self.lease = DomainLease(domain_id) if domain_id is not None else lease_domain(domains)
        self.log_dir = Path(log_dir) if log_dir is not None else Path(tempfile.mkdtemp(prefix="vibsync_ros-"))
        self.processes: list[RosProcess] = []
        self._probe: Probe | None = None
        self._twin_defaults: dict | None = None

    @property
    def domain_id(self) -> int:
        return self.lease.domain_id

    @property
    def probe(self) -> Probe:
        """The bench's in-process node (created at first use)."""
        if self._probe is None:
            self._probe = Probe(self.domain_id, name="vibsync_testing")
        return self._probe

    def start_process(self, name: str, module: str, ros_args=(), args=()) -> RosProcess:
        suffix = f"_{len(self.processes)}"
        process = RosProcess(name, module, list(ros_args), self.domain_id, self.log_dir, args=args, name_suffix=suffix)
        self.processes.append(process)
        return process

    def conveyor_twin(self, preset: str | None = None, namespace: str | None = None, real_time_factor: float = 1.0,
                      params: dict | None = None, *, ros_args=(), start_timeout: float = START_TIMEOUT) -> TwinHandle:
        """Start the real ``conveyor_twin`` (rerun off unless ``params`` says otherwise) and return its handle once
        it publishes its status and listens to its command topics."""
        if self._twin_defaults is None:
            self._twin_defaults = twin_defaults()
        values = {"rerun": "off", "real_time_factor": float(real_time_factor), **(params or {})}
        if preset is not None:
            values["preset"] = preset
        namespace = namespaced(namespace)
        arguments = start_arguments("conveyor_twin", values, self._twin_defaults)
        probe = self.probe   # subscribed before the twin starts: its first statuses are not missed
        process = self.start_process("conveyor_twin", "vibsync_ros.ros.twin_node",
                                     [*arguments, *namespace_remap(namespace), *ros_args])
        twin = TwinHandle(self, process, namespace)
        twin._wait_started(interface.SIMULATION_TASK, start_timeout)
        for topic in ("speed_setpoint", "load_torque", "load_torques"):
            probe.wait_for_subscribers(twin.topic(topic), start_timeout)
        return twin

    def sync_monitor(self, twin: TwinHandle, *, start_timeout: float = START_TIMEOUT, **params) -> MonitorHandle:
        """Start the real ``sync_monitor`` on ``twin``'s trough/imu (its namespace) with ``params`` and return its
        handle once it publishes its first status."""
        defaults = {setting.name: setting.default for setting in monitor_node.SETTINGS}
        arguments = start_arguments("sync_monitor", params, defaults)
        process = self.start_process("sync_monitor", "vibsync_ros.ros.sync_monitor",
                                     [*arguments, *namespace_remap(twin.namespace)])
        monitor = MonitorHandle(self, process, twin)
        monitor._wait_started(interface.SYNCHRONIZATION_TASK, start_timeout)
        return monitor

    def close(self) -> list[str]:
        """Stop every node (SIGINT, newest first) and the probe; release the domain. Returns the problems."""
        problems = []
        for process in reversed(self.processes):
            was_running = process.running
            code, _ = process.stop()
            interrupted_player = process.name == "scenario_player" and was_running and code == INTERRUPTED
            if not interrupted_player and (problem := process.problem()):
                problems.append(problem)
        self.processes.clear()
        if self._probe is not None:
            self._probe.close()
            self._probe = None
        self.lease.release()
        return problems

    def __enter__(self) -> Bench:
        return self

    def __exit__(self, kind, error, traceback) -> None:
        problems = self.close()
        if problems and kind is None:
            raise AssertionError("\n\n".join(problems))


