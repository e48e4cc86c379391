"""Shared helpers of the DDS integration tests: start the real executables, probe them from a node.

Every twin runs as a subprocess with its own ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
and ROS_PYTHON_CHECK_FIELDS=1; the probe is an in-process node on its own Context in that domain.
"""
from __future__ import annotations

import contextlib
import itertools
import math
import os
import signal
import threading
import time
from collections import defaultdict
from pathlib import Path

import pytest

# The in-process probe lives by the same rules as the subprocesses (set before any message import).
os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_PYTHON_CHECK_FIELDS="1")
rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import AccelStamped  # noqa: E402
from rcl_interfaces.msg import Log, Parameter  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402
from std_msgs.msg import Float64, Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from vibsync_ros.ros.testing import processes  # noqa: E402
from vibsync_ros.ros.testing.domains import lease_domain, user_domain_id  # noqa: E402
from vibsync_ros.ros.testing.probe import assert_all_finite, double, stamp_seconds  # noqa: E402, F401
from vibsync_ros.ros.testing.processes import executable  # noqa: E402, F401
from vibsync_ros.testing import wait_until  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OK, WARN, ERROR = b"\x00", b"\x01", b"\x02"
DOMAINS_PER_PROCESS = 8
"""Domains a test process leases at its first unique_domain_id() and holds until it ends; the calls take them
in turn, so a domain is used again only after seven others (its last twin has long stopped)."""
_domains: list[int] = []
_leases: list = []
_turn = itertools.count()


def unique_domain_id() -> int:
    """The test kit's rule (docs/testing.md, "Domains"): the user's ROS_DOMAIN_ID when set, else one of
    DOMAINS_PER_PROCESS domains leased (locked) for this process, in turn: parallel test processes never
    share one."""
    user = user_domain_id()
    if user is not None:
        return user
    if not _domains:
        _leases.extend(lease_domain() for _ in range(DOMAINS_PER_PROCESS))
        _domains.extend(lease.domain_id for lease in _leases)
    return _domains[next(_turn) % len(_domains)]


def ros_environment(domain_id: int) -> dict:
    """The kit's environment of a subprocess on ``domain_id`` (loopback only, message fields checked), with this
    source tree first on PYTHONPATH."""
    env = processes.ros_environment(domain_id)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in [env.get("PYTHONPATH")] if p])
    return env


class RosProcess(processes.RosProcess):
    """The kit's RosProcess, run from the repository; ``stop`` sends a signal and returns (exit code, seconds)."""

    def __init__(self, name: str, module: str, ros_args: list[str], domain_id: int, log_dir: Path,
                 args: list[str] = (), name_suffix: str = ""):
        super().__init__(name, module, ros_args, domain_id, log_dir, args=args, name_suffix=name_suffix, cwd=REPO)


class Probe:
    """An in-process node (own Context) on ``domain_id`` that records the twin's topics and sends commands."""

    TOPICS = {"rotor_states": JointState, "phase_difference": Float64, "trough/accel": AccelStamped,
              "trough/imu": Imu, "/diagnostics": DiagnosticArray}

    def __init__(self, domain_id: int, name: str = "probe", topics=None, clock: bool = False, qos=None):
        """``qos``: of the topic and /clock subscriptions (default reliable, depth 1000: every sample; a
        best-effort depth-1 one sees the newest sample only, however fast the twin publishes)."""
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.messages = defaultdict(list)
        self.first_seen = {}
        self.start = time.monotonic()
        qos = qos or QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for topic, kind in (topics or self.TOPICS).items():
            self.node.create_subscription(kind, topic, self._recorder(topic), qos)
        if clock:
            self.node.create_subscription(Clock, "/clock", self._recorder("/clock"), qos)
        self.node.create_subscription(Log, "/rosout", self._recorder("/rosout"), QoSProfile(depth=1000))
        self.publishers = {
            "speed_setpoint": self.node.create_publisher(Float64, "speed_setpoint", 10),
            "load_torque": self.node.create_publisher(Float64, "load_torque", 10),
            "load_torques": self.node.create_publisher(Float64MultiArray, "load_torques", 10),
        }

    def _recorder(self, topic: str):
        def record(message):
            self.first_seen.setdefault(topic, time.monotonic() - self.start)
            self.messages[topic].append((time.monotonic(), message))
        return record

    def spin_until(self, predicate, timeout: float, what: str = "condition"):
        """Spin until ``predicate()`` is truthy (returns its value) or fail after ``timeout`` wall seconds
        (the kit's wait_until, with an executor callback between two looks)."""
        return wait_until(predicate, timeout, what, step=lambda: self.executor.spin_once(timeout_sec=0.05))

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def wait_for_subscribers(self, topic: str, timeout: float = 30.0) -> None:
        self.spin_until(lambda: self.publishers[topic].get_subscription_count() > 0, timeout,
                        f"a subscriber on {topic}")

    def publish(self, topic: str, value) -> None:
        message = Float64MultiArray(data=list(value)) if topic == "load_torques" else Float64(data=float(value))
        self.publishers[topic].publish(message)

    def latest(self, topic: str):
        return self.messages[topic][-1][1] if self.messages[topic] else None

    def statuses(self, name: str) -> list[dict]:
        """Every received DiagnosticStatus called ``name`` as a dict of its values plus level/message/stamp."""
        found = []
        for _, array in self.messages["/diagnostics"]:
            for status in array.status:
                if status.name == name:
                    values = {kv.key: kv.value for kv in status.values}
                    values.update(level=status.level, message=status.message,
                                  stamp=array.header.stamp.sec + 1e-9 * array.header.stamp.nanosec)
                    found.append(values)
        return found

    def rosout_containing(self, text: str) -> list[str]:
        return [m.msg for _, m in self.messages["/rosout"] if text in m.msg]

    def call(self, service_type, name: str, request, timeout: float = 30.0):
        client = self.node.create_client(service_type, name)
        self.spin_until(client.service_is_ready, timeout, f"service {name}")
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"the reply of {name}")
        return future.result()

    def set_parameters(self, *parameters: Parameter, node: str = "/conveyor_twin"):
        request = SetParameters.Request(parameters=list(parameters))
        return self.call(SetParameters, f"{node}/set_parameters", request).results

    def reset(self):
        return self.call(Trigger, "reset", Trigger.Request())

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class Twin:
    """A running conveyor_twin subprocess (namespace ``namespace``) and a probe on the same fresh domain."""

    def __init__(self, tmp_path, ros_args=(), clock=False, domain=None, namespace="", probe=None):
        self.namespace = namespace
        self.domain = unique_domain_id() if domain is None else domain
        self.node_name = f"{namespace}/conveyor_twin"
        prefix = f"{namespace}/" if namespace else ""
        self.probe = probe or Probe(self.domain, clock=clock, topics={
            (topic if topic.startswith("/") else prefix + topic): kind for topic, kind in Probe.TOPICS.items()})
        remap = ["-r", f"__ns:={namespace}"] if namespace else []
        self.process = RosProcess("conveyor_twin", "vibsync_ros.ros.twin_node", ["-p", "rerun:=off", *remap, *ros_args],
                                  self.domain, tmp_path, name_suffix=namespace.replace("/", "_"))
        self.topic = lambda name: prefix + name  # noqa: E731

    def stop(self, signum=signal.SIGINT):
        try:
            return self.process.stop(signum)
        finally:
            self.probe.close()

    def statuses(self, task: str) -> list[dict]:
        return self.probe.statuses(f"{self.node_name}: {task}")

    def wait_for_state(self, state: str, timeout: float = 120.0) -> dict:
        def reached():
            statuses = self.statuses("synchronization")
            return statuses and statuses[-1]["state"] == state and statuses[-1]
        return self.probe.spin_until(reached, timeout, f"synchronization state {state!r}\n{self.process.log()}")

    def latest_status(self, task: str, timeout: float = 60.0, newer_than: float = -math.inf) -> dict:
        """The newest status of ``task`` received after wall time ``newer_than`` (monotonic) [s]."""
        name = f"{self.node_name}: {task}"

        def received():
            for when, array in reversed(self.probe.messages["/diagnostics"]):
                if when <= newer_than:
                    return None
                for status in array.status:
                    if status.name == name:
                        return {kv.key: kv.value for kv in status.values} | {"level": status.level,
                                                                               "message": status.message}
            return None
        return self.probe.spin_until(received, timeout, f"a new status {name!r}\n{self.process.log()[-3000:]}")


@contextlib.contextmanager
def twin_in_process(monkeypatch):
    """A ConveyorTwin in this process (own Context and domain, rerun off) and the names of the threads that build
    its analysis tables, one entry per build (each call of analysis.general_sync_moment_branches, the first step
    of estimator.analysis_tables)."""
    from rclpy.parameter import Parameter as RclpyParameter

    from vibsync_ros.model import analysis
    from vibsync_ros.ros.twin_node import ConveyorTwin

    builds = []
    branches = analysis.general_sync_moment_branches

    def counted(*args, **kwargs):
        builds.append(threading.current_thread().name)
        return branches(*args, **kwargs)

    monkeypatch.setattr(analysis, "general_sync_moment_branches", counted)
    context = Context()
    rclpy.init(context=context, domain_id=unique_domain_id())
    node = ConveyorTwin(context=context, parameter_overrides=[RclpyParameter("rerun", value="off")])
    try:
        yield node, builds
    finally:
        node.close()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def wait_for_a_build(builds: list, count: int, timeout: float = 30.0) -> list:
    """The builds after the first ``count``, once there is one (AssertionError after ``timeout`` wall seconds)."""
    wait_until(lambda: len(builds) > count, timeout, "a build of analysis tables")
    return builds[count:]


def served(node, timeout: float = 10.0) -> None:
    """Return once the twin's stepping thread has applied everything queued before this call (a request of
    its own at the end of the inbox has run): what a change did not cause by then, it did not cause."""
    done = threading.Event()
    node.stepper.inbox.request(done.set)
    assert done.wait(timeout), f"the stepping thread did not serve its inbox within {timeout:g} s"


def without_relocks(changes: list, new_state) -> list:
    """``changes`` (``new_state(change)`` is the state each enters) without excursions that come back: a locked
    state left for unsynchronized, taken up again and left again (desired -> unsynchronized -> desired ->
    unsynchronized) is one departure, at the first. Below row 5b's x resonance the desired state is
    dynamically unstable (99.7-114 rad/s, stability.py): its growing oscillation may swing back into the
    band for a moment or not, depending on when the inputs reach the twin."""
    kept, locked, returned = [], None, False
    for change in changes:
        state = new_state(change)
        if returned and state == "unsynchronized":      # the departure after a return: dropped with it
            returned = False
            continue
        returned = bool(kept) and state == locked and new_state(kept[-1]) == "unsynchronized"
        if returned:
            continue
        if state != "unsynchronized":
            locked = state
        kept.append(change)
    return kept
