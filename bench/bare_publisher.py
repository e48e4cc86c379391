"""The floor of bench_node_cpu.py: a bare rclpy node that publishes the twin's four state messages at 100 Hz.

    PYTHONPATH=. python bench/bare_publisher.py --pacing timer|thread

Same topics, types, QoS and message contents as conveyor_twin (prebuilt once, only the stamps change),
no model: ``timer`` is the rclpy idiom (a 10 ms timer in ``rclpy.spin``), ``thread`` paces a thread
of its own with an Event, as the twin does, and spins the executor for nothing else.
"""
from __future__ import annotations

import argparse
import threading
import time

import rclpy
from geometry_msgs.msg import AccelStamped
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64

from vibsync_ros.model.parameters import DEFAULT_PRESET, load_preset
from vibsync_ros.model.simulation import ConveyorSimulation
from vibsync_ros.ros import interface as ri

PERIOD = 0.01  # [s]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pacing", choices=["timer", "thread"], default="timer")
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node("bare_publisher")
    sample = ConveyorSimulation(load_preset(DEFAULT_PRESET)).sample()
    stamp = ri.stamp(0.0)
    messages = (ri.rotor_states(sample, stamp), Float64(), ri.trough_accel(sample, stamp, "trough"),
                ri.trough_imu(sample, stamp, "trough_imu"))
    publishers = [node.create_publisher(kind, topic, ri.STATE_QOS) for kind, topic in
                  ((JointState, "rotor_states"), (Float64, "phase_difference"), (AccelStamped, "trough/accel"),
                   (Imu, "trough/imu"))]
    rotors, alpha, accel, imu = messages

    def publish() -> None:
        now = ri.stamp(time.time())
        rotors.header.stamp = accel.header.stamp = imu.header.stamp = now
        for publisher, message in zip(publishers, messages):
            publisher.publish(message)

    def paced() -> None:
        wake, stop = time.monotonic(), threading.Event()
        while True:
            wake += PERIOD
            stop.wait(max(0.0, wake - time.monotonic()))
            publish()

    try:
        if args.pacing == "timer":
            node.create_timer(PERIOD, publish)
            rclpy.spin(node)
        else:
            threading.Thread(target=paced, daemon=True).start()
            while rclpy.ok():
                rclpy.spin_once(node, timeout_sec=0.25)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
