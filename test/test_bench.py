"""The benchmarks' floors run: bench/bare_publisher.py (bench_node_cpu's baseline) publishes the twin's four
state messages over DDS. A floor that no longer starts makes its benchmark report nothing."""
from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from vibsync_ros.ros.testing.probe import stamp_seconds

REPO = Path(__file__).resolve().parents[1]
STATE_TOPICS = ("rotor_states", "phase_difference", "trough/accel", "trough/imu")


@pytest.mark.parametrize("pacing", ["timer", "thread"])
def test_the_bare_publisher_publishes_the_twins_four_state_messages(dds, pacing):
    domain = dds.domain()
    probe = dds.probe(domain)
    process = subprocess.Popen([sys.executable, "bench/bare_publisher.py", "--pacing", pacing], cwd=REPO,
                               env=dds.environment(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True)
    try:
        probe.spin_until(lambda: all(len(probe.messages[t]) >= 3 for t in STATE_TOPICS) or process.poll() is not None,
                         60.0, "three messages on each state topic")
        assert process.poll() is None, process.stdout.read()
        rotors, imu = probe.latest("rotor_states"), probe.latest("trough/imu")
        assert list(rotors.name) == ["vibrator_1", "vibrator_2"]
        assert imu.linear_acceleration.z == pytest.approx(9.80665)      # at rest: the specific force is -g
        stamps = [stamp_seconds(m) for _, m in probe.messages["rotor_states"]]
        assert stamps == sorted(stamps) and stamps[-1] > stamps[0]
    finally:
        process.send_signal(signal.SIGINT)
        code = process.wait(10.0)
        probe.close()
    assert code == 0
