"""CPU load of the conveyor_twin node in real-time mode (1 kHz model steps, 100 Hz publishing) against
the floor: a bare rclpy node that publishes the same four messages at the same rate (issue 13).

    PYTHONPATH=. python bench/bench_node_cpu.py [--seconds 10] [--rounds 3]

Each round starts, one after the other on their own ROS domain (loopback only): the real entry point
(python -m vibsync_ros.ros.twin_node, rerun off) and bench/bare_publisher.py with a timer and with a paced
thread; each is measured alone, from ``--warm-up`` (2 s) after its first rotor_states message on, by its CPU
time (user + system, all threads, /proc/<pid>/stat) over ``--seconds`` of wall time. An in-process
subscriber counts the rotor_states messages (100 Hz wanted) and the twin's simulated time per wall
second. Interleaving the rounds spreads the machine's load over all three. Goal (issue 22): node <= 1.2 x
the floor, the cheaper of the two bare publishers, medians over the rounds. The default window (2-12 s) holds
the start-up's first sudden-trip look-ahead (foresight.py, ~0.16 s of CPU once held); ``--warm-up 10
--seconds 30`` measures running on, one trip_lookahead_period (30 s) per window.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import benchlib

TICKS = os.sysconf("SC_CLK_TCK")
GOAL = 1.2
PROGRAMS = {
    "conveyor_twin node": [sys.executable, "-m", "vibsync_ros.ros.twin_node", "--ros-args",
                           "-p", "real_time_factor:=1.0",
                           "-p", "dt:=0.001", "-p", "publish_rate:=100.0", "-p", "rerun:=off"],
    "bare rclpy publisher, timer": [sys.executable, "bench/bare_publisher.py", "--pacing", "timer"],
    "bare rclpy publisher, paced thread": [sys.executable, "bench/bare_publisher.py", "--pacing", "thread"],
}


def process_cpu(pid: int) -> float:
    """User + system CPU time of a process, all its threads [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS  # utime, stime: fields 14 and 15 of stat(5)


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


def measure(command: list[str], seconds: float, domain_id: int, warm_up: float = 2.0) -> tuple[float, float, float]:
    """(CPU share [% of one core], rotor_states rate [Hz], stamp time per wall second) of one program, measured
    from ``warm_up`` [s] after its first rotor_states message."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONPATH=str(benchlib.ROOT), PYTHONUNBUFFERED="1")
    counter = RotorStateCounter(domain_id)
    with tempfile.TemporaryFile("w+") as log:
        process = subprocess.Popen(command, env=env, cwd=benchlib.ROOT, stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 60.0
            while counter.count == 0 and time.monotonic() < deadline and process.poll() is None:
                counter.spin_for(0.2)
            if counter.count == 0:
                log.seek(0)
                sys.exit(f"{command} published nothing within 60 s; its output:\n{log.read()[-2000:]}")
            counter.spin_for(warm_up)
            counter.reset()
            cpu0, wall0 = process_cpu(process.pid), time.monotonic()
            counter.spin_for(seconds)
            cpu, wall = process_cpu(process.pid) - cpu0, time.monotonic() - wall0
        finally:
            process.terminate()
            process.wait(timeout=20)
            counter.close()
    pace = (counter.last - counter.first) / wall if counter.count > 1 else float("nan")
    return 100.0 * cpu / wall, counter.count / wall, pace


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="measurement window per program [s] (wall)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds of the three programs")
    parser.add_argument("--warm-up", type=float, default=2.0, help="wall time from the first message to the "
                        "window [s]")
    args = parser.parse_args()
    print(f"machine: {benchlib.machine()}; load average {benchlib.load_average()} at the start")
    benchlib.require_fast_matches_reference()
    results = {name: [] for name in PROGRAMS}
    for round_ in range(args.rounds):
        for index, (name, command) in enumerate(PROGRAMS.items()):
            results[name].append(measure(command, args.seconds, 100 + (os.getpid() + 3 * round_ + index) % 100,
                                               args.warm_up))
    print(f"load average {benchlib.load_average()} at the end; {args.rounds} rounds of {args.seconds:g} s each, "
          f"from {args.warm_up:g} s after the first message\n")
    print("| program | CPU [% of one core], median (min-max) | rotor_states [Hz] | stamp s per wall s |")
    print("|---|---|---|---|")
    medians = {}
    for name, runs in results.items():
        shares = [share for share, _, _ in runs]
        medians[name] = statistics.median(shares)
        print(f"| {name} | {medians[name]:.2f} ({min(shares):.2f}-{max(shares):.2f}) | "
              f"{statistics.median(r for _, r, _ in runs):.1f} | {statistics.median(p for _, _, p in runs):.3f} |")
    floor_name = min((n for n in PROGRAMS if n.startswith("bare")), key=medians.get)
    ratio = medians["conveyor_twin node"] / medians[floor_name]
    print(f"\nnode / floor ({floor_name}): {ratio:.2f} (goal <= {GOAL:g}: {'met' if ratio <= GOAL else 'NOT met'})")


if __name__ == "__main__":
    main()
