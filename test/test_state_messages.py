"""The serialized state messages (vibsync_ros/ros/state_messages.py) read back as the messages of the builders
of ros_interface.py, field for field, for samples of a running conveyor with its body rotated. (Bytes are
not compared: CDR's padding bytes are whatever the serializer's buffer held.)"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("rclpy")
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from vibsync_ros.messages import imu_values  # noqa: E402
from vibsync_ros.model.parameters import load_preset  # noqa: E402
from vibsync_ros.model.simulation import ConveyorSimulation  # noqa: E402
from vibsync_ros.ros import interface as ri  # noqa: E402
from vibsync_ros.ros.state_messages import StateMessages  # noqa: E402


def samples():
    """Samples from rest through the start-up, and one with large body rotations and angles to wrap."""
    sim = ConveyorSimulation(load_preset("table1_7a_7e"), point_p=(0.3, -0.2, 0.1))
    for _ in range(6):
        sim.step(700)
        yield sim.sample()
    sample = sim.sample()
    yield dataclasses.replace(sample, phi=np.array([np.pi, -7.5]), body=np.array([0.01, 0.02, 0.0, 0.4, -0.3, 0.2]))


def imu_bytes(messages: StateMessages, sample, time) -> bytes:
    """trough/imu as outputs.TwinOutputs.imu fills it, of the sample's true IMU values."""
    return messages.imu.fill((time.sec, time.nanosec), *imu_values(sample.imu_specific_force,
                                                                   sample.imu_angular_velocity, sample.imu_orientation))


@pytest.mark.parametrize("seconds", [0.0, 12.345678901, 1.7e9 + 0.000123])
def test_the_serialized_messages_are_those_of_the_builders(seconds):
    time = ri.stamp(seconds)
    sample = next(samples())
    messages = StateMessages(sample, "trough", "trough_imu")
    for sample in samples():
        expected = (ri.rotor_states(sample, time), Float64(data=float(sample.alpha)),
                    ri.trough_accel(sample, time, "trough"), ri.trough_imu(sample, time, "trough_imu"))
        stamp = (time.sec, time.nanosec)
        serialized = (*messages.serialize(sample, stamp), imu_bytes(messages, sample, time))
        assert len(serialized) == len(expected)
        for data, message in zip(serialized, expected):
            assert deserialize_message(data, type(message)) == message, type(message).__name__
            assert len(data) == len(serialize_message(message))
    rotors = deserialize_message(messages.serialize(sample, (time.sec, time.nanosec))[0], JointState)
    assert rotors.name == ["vibrator_1", "vibrator_2"] and rotors.position[0] == pytest.approx(-np.pi)
    imu = deserialize_message(imu_bytes(messages, sample, time), Imu)
    assert imu.header.frame_id == "trough_imu" and (imu.header.stamp.sec, imu.header.stamp.nanosec) == \
        (time.sec, time.nanosec)
