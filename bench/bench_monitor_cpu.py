"""CPU of sync_monitor against the twin it watches, at real-time factor 1, and at a 2 kHz IMU (issue 19 §6,
issue 22 row 3).

    PYTHONPATH=. python bench/bench_monitor_cpu.py [--seconds 20]

1. On one ROS domain (loopback only): conveyor_twin at real_time_factor 1 (dt 1 ms, 100 Hz, rerun off) and
   sync_monitor on its trough/imu; both measured at once, from the monitor's first judged status on, by their
   CPU time (user + system, all threads, /proc/<pid>/stat) over ``--seconds`` of wall time. Goal: monitor <=
   1.0 x the twin.
2. A 2 kHz noisy IMU: ``vibsync-sim --mcap`` of --seconds of row 5b at 50 Hz (imu.rate 2000 Hz, dt 0.5 ms,
   noise 0.02 m/s^2/sqrt(Hz)), replayed at rate 1 by vibsync-replay to sync_monitor; the monitor's CPU and
   whether it kept up: the samples it counted per second (received_rate_hz of its last status) against 2000,
   and the state it reported.
The load average is printed at the start and the end: the ratios hold within one run.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import benchlib

TICKS = os.sysconf("SC_CLK_TCK")
GOAL = 1.0
TWIN = [sys.executable, "-m", "vibsync_ros.ros.twin_node", "--ros-args", "-p", "real_time_factor:=1.0",
        "-p", "dt:=0.001", "-p", "publish_rate:=100.0", "-p", "rerun:=off", "-p", "preset:=table1_5b_7c"]
MONITOR = [sys.executable, "-m", "vibsync_ros.ros.sync_monitor", "--ros-args",
           "-p", "qos_overrides./trough/imu.subscription.reliability:=reliable"]
SCENARIO_2KHZ = """\
description: "bench: row 5b at 50 Hz, a 2 kHz noisy IMU"
preset: table1_5b_7c
duration: {duration}
initial: {{phi1: 0.0, phi2: 3.14159}}
dt: 0.0005
decimation: 20
overrides:
  imu: {{rate: 2000.0, accel_noise_density: 0.02, gyro_noise_density: 0.002, seed: 1}}
setpoint:
  - {{type: step, t: 0.0, frequency_hz: 50.0}}
loads:
  delta_m_load:
    - {{type: step, t: 0.0, value: 0.02}}
"""


def process_cpu(pid: int) -> float:
    """User + system CPU time of a process, all its threads [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


class StatusWatcher:
    """The monitor's latest synchronization status values on a domain (an in-process node)."""

    def __init__(self, domain_id: int):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy, self.context = rclpy, rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("bench_monitor_cpu_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.latest: dict = {}
        self.history: list[tuple[float, dict]] = []   # (monotonic time, values) of every status
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 100)

    def _on_diagnostics(self, array) -> None:
        for status in array.status:
            if status.name.lstrip("/") == "sync_monitor: synchronization":
                self.latest = {kv.key: kv.value for kv in status.values}
                self.history.append((time.monotonic(), self.latest))

    def spin_until(self, predicate, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
            if predicate():
                return True
        return False

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def environment(domain_id: int) -> dict:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONPATH=str(benchlib.ROOT), PYTHONUNBUFFERED="1")


def states(statuses: list[dict]) -> list[str]:
    """The monitor's states in order, each once per run of equal ones."""
    found = []
    for status in statuses:
        if not found or found[-1] != status.get("state"):
            found.append(status.get("state"))
    return found


def judged(watcher: StatusWatcher) -> bool:
    return watcher.latest.get("sample_rate_hz", "none") != "none"


def measure(commands: dict[str, list[str]], seconds: float, domain_id: int, start_when=judged) -> tuple[dict, list]:
    """({name: CPU [% of one core]} over ``seconds`` once ``start_when(watcher)``, the monitor's statuses in that
    window, oldest first)."""
    watcher = StatusWatcher(domain_id)
    processes = {}
    with tempfile.TemporaryFile("w+") as log:
        try:
            for name, command in commands.items():
                processes[name] = subprocess.Popen(command, env=environment(domain_id), cwd=benchlib.ROOT,
                                                   stdout=log, stderr=subprocess.STDOUT)
            if not watcher.spin_until(lambda: start_when(watcher), 90.0):
                log.seek(0)
                sys.exit(f"no judged monitor status within 90 s; the output:\n{log.read()[-3000:]}")
            before = {name: process_cpu(p.pid) for name, p in processes.items()}
            started = time.monotonic()
            watcher.spin_until(lambda: False, seconds)
            wall = time.monotonic() - started
            shares = {name: 100.0 * (process_cpu(p.pid) - before[name]) / wall for name, p in processes.items()}
        finally:
            for process in processes.values():
                process.send_signal(signal.SIGINT)
            for process in processes.values():
                try:
                    process.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
            watcher.close()
    return shares, [values for when, values in watcher.history if when >= started]


def record_2khz(folder: Path, seconds: float) -> Path:
    scenario, mcap = folder / "bench_2khz.yaml", folder / "bench_2khz.mcap"
    scenario.write_text(SCENARIO_2KHZ.format(duration=seconds + 15.0))
    subprocess.run([sys.executable, "-m", "vibsync_ros.sim_cli", str(scenario), "--mcap", str(mcap), "--quiet"],
                   check=True, cwd=benchlib.ROOT, env=environment(0))
    return mcap


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=20.0, help="measurement window [s] (wall)")
    args = benchlib.start(__doc__, parser)
    domain = 100 + os.getpid() % 100
    shares, statuses = measure({"twin": TWIN, "monitor": MONITOR}, args.seconds, domain)
    ratio = shares["monitor"] / shares["twin"]
    print(f"\n1. factor 1, 100 Hz IMU: twin {shares['twin']:.2f} %, sync_monitor {shares['monitor']:.2f} % of a core; "
          f"monitor / twin = {ratio:.2f} (goal <= {GOAL:g}: {'met' if ratio <= GOAL else 'NOT met'}); "
          f"monitor states {' -> '.join(states(statuses))}")
    with tempfile.TemporaryDirectory() as folder:
        mcap = record_2khz(Path(folder), args.seconds)
        replay = [sys.executable, "-m", "vibsync_ros.ros.replay", str(mcap), "--topics", "/trough/imu"]
        shares, statuses = measure({"monitor": MONITOR, "replay": replay}, args.seconds, domain + 1,
                                   lambda w: judged(w) and float(w.latest.get("sensor_time_s", "0")) > 5.0)
    rates = [float(s["received_rate_hz"]) for s in statuses if s.get("received_rate_hz", "none") != "none"]
    received = statistics.median(rates) if rates else math.nan
    print(f"2. 2 kHz noisy IMU replayed at rate 1: sync_monitor {shares['monitor']:.2f} % of a core (vibsync-replay "
          f"{shares['replay']:.2f} %); received {received:.0f} samples/s of 2000 (median of {len(rates)} statuses: "
          f"{'kept up' if received >= 1900 else 'fell behind'}); states {' -> '.join(states(statuses))}")
    print(f"load average {benchlib.load_average()} at the end")


if __name__ == "__main__":
    main()
