"""``vibsync-replay`` (issue 19 §3): a recording over real DDS with its timing and /clock; ``sync_monitor`` reports
the same states on a replayed recording as on the samples themselves, and the states the twin had.

The recording is ``vibsync-sim --mcap`` of row 5b held at 50 Hz, then slowed to 133 rad/s, where the desired
state is dynamically unstable (below the x resonance): starting, desired, unsynchronized, undesired. The
monitors: the real ``sync_monitor`` on the replayed /trough/imu (reliable, so no sample is lost), and
model.vibration_monitor.VibrationMonitor in this process fed the recorded samples.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from diagnostic_msgs.msg import DiagnosticArray

from vibsync_ros.model.vibration_monitor import VibrationMonitor
from vibsync_ros.ros.testing.processes import executable
from vibsync_ros.sim_cli import main as vibsync_sim

mcap_reader = pytest.importorskip("mcap.reader")
mcap_ros2_decoder = pytest.importorskip("mcap_ros2.decoder")

SCENARIO = """\
description: "row 5b: desired at 50 Hz, then undesired at 133 rad/s (desired unstable below the x resonance)"
preset: table1_5b_7c
duration: 30.0
dt: 0.0005
decimation: 20
initial: {phi1: 0.0, phi2: 3.14159}
setpoint:
  - {type: step, t: 0.0, frequency_hz: 50.0}
  - {type: ramp, t0: 8.0, t1: 14.0, omega_s: 133.0}
loads:
  delta_m_load:
    - {type: step, t: 0.0, value: 0.02}
"""
TWIN_STATES = ["starting", "desired", "unsynchronized", "undesired"]
RATE = 5.0
"""Replay speed: 500 IMU messages per wall second, which sync_monitor keeps up with on a loaded machine."""
MONITOR = "sync_monitor"
STATUS = f"/{MONITOR}: synchronization"
DIAGNOSTIC_PERIOD = 1.0
"""[s] of sensor time between the monitor's statuses (its default diagnostic_period): the last is within it of the
end."""


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("replay")
    (folder / "scenario.yaml").write_text(SCENARIO)
    assert vibsync_sim([str(folder / "scenario.yaml"), "--mcap", str(folder / "run.mcap"), "--json",
                        str(folder / "run.json"), "--quiet"]) == 0
    return folder


def recorded_imu(path):
    with open(path, "rb") as handle:
        reader = mcap_reader.make_reader(handle, decoder_factories=[mcap_ros2_decoder.DecoderFactory()])
        for _, _, message, imu in reader.iter_decoded_messages(topics=["/trough/imu"]):
            a, w, stamp = imu.linear_acceleration, imu.angular_velocity, imu.header.stamp
            yield stamp.sec + 1e-9 * stamp.nanosec, (a.x, a.y, a.z), (w.x, w.y, w.z)   # as sync_monitor reads it


def changes(pairs):
    """[(time, state)] at each change of state in [(time, state), ...]."""
    found = []
    for t, state in pairs:
        if not found or found[-1][1] != state:
            found.append((t, state))
    return found


@pytest.mark.slow   # 40 s: a 30 s recording, replayed at 5x
def test_sync_monitor_reports_the_same_states_on_a_replay(dds, recording):
    twin = json.loads((recording / "run.json").read_text())
    assert [twin["state_changes"][0]["from"]] + [c["to"] for c in twin["state_changes"]] == TWIN_STATES
    offline, monitor = [], VibrationMonitor()
    for t, force, rate in recorded_imu(recording / "run.mcap"):
        monitor.add(t, force, rate)
        last_sample = t
        offline.append((round(monitor.status.t, 6), monitor.status.state))
    expected = changes(offline)
    assert [state for _, state in expected] == TWIN_STATES
    end = offline[-1][0]

    def clock_times():
        return [m.clock.sec + 1e-9 * m.clock.nanosec for _, m in probe.messages["/clock"]]

    domain = dds.domain()
    probe = dds.probe(domain, topics={"/diagnostics": DiagnosticArray}, clock=True)
    monitor_process = dds.process(MONITOR, "vibsync_ros.ros.sync_monitor",
                                  ["-p", "qos_overrides./trough/imu.subscription.reliability:=reliable"],
                                  domain, recording)
    # the probe sees the monitor's /diagnostics publisher before any sample goes out (else its first statuses,
    # starting and the first change, may go out before the two are matched)
    probe.spin_until(lambda: probe.node.count_publishers("/diagnostics") > 0, 60.0, "the monitor's /diagnostics")
    replay = subprocess.Popen(executable("vibsync-replay", "vibsync_ros.ros.replay")
                              + [str(recording / "run.mcap"), "--rate", str(RATE), "--topics", "/trough/imu",
                                 "--wait-for", "/trough/imu"], env=dds.environment(domain), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    try:
        probe.spin_until(lambda: replay.poll() is not None, 30.0 + 3 * 30.0 / RATE, "the end of the replay")
        probe.spin_until(lambda: any(float(s["sensor_time_s"]) > end - DIAGNOSTIC_PERIOD for s in probe.statuses(STATUS)
                                     if s.get("sensor_time_s", "none") != "none"),
                         30.0, "the monitor's status at the recording's end")
        assert replay.wait(30.0) == 0, replay.stdout.read()
        probe.spin_until(lambda: clock_times() and clock_times()[-1] > last_sample - 0.011, 10.0, "the last /clock")
    finally:
        if replay.poll() is None:
            replay.kill()
        code, _ = monitor_process.stop()
        probe.close()
    assert code == 0, monitor_process.log()[-2000:]
    replayed = changes((round(float(s["sensor_time_s"]), 6), s["state"]) for s in probe.statuses(STATUS)
                       if s.get("sensor_time_s", "none") != "none")
    assert replayed == expected, (replayed, expected)   # the same states, changing at the same sample
    clock = clock_times()
    assert clock and clock == sorted(clock) and clock[-1] == pytest.approx(last_sample, abs=0.011)   # /clock: at 100 Hz
    wall = probe.messages["/clock"][-1][0] - probe.messages["/clock"][0][0]
    assert wall > 0.8 * (clock[-1] - clock[0]) / RATE                           # the recording's timing, not faster


def test_bad_input_exits_2_naming_it(dds, recording, tmp_path):
    command = executable("vibsync-replay", "vibsync_ros.ros.replay")
    env = dds.environment(dds.domain())
    cases = (([str(recording / "run.mcap"), "--topics", "/no_such"], "no topic /no_such; it has /diagnostics"),
             ([str(tmp_path / "missing.mcap")], "cannot read it as MCAP"),
             ([str(recording / "run.mcap"), "--rate", "0"], "--rate 0: must be > 0"))
    for args, message in cases:
        result = subprocess.run(command + args, env=env, capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and message in result.stderr, result.stderr


def test_help_exits_0():
    result = subprocess.run([sys.executable, "-m", "vibsync_ros.ros.replay", "--help"], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0 and "--loop" in result.stdout and "/clock" in result.stdout


def test_loop_starts_over_until_ctrl_c(dds, recording):
    """--loop: /clock goes back to the start after the end (a positive event), and SIGINT ends it with 0."""
    import signal

    from rosgraph_msgs.msg import Clock

    domain = dds.domain()
    probe = dds.probe(domain, topics={"/clock": Clock})
    replay = subprocess.Popen(executable("vibsync-replay", "vibsync_ros.ros.replay")
                              + [str(recording / "run.mcap"), "--rate", "30", "--topics", "/trough/imu", "--loop"],
                              env=dds.environment(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        def went_back():
            times = [m.clock.sec + 1e-9 * m.clock.nanosec for _, m in probe.messages["/clock"]]
            return any(later < earlier - 20.0 for earlier, later in zip(times, times[1:]))

        probe.spin_until(went_back, 60.0, "/clock starting over")
        replay.send_signal(signal.SIGINT)
        assert replay.wait(20.0) == 0, replay.stdout.read()
    finally:
        if replay.poll() is None:
            replay.kill()
        probe.close()
