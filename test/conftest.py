"""What the suite's DDS tests share, as fixtures: the real executables of this source tree as subprocesses on
domains of their own, and in-process probe nodes on the same domain.

- ``dds`` (session): ``domain()``, ``environment(domain)``, ``process(...)``, ``probe(...)``, ``twin(...)``; what
  a test leaves running is stopped at the end of the session.
- ``twin_in_process``: a ConveyorTwin node in this process and the builds of its analysis tables.
- ``without_relocks``: a list of state changes without the excursions that come back.

Every subprocess runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and ROS_PYTHON_CHECK_FIELDS=1, and so does
this process (set here, before a test module imports a message type), and with SIGINT delivered even where the
suite was started with it ignored. Loading this file imports no ROS: the
fixtures do, at first use. Tests that drive the twin as a plant engineer would use the installed kit's fixtures
(``conveyor_twin``, ``sync_monitor``: docs/testing.md) instead.
"""
from __future__ import annotations

import itertools
import math
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from vibsync_ros.ros.testing import processes
from vibsync_ros.ros.testing.domains import lease_domain, user_domain_id
from vibsync_ros.testing import wait_until

os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_PYTHON_CHECK_FIELDS="1")
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    # Started as a background job (a CI runner's non-interactive shell), this process ignores SIGINT and its
    # children would inherit that; the tests that stop a child with Ctrl-C need it delivered. A child of a
    # process with a handler starts with the default disposition.
    signal.signal(signal.SIGINT, signal.default_int_handler)
REPO = Path(__file__).resolve().parents[1]
DOMAINS_PER_PROCESS = 8
"""Domains a test process leases at its first ``dds.domain()`` and holds until it ends; the calls take them in
turn, so a domain is used again only after seven others (its last twin has long stopped)."""


class RosProcess(processes.RosProcess):
    """The kit's RosProcess, run from the repository; ``stop`` sends a signal and returns (exit code, seconds)."""

    def __init__(self, name: str, module: str, ros_args: list[str], domain_id: int, log_dir: Path,
                 args: list[str] = (), name_suffix: str = ""):
        super().__init__(name, module, ros_args, domain_id, log_dir, args=args, name_suffix=name_suffix, cwd=REPO)


def twin_topics() -> dict:
    """The topics a probe records by default: the twin's state topics and /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import AccelStamped
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import Float64

    return {"rotor_states": JointState, "phase_difference": Float64, "trough/accel": AccelStamped,
            "trough/imu": Imu, "/diagnostics": DiagnosticArray}


class Probe:
    """The kit's Probe (vibsync_ros.ros.testing.probe; its attributes are this one's), spun by the test
    (``spin_until``, ``spin_for``, or its ``executor``): by default on ``twin_topics()``, always on /rosout, on
    /clock when ``clock``; its command publishers made at once, so they are discovered together with the node."""

    def __init__(self, domain_id: int, name: str = "probe", topics=None, clock: bool = False, qos=None):
        """``qos``: of the topic and /clock subscriptions (default reliable, depth 1000: every sample; a
        best-effort depth-1 one sees the newest sample only, however fast the twin publishes)."""
        from rcl_interfaces.msg import Log
        from rclpy.qos import QoSProfile
        from rosgraph_msgs.msg import Clock

        from vibsync_ros.ros.testing import probe

        topics = dict(topics or twin_topics())
        if clock:
            topics["/clock"] = Clock
        self.kit = probe.Probe(domain_id, topics, name, qos, spin=False)
        self.closed = False
        self.node.create_subscription(Log, "/rosout", self._recorder("/rosout"), QoSProfile(depth=1000))
        for topic in ("speed_setpoint", "load_torque", "load_torques"):
            self.command_publisher(topic)

    def __getattr__(self, name: str):
        return getattr(self.kit, name)

    def spin_until(self, predicate, timeout: float, what: str = "condition"):
        """Spin until ``predicate()`` is truthy (returns its value) or fail after ``timeout`` wall seconds."""
        return self.wait(predicate, timeout, what)

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` wall seconds (what arrives meanwhile is recorded)."""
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
        from std_srvs.srv import Trigger

        return self.call(Trigger, "reset", Trigger.Request())

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.kit.close()


class Twin:
    """A running conveyor_twin subprocess (namespace ``namespace``) and a probe on the same domain."""

    def __init__(self, process: RosProcess, probe: Probe, namespace: str = ""):
        self.process, self.probe, self.namespace = process, probe, namespace
        self.domain = probe.domain_id
        self.node_name = f"{namespace}/conveyor_twin"
        self.prefix = f"{namespace}/" if namespace else ""

    def topic(self, name: str) -> str:
        return self.prefix + name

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


class Dds:
    """The ``dds`` fixture: domains, subprocesses, probes and twins for the DDS tests."""

    def __init__(self):
        self._leases: list = []
        self._turn = itertools.count()
        self._started: list = []   # every RosProcess and Probe made, stopped at the end of the session

    def domain(self) -> int:
        """The test kit's rule (docs/testing.md, "Domains"): the user's ROS_DOMAIN_ID when set, else one of
        DOMAINS_PER_PROCESS domains leased (locked) for this process, in turn: parallel test processes never
        share one."""
        user = user_domain_id()
        if user is not None:
            return user
        if not self._leases:
            self._leases.extend(lease_domain() for _ in range(DOMAINS_PER_PROCESS))
        return self._leases[next(self._turn) % len(self._leases)].domain_id

    @staticmethod
    def environment(domain_id: int) -> dict:
        """The kit's environment of a subprocess on ``domain_id`` (loopback only, message fields checked), with
        this source tree first on PYTHONPATH."""
        env = processes.ros_environment(domain_id)
        env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in [env.get("PYTHONPATH")] if p])
        return env

    def process(self, name: str, module: str, ros_args: list[str], domain_id: int, log_dir: Path,
                args: list[str] = (), name_suffix: str = "") -> RosProcess:
        """Start executable ``name`` (``python -m module`` where it is not installed) from the repository."""
        started = RosProcess(name, module, ros_args, domain_id, log_dir, args=args, name_suffix=name_suffix)
        self._started.append(started)
        return started

    def probe(self, domain_id: int, name: str = "probe", topics=None, clock: bool = False, qos=None) -> Probe:
        """A probe node on ``domain_id`` (Probe); the test closes it, or the session's end does."""
        made = Probe(domain_id, name, topics, clock, qos)
        self._started.append(made)
        return made

    def twin(self, log_dir: Path, ros_args=(), clock: bool = False, domain: int | None = None,
             namespace: str = "", probe: Probe | None = None) -> Twin:
        """conveyor_twin (rerun off, in ``namespace``) on ``domain`` (default: a new one) with a probe on its
        topics (or ``probe``)."""
        domain = self.domain() if domain is None else domain
        prefix = f"{namespace}/" if namespace else ""
        probe = probe or self.probe(domain, clock=clock, topics={
            (topic if topic.startswith("/") else prefix + topic): kind for topic, kind in twin_topics().items()})
        remap = ["-r", f"__ns:={namespace}"] if namespace else []
        process = self.process("conveyor_twin", "vibsync_ros.ros.twin_node", ["-p", "rerun:=off", *remap, *ros_args],
                               domain, log_dir, name_suffix=namespace.replace("/", "_"))
        return Twin(process, probe, namespace)

    def close(self) -> None:
        for started in reversed(self._started):
            if isinstance(started, Probe):
                started.close()
            elif started.running:
                started.stop()
        for lease in self._leases:
            lease.release()


@pytest.fixture(scope="session")
def dds():
    """Dds: what the DDS tests start; whatever is still running when the session ends is stopped then."""
    pytest.importorskip("rclpy")
    kit = Dds()
    yield kit
    kit.close()


class InProcessTwin:
    """A ConveyorTwin ``node`` in this process and ``builds``: the names of the threads that built its analysis
    tables, one entry per build (each call of analysis.general_sync_moment_branches, the first step of
    estimator.analysis_tables); ``wanted_at_start``: the stepper's ``tables_wanted`` once the twin runs on the
    tables of its start (None, or its parameters after a first start, whose tables are built on the side)."""

    def __init__(self, node, builds: list):
        self.node, self.builds = node, builds
        self.wanted_at_start = node.stepper.tables_wanted

    def wait_for_a_build(self, count: int, timeout: float = 30.0) -> list:
        """The builds after the first ``count``, once there is one (AssertionError after ``timeout`` wall s)."""
        wait_until(lambda: len(self.builds) > count, timeout, "a build of analysis tables")
        return self.builds[count:]

    def served(self, timeout: float = 10.0) -> None:
        """Return once the stepping thread has applied everything queued before this call (a request of its own
        at the end of the inbox has run): what a change did not cause by then, it did not cause."""
        done = threading.Event()
        self.node.stepper.inbox.request(done.set)
        assert done.wait(timeout), f"the stepping thread did not serve its inbox within {timeout:g} s"


@pytest.fixture
def twin_in_process(monkeypatch, dds):
    """InProcessTwin: a ConveyorTwin on its own Context and domain, rerun off, destroyed at teardown."""
    import rclpy
    from rclpy.context import Context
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
    rclpy.init(context=context, domain_id=dds.domain())
    node = ConveyorTwin(context=context, parameter_overrides=[RclpyParameter("rerun", value="off")])
    try:
        stand_in = node.stepper.estimator.tables
        if node.stepper.tables_wanted is not None:   # a first start (empty numba cache): its tables come later
            wait_until(lambda: node.stepper.estimator.tables is not stand_in, 300.0, "the tables of a first start")
        yield InProcessTwin(node, builds)
    finally:
        node.close()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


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


@pytest.fixture(name="without_relocks")
def without_relocks_fixture():
    """The function ``without_relocks(changes, new_state)``."""
    return without_relocks
