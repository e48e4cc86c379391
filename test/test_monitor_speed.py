"""The monitor's faster per-sample work (issue 19 §6, issue 22 row 3) gives the same answers, and the right states
from a 2 kHz IMU with noise, quantization and dropouts; sync_monitor keeps up with such an IMU over DDS.

The CPU figures themselves are bench/bench_monitor_cpu.py's (ratios in one run, never timed assertions here).
"""
from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest

from vibsync_ros.model.vibration_monitor import VibrationMonitor, periodogram
from vibsync_ros.sim_cli import main as vibsync_sim

mcap_reader = pytest.importorskip("mcap.reader")
mcap_ros2_decoder = pytest.importorskip("mcap_ros2.decoder")

SCENARIO = """\
description: "row 5b: desired at 50 Hz, then undesired at 133 rad/s; a 2 kHz IMU with a real sensor's errors"
preset: table1_5b_7c
duration: 30.0
dt: 0.0005
decimation: 20
point_p: [0.1, 0.4, 0.1]
initial: {phi1: 0.0, phi2: 3.14159}
overrides:
  imu: {rate: 2000.0, accel_noise_density: 0.02, gyro_noise_density: 0.002, accel_bias: [0.2, -0.1, 0.05],
        accel_range: 156.9, accel_resolution: 0.0048, gyro_resolution: 0.00027, dropout_probability: 0.05,
        seed: 19}
setpoint:
  - {type: step, t: 0.0, frequency_hz: 50.0}
  - {type: ramp, t0: 8.0, t1: 14.0, omega_s: 133.0}
loads:
  delta_m_load:
    - {type: step, t: 0.0, value: 0.02}
"""
"""A ±16 g 16-bit accelerometer (LSB 4.8 mm/s^2) at 20 mm/s^2/sqrt(Hz) (0.63 m/s^2 RMS at 2 kHz, 20 % of the
along-trough amplitude), a gyroscope of 0.27 mrad/s LSB, 5 % of the samples lost."""
TWIN_STATES = ["starting", "desired", "unsynchronized", "undesired"]
AGREEMENT = 0.95
SWITCH_MARGIN = 2.0
"""[s] around each change of the twin's state left out of the comparison (as test_sync_monitor.py)."""


def test_the_compiled_periodogram_is_the_direct_sum():
    rng = np.random.default_rng(4)
    tau = np.sort(rng.uniform(-1.0, 0.0, 1500))
    channels = rng.normal(size=(1500, 3))
    grid = np.arange(0.5, 33.0 + 0.125, 0.25)
    direct = np.sum(np.abs(np.exp(-2j * math.pi * np.outer(grid, tau)) @ channels) ** 2, axis=1)
    compiled = periodogram(tau, channels, 0.5, 0.25, len(grid))
    assert np.allclose(compiled, direct, rtol=1e-10, atol=1e-9 * direct.max())


def test_the_cdr_reader_reads_what_rclpy_reads():
    pytest.importorskip("rclpy")
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu

    from vibsync_ros.ros.sync_monitor import read_imu

    for frame_id in ("", "a", "imu", "trough_imu", "abcdefgh", "x" * 13):
        message = Imu()
        message.header.frame_id, message.header.stamp.sec, message.header.stamp.nanosec = frame_id, 17, 999_999_999
        a, w = message.linear_acceleration, message.angular_velocity
        a.x, a.y, a.z, w.x, w.y, w.z = 1.25, -2.5, 9.80665, 0.125, -1e-3, 3e2
        assert read_imu(serialize_message(message)) == (17, 999_999_999, frame_id, (1.25, -2.5, 9.80665),
                                                        (0.125, -1e-3, 3e2))


@pytest.fixture(scope="module")
def noisy_recording(tmp_path_factory):
    folder = tmp_path_factory.mktemp("noisy_2khz")
    (folder / "scenario.yaml").write_text(SCENARIO)
    assert vibsync_sim([str(folder / "scenario.yaml"), "--mcap", str(folder / "run.mcap"), "--csv",
                        str(folder / "run.csv"), "--quiet"]) == 0
    return folder


def imu_samples(path):
    with open(path, "rb") as handle:
        reader = mcap_reader.make_reader(handle, decoder_factories=[mcap_ros2_decoder.DecoderFactory()])
        for _, _, _, imu in reader.iter_decoded_messages(topics=["/trough/imu"]):
            a, w, stamp = imu.linear_acceleration, imu.angular_velocity, imu.header.stamp
            yield stamp.sec + 1e-9 * stamp.nanosec, (a.x, a.y, a.z), (w.x, w.y, w.z)


@pytest.mark.slow   # 30 s: the recording, then 57,000 samples
def test_the_monitor_reports_the_twins_states_from_a_noisy_2khz_imu(noisy_recording):
    """The monitor (sensor_position = point_p) on the 2 kHz readings: the twin's state sequence, and its state at
    least AGREEMENT of the time outside SWITCH_MARGIN around the twin's changes."""
    import csv

    with open(noisy_recording / "run.csv") as handle:
        lines = (line for line in handle if not line.startswith("#"))           # the provenance line
        rows = [(float(r["t"]), r["state"]) for r in csv.DictReader(lines)]
    twin_t, twin_state = np.array([t for t, _ in rows]), [s for _, s in rows]
    changes = [t for (t, s), (_, before) in zip(rows[1:], rows[:-1]) if s != before]
    monitor = VibrationMonitor()
    from vibsync_ros.model.vibration_monitor import MonitorSettings

    monitor.set_settings(MonitorSettings(sensor_position=(0.1, 0.4, 0.1)))
    seen, received = [], 0
    for t, force, rate in imu_samples(noisy_recording / "run.mcap"):
        received += monitor.add(t, force, rate)
        if not seen or seen[-1][0] != monitor.status.t:
            seen.append((monitor.status.t, monitor.status.state, monitor.status.sample_rate))
    assert received == pytest.approx(0.95 * 30 * 2000, rel=0.01)              # the dropouts are gone
    assert seen[-1][2] == pytest.approx(2000.0)                                 # the sensor's rate, seen
    sequence = [state for i, (_, state, _) in enumerate(seen) if i == 0 or state != seen[i - 1][1]]
    assert sequence == TWIN_STATES
    compared = [(t, state) for t, state, _ in seen if t > 1.0 and all(abs(t - c) > SWITCH_MARGIN for c in changes)]
    agree = [state == twin_state[int(np.searchsorted(twin_t, t, side="right")) - 1] for t, state in compared]
    assert np.mean(agree) >= AGREEMENT, (np.mean(agree), len(agree))


@pytest.mark.slow   # 40 s: 30 s of replay at the recorded pace
def test_sync_monitor_keeps_up_with_a_2khz_imu_over_dds(dds, noisy_recording):
    """vibsync-replay at the recorded pace (1900 messages a second) to the real sync_monitor: its status reports
    the sensor's 2 kHz, nearly every sample received, and the twin's final state."""
    pytest.importorskip("rclpy")
    from diagnostic_msgs.msg import DiagnosticArray

    from vibsync_ros.ros.testing.processes import executable

    domain = dds.domain()
    probe = dds.probe(domain, topics={"/diagnostics": DiagnosticArray})
    monitor = dds.process("sync_monitor", "vibsync_ros.ros.sync_monitor",
                          ["-p", "qos_overrides./trough/imu.subscription.reliability:=reliable",
                           "-p", "sensor_position:=[0.1,0.4,0.1]"], domain, noisy_recording)
    replay = subprocess.Popen(executable("vibsync-replay", "vibsync_ros.ros.replay")
                              + [str(noisy_recording / "run.mcap"), "--topics", "/trough/imu", "--wait-for",
                                 "/trough/imu"], env=dds.environment(domain), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    try:
        probe.spin_until(lambda: replay.poll() is not None, 120.0, "the end of the replay")
        assert replay.returncode == 0, replay.stdout.read()
        probe.spin_until(lambda: [s for s in probe.statuses("/sync_monitor: synchronization")
                                  if float(s.get("sensor_time_s", "0").replace("none", "0")) > 29.0], 30.0,
                         "the monitor's status at the end")
    finally:
        if replay.poll() is None:
            replay.kill()
        code, _ = monitor.stop()
        probe.close()
    assert code == 0, monitor.log()[-2000:]
    last = probe.statuses("/sync_monitor: synchronization")[-1]
    assert last["state"] == "undesired"
    assert float(last["sample_rate_hz"]) == pytest.approx(2000.0)
    assert float(last["received_rate_hz"]) > 0.9 * 1900                         # 5 % dropped at the sensor
    assert last["held"] == "false"
