"""Reliability of the twin under abuse (issue 10, "Done when"): the real executable, two namespaced twins
in one domain, a CPU hog on every core, 10^4 fuzzed commands, 10^3 random parameter sets, 200 resets,
SIGINT and SIGTERM. Wanted: no crash, no non-finite output, every rejection with its reason, and
diagnostics that keep coming and tell the truth.

The commands go out in batches at about 1 kHz (the stated lossless rate), and each batch must be
counted by the twin (its 'commands' and 'rejected_commands') before the next: the counts are then
exact, and equal what the model's own input checks say of each command.
"""
from __future__ import annotations

import math
import random
import signal
import subprocess
import sys
import time

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import AccelStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from vibsync_ros.model.estimator import STATES
from vibsync_ros.model.parameters import describe, load_preset
from vibsync_ros.model.simulation import ConveyorSimulation, InputError
from vibsync_ros.ros.parameters import MODEL_NAMES, SETTINGS, ros_name
from vibsync_ros.ros.testing.probe import assert_all_finite

pytestmark = pytest.mark.slow

COMMANDS = 10_000
PARAMETER_SETS = 1_000
RESETS = 200
BATCH = 250
COMMAND_RATE = 1000.0   # [1/s]
DIAGNOSTIC_GAP = 10.0
"""[s] of wall time: the longest silence allowed on /diagnostics of a twin, CPU hog included (normal
cadence here: 0.1 s of simulated time, at least 0.5x real time; 0.1 s of wall time while halted)."""
NASTY = (math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0)


class Hog:
    """One busy-looping process per core for the duration of a ``with`` block."""

    def __enter__(self):
        self.processes = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
        return self

    def __exit__(self, *exc):
        for process in self.processes:
            process.kill()
            process.wait()


def a_number(rng: random.Random, low: float, high: float) -> float:
    """A nasty, an out-of-range or an in-range number."""
    pick = rng.random()
    if pick < 0.3:
        return rng.choice(NASTY)
    if pick < 0.5:
        return rng.choice([low - 1.0, high * (1.0 + 1e-6) + 1e-9, -high, 10.0 * high])
    return rng.uniform(low, high)


def a_command(rng: random.Random, omega_max: float):
    """(topic, message) of one fuzzed command."""
    topic = rng.choice(["speed_setpoint", "load_torque", "load_torques"])
    if topic == "speed_setpoint":
        return topic, Float64(data=a_number(rng, 0.0, omega_max))
    if topic == "load_torque":
        return topic, Float64(data=a_number(rng, -2.0, 2.0))
    size = rng.choice([0, 1, 2, 2, 2, 3, 7])
    return topic, Float64MultiArray(data=[a_number(rng, -2.0, 2.0) for _ in range(size)])


def is_valid(sim: ConveyorSimulation, topic: str, message) -> bool:
    """What the model's own input checks say of a command (on a scratch simulation)."""
    try:
        if topic == "speed_setpoint":
            sim.set_speed_setpoint(message.data)
        elif topic == "load_torque":
            sim.set_loads(message.data)
        elif len(message.data) == 2:
            sim.set_rotor_loads(*message.data)
        else:
            return False
    except InputError:
        return False
    return True


RUNTIME_MODEL = [(ros_name(section, name), describe(section, name)) for section, name in MODEL_NAMES
                 if describe(section, name)["runtime"]]


def a_parameter(rng: random.Random) -> Parameter:
    """A random run-time parameter with a random value, of the right type or not."""
    pick = rng.random()
    if pick < 0.6:
        name, meta = rng.choice(RUNTIME_MODEL)
        kind, value = "double", a_number(rng, meta["low"], min(meta["high"], 1e10))
    elif pick < 0.7:
        name, kind = "initial_rotor_angles", "double_array"
        value = [a_number(rng, -10.0, 10.0) for _ in range(rng.choice([0, 1, 2, 2, 3]))]
    elif pick < 0.75:
        name, kind, value = "publish_clock", "bool", rng.random() < 0.5
    elif pick < 0.97:
        name = rng.choice(["real_time_factor", "margin_warn", "transition_warn_distance"])
        setting = next(s for s in SETTINGS if s.name == name)
        low = 0.5 if name == "real_time_factor" else setting.low   # no slow motion: diagnostics stay frequent
        kind, value = "double", a_number(rng, low, setting.high)
    else:
        name, kind, value = rng.choice(["", "no_such.parameter", "dt", "conveyor.m_k"]), "double", 1.0
    if kind == "double" and rng.random() < 0.05:
        kind, value = "integer", 3                  # the wrong type
    value_message = {"double": lambda: ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value),
                     "integer": lambda: ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value),
                     "bool": lambda: ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value),
                     "double_array": lambda: ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                                            double_array_value=value)}[kind]()
    return Parameter(name=name, value=value_message)


class Fleet:
    """Two namespaced twins in one domain (one free-running, one paced and without /clock), one probe."""

    def __init__(self, dds, tmp_path):
        domain = dds.domain()
        newest = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        topics = {f"/{ns}/{topic}": kind for ns in ("fuzz_a", "fuzz_b") for topic, kind in
                  (("rotor_states", JointState), ("phase_difference", Float64), ("trough/accel", AccelStamped),
                   ("trough/imu", Imu))}
        self.probe = dds.probe(domain, topics=topics, qos=newest)     # and /diagnostics, reliable
        common = ["-p", "diagnostic_period:=0.1", "-p", "preset:=table1_7a_7e"]
        self.twins = [dds.twin(tmp_path, ["-p", "real_time_factor:=0.0", *common], domain=domain, namespace="/fuzz_a",
                               probe=self.probe),
                      dds.twin(tmp_path, ["-p", "real_time_factor:=1.0", "-p", "publish_clock:=false", *common],
                               domain=domain, namespace="/fuzz_b", probe=self.probe)]
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.publishers = {(twin.namespace, topic): self.probe.node.create_publisher(kind, f"{twin.namespace}/{topic}",
                                                                                     reliable)
                           for twin in self.twins for topic, kind in (("speed_setpoint", Float64),
                                                                      ("load_torque", Float64),
                                                                      ("load_torques", Float64MultiArray))}
        for twin in self.twins:
            twin.latest_status("simulation")
        self.probe.spin_until(lambda: all(p.get_subscription_count() for p in self.publishers.values()), 30.0,
                              "the twins' command subscriptions")

    def counts(self, twin) -> tuple[int, int]:
        status = twin.latest_status("simulation", newer_than=time.monotonic())
        return int(status["commands"]), int(status["rejected_commands"])

    def send_batch(self, twin, batch: list) -> None:
        start = time.monotonic()
        for i, (topic, message) in enumerate(batch):
            self.publishers[(twin.namespace, topic)].publish(message)
            while time.monotonic() - start < (i + 1) / COMMAND_RATE:
                self.probe.executor.spin_once(timeout_sec=0.0002)

    def wait_for_counts(self, twin, expected: tuple[int, int]) -> None:
        self.probe.spin_until(lambda: self.counts(twin) == expected, 60.0,
                              f"{twin.namespace} counting {expected} (has {self.counts(twin)})")


def check_diagnostics(probe, twin) -> int:
    """The twin's statuses came without long gaps and agree with themselves; returns how many arrays."""
    times, arrays = [], 0
    for received, array in probe.messages["/diagnostics"]:
        mine = {s.name: s for s in array.status if s.name.startswith(twin.node_name + ":")}
        if not mine:
            continue
        arrays += 1
        times.append(received)
        simulation = mine[f"{twin.node_name}: simulation"]
        halted = "halted until reset or a parameter change" in simulation.message
        assert (simulation.level == DiagnosticStatus.ERROR) == halted, simulation
        assert halted or simulation.message == "running" or "overruns" in simulation.message, simulation
        if simulation.level == DiagnosticStatus.OK:
            assert simulation.message == "running"
        synchronization = mine.get(f"{twin.node_name}: synchronization")
        if synchronization is not None:
            values = {kv.key: kv.value for kv in synchronization.values}
            assert values["state"] in STATES and synchronization.message, synchronization
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert max(gaps) < DIAGNOSTIC_GAP, max(gaps)
    return arrays


def test_two_twins_survive_fuzzed_commands_parameters_resets_and_signals_under_a_cpu_hog(dds, tmp_path):
    rng = random.Random(20240610)
    fleet = Fleet(dds, tmp_path)
    probe, (twin_a, twin_b) = fleet.probe, fleet.twins
    scratch = ConveyorSimulation(load_preset("table1_7a_7e"))
    omega_max = scratch.parameters.omega_max
    expected = {twin.namespace: list(fleet.counts(twin)) for twin in fleet.twins}
    parameter_results = []
    try:
        with Hog():
            for index in range(COMMANDS // BATCH):           # 1. commands: 80 % to the free-running twin
                twin = twin_b if index % 5 == 4 else twin_a
                batch = [a_command(rng, omega_max) for _ in range(BATCH)]
                for topic, message in batch:
                    expected[twin.namespace][0 if is_valid(scratch, topic, message) else 1] += 1
                fleet.send_batch(twin, batch)
                fleet.wait_for_counts(twin, tuple(expected[twin.namespace]))
            clients = {twin.namespace: probe.node.create_client(
                SetParametersAtomically, f"{twin.node_name}/set_parameters_atomically") for twin in fleet.twins}
            resets = {twin.namespace: probe.node.create_client(Trigger, f"{twin.namespace}/reset")
                      for twin in fleet.twins}
            probe.spin_until(lambda: all(c.service_is_ready() for c in [*clients.values(), *resets.values()]),
                             30.0, "the twins' services")
            for index in range(PARAMETER_SETS):               # 2. parameter sets of 1 to 4 parameters
                parameters = [a_parameter(rng) for _ in range(rng.randint(1, 4))]
                future = clients[fleet.twins[index % 2].namespace].call_async(
                    SetParametersAtomically.Request(parameters=parameters))
                probe.spin_until(future.done, 30.0, "a SetParametersAtomically reply")
                parameter_results.append((parameters, future.result().result))
            for index in range(RESETS):                       # 3. resets
                future = resets[fleet.twins[index % 2].namespace].call_async(Trigger.Request())
                probe.spin_until(future.done, 30.0, "a reset reply")
                assert future.result().success
            probe.spin_for(1.0)
            alive = [twin.process.process.poll() for twin in fleet.twins]
        probe.spin_for(1.0)
    finally:
        codes = (twin_b.process.stop(signal.SIGTERM), twin_a.stop(signal.SIGINT))
    assert alive == [None, None], "a twin crashed"
    assert [code for code, _ in codes] == [0, 0], [twin.process.log()[-3000:] for twin in fleet.twins]
    for twin in fleet.twins:
        log = twin.process.log()
        assert "Traceback" not in log, log[-5000:]
        commands, rejected = expected[twin.namespace]
        rejections = [line for line in log.splitlines() if "]: rejected " in line and "keeping the last good" in line]
        assert len(rejections) == rejected                     # each rejected command logged ...
        assert all("allowed" in line or "expected" in line for line in rejections)   # ... with its reason
        assert check_diagnostics(probe, twin) > 100
    refused = [(parameters, result) for parameters, result in parameter_results if not result.successful]
    assert len(parameter_results) == PARAMETER_SETS and 0 < len(refused) < PARAMETER_SETS
    for parameters, result in refused:    # every refusal names what it refuses (rclpy's type check: the types)
        assert any((p.name or "''") in result.reason for p in parameters) or \
            result.reason.startswith("Wrong parameter type, expected"), (parameters, result.reason)
    assert sum(expected[twin.namespace][1] for twin in fleet.twins) > COMMANDS // 3
    assert assert_all_finite(probe) > 1000
