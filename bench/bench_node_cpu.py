"""CPU load of the conveyor_twin node in real-time mode: 1 kHz model steps, 100 Hz publishing.

    PYTHONPATH=. python bench/bench_node_cpu.py [--seconds 10]

Starts the real entry point (python -m vibsync_ros.node, rerun off) as a subprocess on its own
ROS domain (loopback only), waits for its first rotor_states message and 2 s more, then reads
its CPU time (user + system, all threads, /proc/<pid>/stat) over ``--seconds`` of wall time.
An in-process subscriber counts rotor_states messages and reads their stamps, so the run also
shows that the node kept 100 Hz and real time. Baseline measured in the same run: the model's
own work for one simulated second in this process (1000 x step(1) + 100 x sample()), on the
fast and on the reference path. Target: <= 5 % of one core.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import benchlib

TICKS = os.sysconf("SC_CLK_TCK")
NODE = [sys.executable, "-m", "vibsync_ros.node", "--ros-args", "-p", "real_time_factor:=1.0",
        "-p", "dt:=0.001", "-p", "publish_rate:=100.0", "-p", "rerun:=off"]


def process_cpu(pid: int) -> float:
    """User + system CPU time of a process, all its threads [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS  # utime, stime: fields 14 and 15 of stat(5)


def model_cpu_per_second(path: str) -> float:
    """CPU time of the model's work for one simulated second at the node's rates, in this process [s]."""
    sim = benchlib.fig4_simulation(path)
    sim.step(1)
    start = time.thread_time()
    for _ in range(100):
        for _ in range(10):
            sim.step(1)
        sim.sample()
    return time.thread_time() - start


class RotorStateCounter:
    """Counts rotor_states messages on a domain and keeps the first and last stamp."""

    def __init__(self, domain_id: int):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import JointState

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("bench_node_cpu_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.count, self.first, self.last = 0, None, None
        self.node.create_subscription(JointState, "rotor_states", self._on_message, qos_profile_sensor_data)

    def _on_message(self, message) -> None:
        stamp = message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec
        self.count += 1
        self.first = stamp if self.first is None else self.first
        self.last = stamp

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def reset(self) -> None:
        self.count, self.first, self.last = 0, None, None

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="measurement window [s] (wall)")
    args = parser.parse_args()
    print(f"machine: {benchlib.machine()}; load average {benchlib.load_average()}")
    benchlib.require_fast_matches_reference()
    if not (benchlib.ROOT / "vibsync_ros" / "node.py").is_file():
        sys.exit("vibsync_ros/node.py does not exist yet: nothing to measure")
    fast_model, reference_model = model_cpu_per_second("fast"), model_cpu_per_second("reference")

    domain_id = 100 + os.getpid() % 100
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONPATH=str(benchlib.ROOT), PYTHONUNBUFFERED="1")
    counter = RotorStateCounter(domain_id)
    with tempfile.TemporaryFile("w+") as log:
        node = subprocess.Popen(NODE, env=env, cwd=benchlib.ROOT, stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 30.0
            while counter.count == 0 and time.monotonic() < deadline and node.poll() is None:
                counter.spin_for(0.2)
            if counter.count == 0:
                log.seek(0)
                sys.exit(f"the node published nothing within 30 s; its output:\n{log.read()[-2000:]}")
            counter.spin_for(2.0)
            counter.reset()
            cpu0, wall0 = process_cpu(node.pid), time.monotonic()
            counter.spin_for(args.seconds)
            cpu, wall = process_cpu(node.pid) - cpu0, time.monotonic() - wall0
        finally:
            node.terminate()
            node.wait(timeout=20)
            counter.close()
    rate = counter.count / wall
    twin_rtf = (counter.last - counter.first) / wall if counter.count > 1 else float("nan")
    share = 100.0 * cpu / wall
    print(f"\nnode over {wall:.1f} s wall: {counter.count} rotor_states messages ({rate:.1f} Hz), "
          f"twin time advanced {twin_rtf:.3f} s per wall second\n")
    print("| what | CPU per wall second [% of one core] |")
    print("|---|---|")
    print(f"| conveyor_twin node, real time, dt = 1 ms, 100 Hz publishing | {share:.2f} |")
    print(f"| model alone, fast path (1000 x step(1) + 100 x sample() per s) | {100 * fast_model:.2f} |")
    print(f"| model alone, reference path (same) | {100 * reference_model:.2f} |")
    print(f"\nnode CPU in real-time mode: {share:.2f} % of one core (target <= 5 %: {'met' if share <= 5 else 'NOT met'})")


if __name__ == "__main__":
    main()
