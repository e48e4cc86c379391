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
from pathlib import Path

import pytest

# The in-process probe lives by the same rules as the subprocesses (set before any message import).
os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_PYTHON_CHECK_FIELDS="1")
rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import AccelStamped  # noqa: E402
from rcl_interfaces.msg import Log  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from vibsync_ros.ros.testing import probe, processes  # noqa: E402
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


class Probe(probe.Probe):
    """The kit's Probe, spun by the test (``spin_until``, ``spin_for``, or its executor): by default on the twin's
    state topics and /diagnostics, always on /rosout, on /clock when ``clock``."""

    TOPICS = {"rotor_states": JointState, "phase_difference": Float64, "trough/accel": AccelStamped,
              "trough/imu": Imu, "/diagnostics": DiagnosticArray}

    def __init__(self, domain_id: int, name: str = "probe", topics=None, clock: bool = False, qos=None):
        """``qos``: of the topic and /clock subscriptions (default reliable, depth 1000: every sample; a
        best-effort depth-1 one sees the newest sample only, however fast the twin publishes)."""
        topics = dict(topics or self.TOPICS)
        if clock:
            topics["/clock"] = Clock
        super().__init__(domain_id, topics, name, qos, spin=False)
        self.node.create_subscription(Log, "/rosout", self._recorder("/rosout"), QoSProfile(depth=1000))
        for topic in ("speed_setpoint", "load_torque", "load_torques"):   # discovered together with the node
            self.command_publisher(topic)

    def spin_until(self, predicate, timeout: float, what: str = "condition"):
        """Spin until ``predicate()`` is truthy (returns its value) or fail after ``timeout`` wall seconds."""
        return self.wait(predicate, timeout, what)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def statuses(self, name: str) -> list[dict]:
        """Every received DiagnosticStatus called ``name`` as a dict of its values plus level/message/stamp."""
        return [{kv.key: kv.value for kv in status.values} | {"level": status.level, "message": status.message,
                                                               "stamp": stamp}
                for _, stamp, status in self.statuses_by_name.get(name, [])]

    def rosout_containing(self, text: str) -> list[str]:
        return [m.msg for _, m in self.messages["/rosout"] if text in m.msg]

    def reset(self):
        return self.call(Trigger, "reset", Trigger.Request())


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
