"""vibsync-status against the real twin over DDS (the twin in namespace /line1), and its formatting."""
from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

from vibsync_ros.ros import status_cli
from vibsync_ros.ros.testing.processes import executable

REPO = Path(__file__).resolve().parents[1]


def run_status(dds, domain: int, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(executable("vibsync-status", "vibsync_ros.ros.status_cli") + list(args), cwd=REPO,
                          env=dds.environment(domain), capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def twin(dds, tmp_path_factory):
    """A twin in real time under /line1; yields its domain once its diagnostics are out."""
    domain = dds.domain()
    process = dds.process("conveyor_twin", "vibsync_ros.ros.twin_node", ["-p", "rerun:=off", "-r", "__ns:=/line1"],
                          domain,
                          tmp_path_factory.mktemp("twin"))
    yield domain
    process.stop()


@pytest.mark.slow
def test_snapshot_of_a_twin_in_a_namespace(dds, twin):
    result = run_status(dds, twin, "--namespace", "/line1", "--timeout", "30")
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert out.startswith(f"/line1/conveyor_twin (ROS_DOMAIN_ID {twin}, namespace /line1")
    assert re.search(r"^/line1/conveyor_twin: synchronization \[(OK|WARN|ERROR)\] ", out, re.MULTILINE)
    assert re.search(r"^/line1/conveyor_twin: simulation \[(OK|WARN)\] ", out, re.MULTILINE)
    for key in ("state", "alpha_rad", "omega_rad_s", "m_sync_max_nm", "margin_nm", "sim_time_s",
                "real_time_factor_achieved"):
        assert re.search(rf"^  {key} +\S", out, re.MULTILINE), key
    assert "rotor_states:\n" in out and "  name: [vibrator_1, vibrator_2]" in out
    assert re.search(r"^phase_difference:\n  data: -?\d", out, re.MULTILINE)


@pytest.mark.slow
def test_echo_prints_count_messages(dds, twin):
    result = run_status(dds, twin, "-n", "line1", "--echo", "phase_difference", "--count", "3", "--timeout", "30")
    assert result.returncode == 0, result.stderr
    assert len(re.findall(r"^data: -?\d+\.\d+", result.stdout, re.MULTILINE)) == 3
    assert result.stdout.count("---\n") == 3


@pytest.mark.slow
def test_follow_prints_each_diagnostics_update(dds, twin):
    result = run_status(dds, twin, "--follow", "--count", "2", "--timeout", "30", "--ros-args", "-r", "__ns:=/line1")
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("conveyor_twin: synchronization [") == 2


@pytest.mark.slow
def test_another_namespace_gets_nothing_and_exits_1(dds, twin):
    """/diagnostics is global: the /line1 twin's statuses must not pass for those of /conveyor_twin."""
    start = time.monotonic()
    result = run_status(dds, twin, "--timeout", "3")
    assert result.returncode == 1
    assert (f"nothing on /diagnostics from the twin within 3 s (ROS_DOMAIN_ID {twin}, namespace /, twin "
            "/conveyor_twin)") in result.stderr
    assert time.monotonic() - start < 30.0


def test_help_and_bad_options_end_before_ros(capsys):
    """In-process: --help and bad options end in argparse, before rclpy.init."""
    with pytest.raises(SystemExit) as stop:
        status_cli.main(["vibsync-status", "--help"])
    assert stop.value.code == 0
    help_text = capsys.readouterr().out
    for text in ("--namespace", "--echo", "--follow", "--count", "--timeout", "rotor_states", "exit codes:"):
        assert text in help_text
    for argv, message in ((["--count", "2"], "--count 2: give a count >= 1 together with --echo or --follow"),
                          (["--echo", "no_topic"], "invalid choice: 'no_topic'"),
                          (["--timeout", "-1"], "-1 s is out of range"),
                          (["--ros-args", "--follow"], "put the options before --ros-args")):
        with pytest.raises(SystemExit) as stop:
            status_cli.main(["vibsync-status", *argv])
        assert stop.value.code == 2 and message in capsys.readouterr().err, argv
    assert not rclpy.ok()


def status(name: str, hardware_id: str) -> DiagnosticStatus:
    return DiagnosticStatus(name=name, hardware_id=hardware_id, level=DiagnosticStatus.WARN, message="starting",
                            values=[KeyValue(key="state", value="starting"), KeyValue(key="margin_nm", value="3.4")])


def test_twin_statuses_match_the_fully_qualified_name_as_a_word():
    array = DiagnosticArray(status=[status("conveyor_twin: synchronization", "vibsync_ros twin /conveyor_twin"),
                                    status("conveyor_twin: synchronization", "vibsync_ros twin /line1/conveyor_twin"),
                                    status("/line2/conveyor_twin: simulation", ""),
                                    status("/sync_monitor: synchronization", "imu /trough/imu (imu_link)")])
    assert [s.hardware_id for s in status_cli.twin_statuses(array, "/conveyor_twin")] == [
        "vibsync_ros twin /conveyor_twin"]
    assert [s.hardware_id for s in status_cli.twin_statuses(array, "/line1/conveyor_twin")] == [
        "vibsync_ros twin /line1/conveyor_twin"]
    assert [s.name for s in status_cli.twin_statuses(array, "/line2/conveyor_twin")] == [
        "/line2/conveyor_twin: simulation"]


def test_status_and_message_text():
    assert status_cli.status_text(status("conveyor_twin: synchronization", "")) == (
        "conveyor_twin: synchronization [WARN] starting\n  state      starting\n  margin_nm  3.4")
    message = JointState(name=["vibrator_1", "vibrator_2"], position=[0.5, -1.25], velocity=[157.0, 156.5])
    message.header.frame_id = ""
    assert status_cli.message_text(message) == (
        "header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: ''\nname: [vibrator_1, vibrator_2]\n"
        "position: [0.5, -1.25]\nvelocity: [157.0, 156.5]\neffort: []")
    array = DiagnosticArray(status=[status("a", "b")])
    assert "status:\n- level: 1\n  name: a\n  message: starting\n  hardware_id: b\n  values:\n  - key: state\n" \
           "    value: starting\n" in status_cli.message_text(array)


def test_readouts_are_rounded_and_keys_that_look_alike_are_explained():
    assert [status_cli.readout(v) for v in ("1.56516e-13", "156.981", "3.54321", "0.0123456", "464", "none",
                                            "desired", "-2.5e-11")] == [
        "0", "157.0", "3.543", "0.01235", "464", "none", "desired", "0"]
    text = status_cli.status_text(DiagnosticStatus(name="t: synchronization", message="desired", values=[
        KeyValue(key="m_sync_max_nm", value="3.54321"), KeyValue(key="c_factor", value="3.54321")]))
    assert "  m_sync_max_nm  3.543\n  c_factor       3.543  (M_sync,max / M_n (eq 4.4, Table 2): the value of " \
           "m_sync_max_nm where M_n = 1 N m)" in text
