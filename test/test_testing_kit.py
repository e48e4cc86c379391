"""The test kit (vibsync_ros.testing, docs/testing.md): its pytest plugin loads without ROS and is found by a
pytest run in any folder, domains follow the user's ROS_DOMAIN_ID or are leased without collisions, and the
fixtures drive the real twin and monitor over DDS; a twin that fails fails the test with its log."""
from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import pytest

from vibsync_ros.ros.testing.domains import lease_domain, parse_range
from vibsync_ros.ros.testing.processes import RosProcess
from vibsync_ros.ros.testing.values import ros_argument, typed
from vibsync_ros.testing import wait_until

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "test_my_monitor.py"
DOCS = REPO / "docs" / "testing.md"
SHORT_SCENARIO = """\
preset: table1_7a_7e
duration: 2.0
setpoint:
  - {type: step, t: 0.0, omega_s: 100.0}
loads:
  delta_m_load:
    - {type: step, t: 0.5, value: 0.1}
"""
ROS_PACKAGES = ("rclpy", "std_msgs", "sensor_msgs", "diagnostic_msgs", "rcl_interfaces", "std_srvs")


def run_pytest_in(folder: Path, *arguments: str, timeout: float = 600.0) -> subprocess.CompletedProcess:
    """This environment's pytest, run in ``folder`` as a user would run it there (no -p option for the plugin)."""
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *arguments], cwd=folder,
                          capture_output=True, text=True, timeout=timeout)


def test_the_plugin_and_the_kit_load_without_ros():
    code = ("import sys, vibsync_ros.testing, vibsync_ros.testing.plugin; "
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {ROS_PACKAGES!r}))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert result.stdout.strip() == "[]"


def test_pytest_in_an_empty_folder_finds_the_fixtures(tmp_path):
    result = run_pytest_in(tmp_path, "--fixtures", timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "fixtures defined from vibsync_ros.testing.plugin" in result.stdout
    for fixture in ("conveyor_twin", "sync_monitor", "ros_domain_id"):
        assert f"\n{fixture} -- " in result.stdout, result.stdout
    assert "--vibsync-domains" in run_pytest_in(tmp_path, "--help", timeout=120).stdout


def test_the_users_ros_domain_id_is_honoured(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    with lease_domain("150-152") as lease:
        assert (lease.domain_id, lease.leased) == (42, False)
    monkeypatch.setenv("ROS_DOMAIN_ID", "300")
    with pytest.raises(ValueError, match="ROS_DOMAIN_ID = 300: allowed"):
        lease_domain()


def test_leased_domains_never_collide_across_processes(monkeypatch, tmp_path):
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    monkeypatch.setenv("VIBSYNC_TEST_LOCK_DIR", str(tmp_path))
    other = [sys.executable, "-c", "from vibsync_ros.ros.testing.domains import lease_domain; "
             "print(lease_domain('150-152').domain_id)"]
    leases = [lease_domain("150-152") for _ in range(3)]
    assert sorted(lease.domain_id for lease in leases) == [150, 151, 152]
    with pytest.raises(RuntimeError, match="every ROS_DOMAIN_ID in 150-152 is held"):
        lease_domain("150-152")
    refused = subprocess.run(other, capture_output=True, text=True, timeout=60)
    assert refused.returncode != 0 and "is held by another test process" in refused.stderr
    leases[1].release()
    freed = subprocess.run(other, capture_output=True, text=True, timeout=60, check=True)
    assert int(freed.stdout) == leases[1].domain_id
    for lease in leases:
        lease.release()


def test_a_domain_range_is_checked():
    assert parse_range("7") == range(7, 8) and parse_range("120-150") == range(120, 151)
    for text in ("1-", "a-b", "5-3", "0-300"):
        with pytest.raises(ValueError, match="domain range"):
            parse_range(text)


def test_diagnostic_values_are_typed():
    assert [typed(t) for t in ("none", "true", "false", "12", "-3", "1.5e-3", "desired", "nan")] == \
        [None, True, False, 12, -3, 1.5e-3, "desired", "nan"]
    assert ros_argument("initial_rotor_angles", [0.0, math.pi])[1].startswith("initial_rotor_angles:=[0.0, 3.14")
    assert ros_argument("rerun", "off") == ["-p", "rerun:='off'"]   # a text: unquoted, YAML reads off as false
    assert ros_argument("loads.delta_m_load", 0.02) == ["-p", "loads.delta_m_load:=0.02"]


def ros_kit():
    """vibsync_ros.testing with ROS: the test is skipped where rclpy is not installed."""
    pytest.importorskip("rclpy")
    import vibsync_ros.testing as kit
    return kit


def test_an_unknown_parameter_is_refused_before_anything_starts(tmp_path, monkeypatch):
    Bench = ros_kit().Bench
    monkeypatch.setenv("VIBSYNC_TEST_LOCK_DIR", str(tmp_path))
    with Bench(domain_id=0, log_dir=tmp_path) as bench:
        with pytest.raises(ValueError, match="not a parameter of conveyor_twin: loads.delta_m_lod"):
            bench.conveyor_twin(params={"loads.delta_m_lod": 0.02})
        assert bench.processes == []


@pytest.mark.slow
def test_the_handle_drives_the_real_twin(tmp_path):
    """Every command of the handle reaches the twin, as its own synchronization status reports."""
    kit = ros_kit()
    from std_msgs.msg import Float64
    with kit.Bench(log_dir=tmp_path) as bench:
        twin = bench.conveyor_twin(preset="table1_7a_7e", namespace="kit", real_time_factor=4.0,
                                   params={"diagnostic_period": 0.2})
        assert twin.node_name == "/kit/conveyor_twin" and "running" in twin.log
        recorder = kit.Probe(bench.domain_id, topics={twin.topic("phase_difference"): Float64}, name="recorder")
        try:
            wait_until(lambda: recorder.latest("/kit/phase_difference"), 30, "phase_difference")
        finally:
            recorder.close()

        def says(key, expected):
            return lambda values: values[key] == (pytest.approx(expected) if isinstance(expected, float) else expected)
        twin.set_speed(hz=25.0)
        twin.wait_for_status(says("setpoint_rad_s", 2 * math.pi * 25 / 2), 30, "setpoint 25 Hz")
        twin.set_speed(rad_s=70)
        twin.wait_for_status(says("setpoint_rad_s", 70.0), 30, "setpoint 70 rad/s")
        twin.set_loads(delta_m_load=0.1)
        twin.wait_for_status(says("delta_m_load_nm", 0.1), 30, "dM = 0.1 N m")
        twin.set_loads(loads=(0.3, 0.1))
        twin.wait_for_status(says("delta_m_load_nm", 0.2), 30, "dM = 0.2 N m")
        twin.set_parameters({"loads.delta_m_load": 0})   # an int for a double parameter
        twin.wait_for_status(says("delta_m_load_nm", 0.0), 30, "dM = 0")
        twin.trip(2)
        twin.wait_for_status(says("active_faults", "motor_supply[2] = false"), 30, "rotor 2 tripped")
        twin.restore(2)
        twin.wait_for_status(says("active_faults", None), 30, "rotor 2 restored")
        with pytest.raises(AssertionError, match="refused loads.delta_m_load: .*out of range"):
            twin.set_parameters({"loads.delta_m_load": 5000.0})
        before = twin.diagnostics()["sim_time_s"]
        after = twin.reset()
        assert (after["state"], after["omega_rad_s"] < 5.0, before > 2.0) == ("starting", True, True)
        assert twin.diagnostics()["sim_time_s"] < before
        state = twin.wait_for_state("desired", timeout=60)
        assert state["slip_count"] == 0 and isinstance(state["omega_rad_s"], float)
        (tmp_path / "short.yaml").write_text(SHORT_SCENARIO)
        assert "scenario 'short' done at t = 2 s" in twin.play(tmp_path / "short.yaml")
        assert (twin.diagnostics()["setpoint_rad_s"], twin.diagnostics()["delta_m_load_nm"]) == (100.0, 0.1)


@pytest.mark.slow
def test_a_twin_that_dies_fails_the_test_with_its_log(tmp_path):
    (tmp_path / "test_dies.py").write_text(textwrap.dedent("""\
        import signal

        def test_twin_is_killed(conveyor_twin):
            twin = conveyor_twin(real_time_factor=2.0)
            twin.process.process.send_signal(signal.SIGKILL)
            twin.process.process.wait()
        """))
    result = run_pytest_in(tmp_path, "-q")
    assert result.returncode == 1, result.stdout + result.stderr
    assert "1 passed" in result.stdout and "1 error" in result.stdout
    assert "conveyor_twin" in result.stdout and "exited with code -9" in result.stdout
    assert "--- last lines of" in result.stdout and "running" in result.stdout


@pytest.mark.slow
def test_the_example_passes_in_an_empty_folder(tmp_path):
    """examples/test_my_monitor.py, copied into an empty folder, passes against the installed package."""
    shutil.copy(EXAMPLE, tmp_path)
    result = run_pytest_in(tmp_path, "-q", "-s", os.fspath(EXAMPLE.name))
    assert result.returncode == 0, result.stdout[-6000:] + result.stderr[-3000:]
    assert "1 passed" in result.stdout


def test_the_docs_show_the_example_as_it_is():
    """docs/testing.md's first test is examples/test_my_monitor.py (its comments and print aside)."""
    shown = re.search(r"## A first test.*?```python\n(.*?)```", DOCS.read_text(), re.S).group(1)
    example = [line.split("  #")[0].rstrip() for line in EXAMPLE.read_text().splitlines()]
    missing = [line for line in shown.splitlines() if line.strip() and line.split("  #")[0].rstrip() not in example]
    assert missing == []


def test_wait_for_state_sees_a_state_held_between_two_looks():
    """The newest status at the call counts; after it every status does, not only the newest at each look."""
    ros_kit()
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    from vibsync_ros.ros.testing.bench import NodeHandle

    name = "/line1/conveyor_twin: synchronization"

    def record(when, state):
        return when, when / 10, DiagnosticStatus(name=name, values=[KeyValue(key="state", value=state)])
    records = [record(1.0, "starting"), record(2.0, "desired")]

    class Process:
        """Running; two statuses arrive between the call and its first look."""
        arrivals = [record(3.0, "unsynchronized"), record(4.0, "undesired")]

        @property
        def running(self):
            records.extend(self.arrivals)
            self.arrivals = []
            return True

        def tail(self):
            return ""
    probe = types.SimpleNamespace(statuses_by_name={name: records},
                                  newest_status=lambda _, since: records[-1][1:])
    bench = types.SimpleNamespace(probe=probe)
    handle = NodeHandle(bench, Process(), "/line1", "conveyor_twin")
    with pytest.raises(AssertionError, match="to say state 'starting'.*\n.*last: 'undesired'"):
        handle.wait_for_state("starting", timeout=0.0)   # only before the newest at the call: not seen
    del records[2:]
    Process.arrivals = [record(3.0, "unsynchronized"), record(4.0, "undesired")]
    handle = NodeHandle(bench, Process(), "/line1", "conveyor_twin")
    assert handle.wait_for_state("unsynchronized", timeout=0.0)["stamp"] == 0.3
    assert handle.wait_for_state("undesired", timeout=0.0)["stamp"] == 0.4


FAKE_NODE = '''\
import signal, sys, time
print("Traceback (most recent call last):" if "traceback" in sys.argv else "running", flush=True)
if "stubborn" in sys.argv:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    print("ignoring SIGINT", flush=True)
try:
    time.sleep(60)
except KeyboardInterrupt:
    sys.exit(0)
'''


@pytest.mark.parametrize("argument, problem", [("plain", ""), ("traceback", "printed a traceback"),
                                               ("stubborn", "did not end within 0.5 s of SIGINT (killed)")])
def test_the_teardown_reports_a_traceback_or_a_node_that_will_not_stop(tmp_path, argument, problem):
    (tmp_path / "fake_node.py").write_text(FAKE_NODE)
    node = RosProcess("fake_node_without_script", "fake_node", domain_id=0, log_dir=tmp_path, args=[argument])
    wait_until(lambda: "running" in node.log() or "Traceback" in node.log(), 30, "the fake node's start")
    if argument == "stubborn":
        wait_until(lambda: "ignoring SIGINT" in node.log(), 30, "the fake node to ignore SIGINT")
    node.stop(timeout=0.5 if argument == "stubborn" else 10.0)
    found = node.problem()
    assert (problem in found if problem else found == ""), found
    if problem:
        assert "--- last lines of" in found
