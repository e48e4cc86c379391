"""The twin at real_time_factor 1 for a long run under intermittent CPU load: its stamps against the wall
clock, its command loss, its service replies and its achieved factor (issue 10, "Done when").

    PYTHONPATH=. python bench/bench_ros_timebase.py [--minutes 15] [--hog-period 30]

Starts the real entry point (python -m vibsync_ros.ros.twin_node, factor 1, rerun off) on its own ROS domain
(loopback only) and a probe in this process that
- reads rotor_states (best effort, depth 1: the newest sample, so that the probe's own backlog does not
  count) and takes wall clock - stamp at receipt for each (the sample's age: how far the stamps lag);
- sends speed setpoints at 100 Hz, and a 1 kHz stream for 5 s every 5 minutes, from a reliable
  publisher, and at the end compares the number sent with the twin's 'commands' count;
- calls get_parameters every 2 s and times the reply;
- runs one busy-looping process per core for ``--hog-period`` seconds, then none for as long, in turn.
Reports median and percentiles of wall - stamp with the hog on and off, the twin's overruns and lost
simulated time, the achieved factor, lost commands and reply times, and the load average.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import benchlib

STATUS = "/conveyor_twin: simulation"


def percentiles(values: list[float], scale: float = 1e3) -> str:
    """median / p90 / p99 / max of ``values`` in ms."""
    ordered = sorted(values)
    pick = lambda q: ordered[min(len(ordered) - 1, int(q * len(ordered)))] * scale  # noqa: E731
    return f"{statistics.median(ordered) * scale:.1f} / {pick(0.9):.1f} / {pick(0.99):.1f} / {ordered[-1] * scale:.1f}"


def commands_due(elapsed: float) -> int:
    """Setpoints due ``elapsed`` s into the run: 100 Hz, and 1 kHz in the first 5 s of every 5 minutes."""
    windows, into = divmod(elapsed, 300.0)
    return int(elapsed * 100.0 + 900.0 * (5.0 * windows + min(into, 5.0)))


class Probe:
    """rotor_states receipts, the twin's simulation status, a setpoint publisher and a get_parameters client."""

    def __init__(self, domain_id: int):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rcl_interfaces.srv import GetParameters
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64

        self.rclpy, self.Float64, self.GetParameters = rclpy, Float64, GetParameters
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("bench_ros_timebase", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.delays: list[tuple[bool, float]] = []   # (hog on, wall - stamp at receipt [s])
        self.hog_on = False
        self.status: dict | None = None
        newest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(JointState, "rotor_states", self._on_state, newest)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics,
                                      QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.setpoints = self.node.create_publisher(Float64, "speed_setpoint",
                                                    QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self.client = self.node.create_client(GetParameters, "/conveyor_twin/get_parameters")

    def _on_state(self, message) -> None:
        stamp = message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec
        self.delays.append((self.hog_on, time.time() - stamp))

    def _on_diagnostics(self, array) -> None:
        for status in array.status:
            if status.name == STATUS:
                self.status = {kv.key: kv.value for kv in status.values} | {"message": status.message}

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def call_time(self) -> float:
        """Wall time of one get_parameters call [s]."""
        start = time.monotonic()
        future = self.client.call_async(self.GetParameters.Request(names=["real_time_factor", "conveyor.k_x"]))
        while not future.done():
            self.executor.spin_once(timeout_sec=0.01)
        return time.monotonic() - start

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=15.0, help="length of the run (wall) [min]")
    parser.add_argument("--hog-period", type=float, default=30.0, help="seconds with, then without the hog [s]")
    args = parser.parse_args()
    domain_id = 100 + os.getpid() % 100
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONPATH=str(benchlib.ROOT), PYTHONUNBUFFERED="1")
    command = [sys.executable, "-m", "vibsync_ros.ros.twin_node", "--ros-args", "-p", "real_time_factor:=1.0",
               "-p", "rerun:=off"]
    probe = Probe(domain_id)
    hogs: list[subprocess.Popen] = []
    sent, replies, load = 0, [], []
    with tempfile.TemporaryFile("w+") as log:
        twin = subprocess.Popen(command, env=env, cwd=benchlib.ROOT, stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 60.0
            while (probe.status is None or not probe.client.service_is_ready() or
                   not probe.setpoints.get_subscription_count()) and time.monotonic() < deadline:
                probe.spin(0.1)
            if probe.status is None:
                log.seek(0)
                sys.exit(f"the twin published no diagnostics within 60 s:\n{log.read()[-2000:]}")
            probe.spin(2.0)
            probe.delays.clear()
            start = time.monotonic()
            counted_at_start = int(probe.status["commands"])
            next_call = next_load = start
            while (now := time.monotonic()) - start < 60.0 * args.minutes:
                elapsed = now - start
                hog_wanted = int(elapsed // args.hog_period) % 2 == 1
                if hog_wanted and not hogs:
                    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count())]
                elif not hog_wanted and hogs:
                    for hog in hogs:
                        hog.kill()
                        hog.wait()
                    hogs = []
                probe.hog_on = bool(hogs)
                while sent < commands_due(elapsed):
                    probe.setpoints.publish(probe.Float64(data=100.0 + (sent % 50)))
                    sent += 1
                if now >= next_call:
                    replies.append(probe.call_time())
                    next_call += 2.0
                if now >= next_load:
                    load.append(os.getloadavg()[0])
                    next_load += 10.0
                probe.spin(0.001)
            for hog in hogs:
                hog.kill()
                hog.wait()
            probe.spin(3.0)
            final = probe.status
        finally:
            for hog in hogs:
                hog.kill()
            twin.terminate()
            twin.wait(timeout=20)
            probe.close()
    counted = int(final["commands"]) - counted_at_start
    on = [d for hog, d in probe.delays if hog]
    off = [d for hog, d in probe.delays if not hog]
    every = [d for _, d in probe.delays]
    print(f"machine: {benchlib.machine()}\nload average during the run: median {statistics.median(load):.2f}, "
          f"max {max(load):.2f} (1-minute, every 10 s); {args.minutes:g} min at real_time_factor 1\n")
    print("| wall - stamp at receipt [ms] | samples | median / p90 / p99 / max | most ahead of the wall |")
    print("|---|---|---|---|")
    for name, values in (("hog off", off), ("hog on (one busy process per core)", on), ("all", every)):
        print(f"| {name} | {len(values)} | {percentiles(values)} | {-1e3 * min(values):.1f} |")
    print()
    print("| figure | value |")
    print("|---|---|")
    print(f"| overruns (simulated time dropped: stamps stay on the wall clock) | {final['overruns']} |")
    print(f"| simulated time lost to overruns [s] | {final['lost_time_s']} |")
    print(f"| achieved real-time factor (last second) | {final['real_time_factor_achieved']} |")
    print(f"| setpoints sent / counted by the twin / lost | {sent} / {counted} / {sent - counted} |")
    print(f"| get_parameters reply [ms], median / p90 / p99 / max ({len(replies)} calls) | {percentiles(replies)} |")


if __name__ == "__main__":
    main()
