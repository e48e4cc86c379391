"""CPU of the twin's stepping thread per publish boundary (10 model steps of 1 ms through the IMU sensor, the sample,
the estimator, the four state publications), in one process: warm (free run, boundaries back to back) and paced at
real-time factor 1 (the thread sleeps to each boundary, so its caches go cold when other processes run).

    PYTHONPATH=. python bench/bench_stepper_cpu.py [--seconds 20]

The real model, estimator, ImuSensor and outputs.TwinOutputs on a node of its own ROS domain without subscribers,
stepper.Stepper without the look-ahead; the default preset, rerun off, diagnostics every second. Prints both
figures and their ratio (what the cold caches cost); bench_node_cpu.py measures the whole node against its floor.
"""
from __future__ import annotations

import argparse
import math
import os
import time

import benchlib


def stepper(domain_id: int, real_time_factor: float):
    """A Stepper on a node of its own (and the node)."""
    import rclpy

    from vibsync_ros.model.estimator import SynchronizationEstimator
    from vibsync_ros.model.imu import ImuSensor, imu_variances
    from vibsync_ros.model.parameters import DEFAULT_PRESET, load_preset
    from vibsync_ros.model.simulation import ConveyorSimulation
    from vibsync_ros.ros.outputs import TwinOutputs
    from vibsync_ros.ros.stepper import Stepper, reset_model

    rclpy.init(domain_id=domain_id)
    node = rclpy.create_node("bench_stepper_cpu")
    parameters = load_preset(DEFAULT_PRESET)
    sim = ConveyorSimulation(parameters, 0.001)
    reset_model(sim, (0.0, math.pi))
    imu = ImuSensor(parameters.imu, 0.001, 10)
    outputs = TwinOutputs(node, sim.sample(), trough_frame_id="trough", imu_frame_id="trough_imu", margin_warn=0.1,
                          transition_warn_distance=5.0, imu_variances=imu_variances(imu))
    twin = Stepper(sim, SynchronizationEstimator(parameters, 0.01), outputs, node.get_logger(), steps_per_publish=10,
                   real_time_factor=real_time_factor, diagnostic_period=1.0, publish_clock=False,
                   initial_rotor_angles=(0.0, math.pi), imu=imu)
    return twin, node


def thread_cpu(native_id: int) -> float:
    """User + system CPU time of one thread of this process [s]."""
    fields = open(f"/proc/self/task/{native_id}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def warm(domain_id: int, boundaries: int = 4000) -> float:
    """CPU per boundary [us], free run in this thread, after 20 s of simulated time."""
    twin, node = stepper(domain_id, 0.0)
    twin.pace.pacer.restart(0)
    for target in (2000, 2000 + boundaries):
        while twin.step_count < 10 * target:
            twin.step_or_wait()
        if target == 2000:
            cpu = time.thread_time()
    per = 1e6 * (time.thread_time() - cpu) / boundaries
    _close(twin, node)
    return per


def paced(domain_id: int, seconds: float) -> float:
    """CPU per boundary [us] of the stepping thread at factor 1, over ``seconds`` from 8 s after its start."""
    twin, node = stepper(domain_id, 1.0)
    twin.start()
    time.sleep(8.0)
    cpu, steps = thread_cpu(twin.thread.native_id), twin.step_count
    time.sleep(seconds)
    per = 1e6 * (thread_cpu(twin.thread.native_id) - cpu) / ((twin.step_count - steps) / 10)
    _close(twin, node)
    return per


def _close(twin, node) -> None:
    import rclpy

    twin.close()
    node.destroy_node()
    rclpy.shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="paced measurement [s] (wall)")
    args = parser.parse_args()
    print(f"machine: {benchlib.machine()}; load average {benchlib.load_average()} at the start")
    domain = 100 + os.getpid() % 100
    hot, cold = warm(domain), paced(domain, args.seconds)
    print(f"load average {benchlib.load_average()} at the end\n")
    print("| stepping thread, per publish boundary | CPU [us] |\n|---|---|")
    print(f"| warm: free run, boundaries back to back | {hot:.0f} |\n| paced at factor 1 | {cold:.0f} |")
    print(f"\npaced / warm: {cold / hot:.2f}")


if __name__ == "__main__":
    main()
