"""``vibsync-sim SCENARIO --mcap FILE`` (issue 19 §2): a ROS 2 MCAP file that mcap_ros2 decodes, with the twin's
topics and types, stamps on simulated time and the values of the CSV; its metadata as rosbag2's MCAP storage
reads it; its messages byte for byte those the twin publishes."""
from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from vibsync_ros import messages
from vibsync_ros.mcap_recording import complete_definition
from vibsync_ros.sim_cli import main as vibsync_sim

mcap_reader = pytest.importorskip("mcap.reader")
mcap_ros2_decoder = pytest.importorskip("mcap_ros2.decoder")

SCENARIO = """\
description: "recording test: 50 Hz, a ramp down, a load step"
preset: table1_5b_7c
duration: 3.0
dt: 0.0005
decimation: 20
overrides:
  imu: {IMU}
setpoint:
  - {type: step, t: 0.0, frequency_hz: 50.0}
  - {type: ramp, t0: 1.0, t1: 2.0, omega_s: 120.0}
loads:
  delta_m_load:
    - {type: step, t: 0.0, value: 0.02}
    - {type: step, t: 1.5, value: 0.05}
"""
IDEAL = "{}"
NOISY = "{rate: 2000.0, accel_noise_density: 0.02, accel_range: 40.0, accel_resolution: 0.01, " \
        "dropout_probability: 0.1, seed: 3}"


def record(folder: Path, imu: str) -> tuple[list[dict], dict]:
    """Run the scenario with --csv and --mcap: (CSV rows, {topic: [(log_time, publish_time, decoded)]})."""
    scenario = folder / "scenario.yaml"
    scenario.write_text(SCENARIO.replace("{IMU}", imu))
    assert vibsync_sim([str(scenario), "--csv", str(folder / "run.csv"), "--mcap", str(folder / "run.mcap"),
                        "--quiet"]) == 0
    with open(folder / "run.csv") as handle:
        rows = list(csv.DictReader(line for line in handle if not line.startswith("#")))  # the provenance line
    topics: dict[str, list] = {}
    with open(folder / "run.mcap", "rb") as handle:
        reader = mcap_reader.make_reader(handle, decoder_factories=[mcap_ros2_decoder.DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            topics.setdefault(channel.topic, []).append((message.log_time, message.publish_time, decoded))
    return rows, topics


@pytest.fixture(scope="module")
def ideal(tmp_path_factory):
    return record(tmp_path_factory.mktemp("ideal"), IDEAL)


def seconds(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_the_metadata_is_what_rosbag2_reads(ideal, tmp_path_factory):
    """Header profile 'ros2'; per channel message encoding 'cdr'; schemas named pkg/msg/Type, encoding 'ros2msg',
    holding the complete definition; a summary with statistics (what `ros2 bag info` prints from)."""
    path = next(tmp_path_factory.getbasetemp().glob("ideal*/run.mcap"))
    with open(path, "rb") as handle:
        reader = mcap_reader.make_reader(handle)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    found = {}
    for channel_id, channel in summary.channels.items():
        schema = summary.schemas[channel.schema_id]
        assert (channel.message_encoding, schema.encoding) == ("cdr", "ros2msg")
        assert schema.data.decode() == complete_definition(schema.name)
        found[channel.topic] = (schema.name, summary.statistics.channel_message_counts[channel_id])
    expected = {messages.topic_name("/", topic): type_name for topic, type_name in messages.TOPIC_TYPES.items()}
    assert {topic: type_name for topic, (type_name, _) in found.items()} == expected
    assert found["/rotor_states"][1] == 301 and found["/trough/imu"][1] == 301    # 3 s at 100 Hz and t = 0
    assert summary.statistics.message_count == sum(count for _, count in found.values())


def test_the_state_topics_hold_the_csv(ideal):
    rows, topics = ideal
    t = np.array([float(row["t"]) for row in rows])
    for topic in ("/rotor_states", "/phase_difference", "/trough/accel", "/trough/imu"):
        assert len(topics[topic]) == len(rows)
        log_times = np.array([log for log, _, _ in topics[topic]])
        assert np.array_equal(log_times, np.round(t * 1e9).astype(np.int64))
        assert all(log == publish for log, publish, _ in topics[topic])
    for row, (log_time, _, joints) in zip(rows, topics["/rotor_states"]):
        assert seconds(joints.header.stamp) == log_time
        assert list(joints.name) == ["vibrator_1", "vibrator_2"]
        assert [f"{v:.10g}" for v in joints.velocity] == [row["omega1"], row["omega2"]]
        assert [f"{v:.10g}" for v in joints.effort] == [row["m_el1"], row["m_el2"]]
        assert joints.position[0] == pytest.approx(messages.wrap_position(float(row["phi1"])), abs=1e-6)
    for row, (_, _, alpha) in zip(rows, topics["/phase_difference"]):
        assert f"{alpha.data:.10g}" == row["alpha"]


def test_the_inputs_and_diagnostics_follow_the_scenario(ideal):
    rows, topics = ideal
    setpoints = [(log, message.data) for log, _, message in topics["/speed_setpoint"]]
    assert setpoints[0] == (0, pytest.approx(2 * math.pi * 50 / 2))              # 50 Hz on a 4-pole motor
    assert setpoints[-1][1] == pytest.approx(120.0)
    index = {round(float(row["t"]) * 1e9): i for i, row in enumerate(rows)}
    by_time = {log: rows[i] for log, i in index.items()}
    for log, value in setpoints:   # applied from that sample on: the next row's setpoint
        assert f"{value:.10g}" == rows[index[log] + (log > 0)]["setpoint"]
    loads = [(log, list(message.data)) for log, _, message in topics["/load_torques"]]
    assert [log for log, _ in loads] == [0, 1_500_000_000]
    assert [round(a - b, 12) for _, (a, b) in loads] == [0.02, 0.05]
    diagnostics = topics["/diagnostics"]
    assert [log for log, _, _ in diagnostics][:1] == [0]
    for log, _, array in diagnostics:
        status = array.status[0]
        values = {kv.key: kv.value for kv in status.values}
        assert status.name == "/conveyor_twin: synchronization"
        assert values["state"] == by_time[log]["state"]
        assert status.level == {"desired": messages.OK, "starting": messages.WARN}.get(values["state"], status.level)


def test_a_noisy_2khz_imu_is_recorded_at_its_rate(tmp_path):
    rows, topics = record(tmp_path, NOISY)
    imu = topics["/trough/imu"]
    expected = 0.9 * 3.0 * 2000
    assert abs(len(imu) - expected) < 5 * math.sqrt(6001 * 0.1 * 0.9)     # 10 % dropouts, five binomial sigmas
    log_times = np.array([log for log, _, _ in imu])
    assert np.all(log_times % 500_000 == 0) and np.all(np.diff(log_times) > 0)    # on the 0.5 ms grid
    force = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                      for _, _, m in imu])
    assert np.abs(force).max() <= 40.0                                         # the full scale
    codes = force / 0.01
    assert np.abs(codes - np.rint(codes)).max() < 1e-6                         # whole LSBs
    sigma = 0.02 * math.sqrt(1000.0)
    assert imu[0][2].linear_acceleration_covariance[0] == pytest.approx(sigma ** 2 + 0.01 ** 2 / 12)
    assert len(topics["/rotor_states"]) == len(rows) == 301


def test_the_messages_are_the_twins(ideal):
    """The recorded CDR decodes with rclpy to the twin's own messages (ros/interface.py builders), field for field
    (the bytes differ only in CDR padding, which Fast-CDR leaves as it finds it)."""
    pytest.importorskip("rclpy")
    from geometry_msgs.msg import AccelStamped
    from mcap_ros2._dynamic import serialize_dynamic
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu, JointState

    from vibsync_ros.model.parameters import load_preset
    from vibsync_ros.model.simulation import ConveyorSimulation
    from vibsync_ros.ros import interface as ri

    simulation = ConveyorSimulation(load_preset("table1_5b_7c"), point_p=(0.0, 0.4, 0.1))
    simulation.set_speed_setpoint(100.0)
    simulation.step(1234)
    sample = simulation.sample()

    def decoded(type_name, cls, message):
        return deserialize_message(serialize_dynamic(type_name, complete_definition(type_name))[type_name](message),
                                   cls)

    time = ri.stamp(sample.t)
    assert decoded("sensor_msgs/msg/JointState", JointState, messages.rotor_states(sample)) == ri.rotor_states(
        sample, time)
    assert decoded("geometry_msgs/msg/AccelStamped", AccelStamped,
                   messages.trough_accel(sample, "trough")) == ri.trough_accel(sample, time, "trough")
    imu = messages.trough_imu(sample.t, sample.imu_specific_force, sample.imu_angular_velocity,
                              sample.imu_orientation, "trough_imu")
    assert decoded("sensor_msgs/msg/Imu", Imu, imu) == ri.trough_imu(sample, time, "trough_imu")


@pytest.mark.parametrize("type_name", sorted({*messages.TOPIC_TYPES.values(), messages.CLOCK_TYPE}))
def test_each_section_is_named_as_its_fields_write_the_type(type_name):
    """rosbag2's recorder names a used type's section as the .msg fields write it (``MSG: std_msgs/Header``),
    and Foxglove resolves a field's type by that exact name: a field type without its section fails there."""
    sections = complete_definition(type_name).split("=" * 80 + "\n")
    named = {}
    for section in sections[1:]:
        header, _, text = section.partition("\n")
        assert header.startswith("MSG: ") and "/msg/" not in header, header
        named[header.removeprefix("MSG: ")] = text
    packages = [type_name.split("/")[0]] + [name.split("/")[0] for name in named]
    for package, text in zip(packages, [sections[0], *named.values()], strict=True):
        for line in text.splitlines():
            tokens = line.split("#", 1)[0].split()
            if len(tokens) < 2 or "=" in tokens[1]:
                continue
            written = tokens[0].split("[")[0]
            if written.islower() and "/" not in written:     # a primitive: bool, float64, string ...
                continue
            qualified = written if "/" in written else f"{package}/{written}"
            assert qualified in named, f"{type_name}: field type {written} has no section {qualified}"


def test_the_shipped_definitions_are_jazzys():
    """msg_definitions/ holds the .msg files of the installed ROS 2 message packages, unchanged."""
    share = Path(sys.prefix) / "share"   # where the ROS 2 wheels (and an apt install's prefix) put them
    if not (share / "sensor_msgs" / "msg" / "Imu.msg").is_file():
        pytest.skip("no ROS 2 message packages installed")
    for type_name in (*messages.TOPIC_TYPES.values(), messages.CLOCK_TYPE):
        assert complete_definition(type_name) == complete_definition(type_name, share)


@pytest.mark.parametrize("imu, per_state", [
    ([], 1),
    pytest.param(["-p", "imu.rate:=1000.0", "-p", "imu.accel_noise_density:=0.01"], 10, marks=pytest.mark.slow)])
def test_the_twin_records_what_it_publishes_and_receives(dds, tmp_path, imu, per_state):
    """conveyor_twin with record:=FILE (real entry point, real DDS): the state topics, trough/imu at the IMU's rate
    (by default with the state samples, stamp for stamp), /diagnostics, and the commands it received."""
    pytest.importorskip("rclpy")

    domain, path = dds.domain(), tmp_path / "twin.mcap"
    probe = dds.probe(domain)
    twin = dds.process("conveyor_twin", "vibsync_ros.ros.twin_node",
                       ["-p", "rerun:=off", "-p", f"record:={path}", "-p", "real_time_factor:=5.0", *imu], domain,
                       tmp_path)
    try:
        probe.spin_until(lambda: probe.messages["rotor_states"], 60.0, "the twin's first state")
        probe.wait_for_subscribers("speed_setpoint")

        def taken():   # sent again each second: the twin's best-effort reader may not have matched the probe yet
            if not any(s.get("setpoint_rad_s") == "120" for s in probe.statuses("/conveyor_twin: synchronization")):
                probe.publish("speed_setpoint", 120.0)
                probe.spin_for(1.0)
                return False
            return True
        probe.spin_until(taken, 30.0, "the setpoint in the twin's status")
    finally:
        code, _ = twin.stop()
        probe.close()
    assert code == 0, twin.log()[-2000:]
    topics = {}
    with open(path, "rb") as handle:
        reader = mcap_reader.make_reader(handle, decoder_factories=[mcap_ros2_decoder.DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            topics.setdefault(channel.topic, []).append((message.log_time, decoded))
    assert set(topics) >= {"/rotor_states", "/phase_difference", "/trough/accel", "/trough/imu", "/diagnostics",
                           "/speed_setpoint"}
    assert {m.data for _, m in topics["/speed_setpoint"]} == {120.0}   # each send that reached the twin
    states = [seconds(m.header.stamp) for _, m in topics["/rotor_states"]]
    imu_stamps = [seconds(m.header.stamp) for _, m in topics["/trough/imu"]]
    assert states == [log for log, _ in topics["/rotor_states"]]                 # logged at the stamp
    assert abs(len(imu_stamps) - per_state * len(states)) <= per_state   # Ctrl-C may come between the two
    if per_state == 1:
        assert imu_stamps[:len(states)] == states
    variance = topics["/trough/imu"][0][1].linear_acceleration_covariance[0]
    assert variance == (1e-12 if per_state == 1 else pytest.approx(0.01 ** 2 * 1000.0 / 2))   # sigma^2 = D^2 rate/2
    assert imu_stamps == sorted(imu_stamps)


def test_a_record_path_that_cannot_be_written_ends_the_twin_with_1_naming_it(dds, tmp_path):
    pytest.importorskip("rclpy")
    import subprocess

    from vibsync_ros.ros.testing.processes import executable

    path = tmp_path / "no_such_folder" / "twin.mcap"
    result = subprocess.run(executable("conveyor_twin", "vibsync_ros.ros.twin_node")
                            + ["--ros-args", "-p", "rerun:=off", "-p", f"record:={path}"],
                            env=dds.environment(dds.domain()), capture_output=True, text=True, timeout=120)
    assert result.returncode == 1 and f"record = '{path}'" in result.stderr, result.stderr[-2000:]
