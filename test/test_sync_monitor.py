"""sync_monitor over real DDS (issue 14 §2, §3 first bullet): the real executables, a probe in-process.

The Fig. 7 ramp, driven by scenario_player into conveyor_twin, is watched by two monitors that see
only an IMU topic: one on the twin's trough/imu, one on a copy with white noise at 10 % of the
signal (a relay in this process). Each must report the twin's own synchronization state at least
AGREEMENT of the time outside SWITCH_MARGIN around each change of the twin's state.
"""
from __future__ import annotations

import subprocess

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from vibsync_ros.model.parameters import to_dict
from vibsync_ros.ros.interface import SYNC_STATUS_NAME
from vibsync_ros.ros.testing.probe import double
from vibsync_ros.ros.testing.processes import executable
from vibsync_ros.scenario import load_scenario

SCENARIO = "fig7"
"""The shipped Fig. 7 run (175 s: start-up to 50 Hz, ramp down at 0.51 rad/s^2 to 80 rad/s). Its desired
time before the ramp keeps the seconds that no accelerometer can tell (alpha drifting while the line still
points across the trough, which the twin calls unsynchronized from its analysis) a small part of the
compared time. The ramp rate itself is physics (faster, the phase has no time to turn over)."""
REAL_TIME_FACTOR = "3.0"
"""Faster, a Python reader on a loaded 2-core machine falls behind: at 6 the noise relay (in this process, 600
IMU messages per wall second) was held 31.5 % beside eight CPU hogs, at 3 beside sixteen 11.1 %. The
monitors need no sample in particular, but a best-effort reader that falls behind loses whole seconds; so
both subscribe reliable (the standard QoS override) and may stall 1000 samples (interface.STATE_QOS) without
a loss."""
AGREEMENT = 0.90
"""97.1-97.3 % on a quiet machine and beside two CPU hogs; 93.3-93.7 % once in CI's full run (load 2.5-3)."""
MAX_HELD = 0.25
"""Largest part of the compared time in which a monitor may hold its state for want of samples."""
SWITCH_MARGIN = 2.0
"""[s] of twin time around each change of the twin's state left out of the comparison (issue 14 §3)."""
GRID = 0.05
"""[s] of twin time between two comparisons of the states."""
NOISE = 0.1
"""White noise on every axis: 10 % of the RMS of the vibration (about the mean) of its vector."""
RMS_SAMPLES = 100
"""IMU messages (1 s of twin time) over which the relay measures that RMS."""
CLEAN, NOISY = "sync_monitor", "noisy_monitor"
FIG7_STATES = ["starting", "desired", "unsynchronized", "undesired", "unsynchronized", "desired", "unsynchronized",
               "undesired"]
"""The twin's states over the Fig. 7 run from the reset on (vibsync-sim fig7 gives the same sequence)."""


class NoiseRelay:
    """Republishes trough/imu on trough/imu_noisy with white noise at NOISE of the signal's RMS added.

    The RMS of each vector (specific force, angular velocity) about its mean is followed over about
    RMS_SAMPLES messages (exponential averages of each axis and its square: cheap per message).
    """

    def __init__(self, node, seed: int = 14):
        self.rng = np.random.default_rng(seed)
        self.mean = self.mean_square = None
        self.publisher = node.create_publisher(Imu, "trough/imu_noisy", 1000)
        node.create_subscription(Imu, "trough/imu", self.relay, QoSProfile(depth=1000,
                                                                           reliability=ReliabilityPolicy.RELIABLE))
        self.relayed = 0

    def relay(self, message: Imu) -> None:
        a, w = message.linear_acceleration, message.angular_velocity
        values = np.array([a.x, a.y, a.z, w.x, w.y, w.z])
        if self.mean is None:
            self.mean, self.mean_square = values.copy(), values ** 2
        self.mean += (values - self.mean) / RMS_SAMPLES
        self.mean_square += (values ** 2 - self.mean_square) / RMS_SAMPLES
        variance = np.maximum(self.mean_square - self.mean ** 2, 0.0)
        level = NOISE * np.sqrt([variance[:3].sum()] * 3 + [variance[3:].sum()] * 3)
        noisy = values + level * self.rng.standard_normal(6)
        (a.x, a.y, a.z), (w.x, w.y, w.z) = noisy[:3], noisy[3:]
        self.publisher.publish(message)
        self.relayed += 1


def timeline(statuses: list[dict]) -> tuple[np.ndarray, list[tuple[str, bool]]]:
    """Stamps [s] and (state, held) of a list of statuses (Probe.statuses), in stamp order (the twin's: never held)."""
    ordered = sorted(statuses, key=lambda s: s["stamp"])
    return np.array([s["stamp"] for s in ordered]), [(s["state"], s.get("held") == "true") for s in ordered]


def state_at(stamps: np.ndarray, states: list, t: float):
    index = np.searchsorted(stamps, t, side="right") - 1
    return states[index] if index >= 0 else (None, False)


def agreement(twin: list[dict], monitor: list[dict], start: float, end: float) -> dict:
    """How often the monitor's state is the twin's on [start, end] outside SWITCH_MARGIN of a twin state change.

    Where the monitor says its window held too few samples to judge (``held``: samples lost on a loaded
    machine, reported at once as WARN) it is not compared; ``held`` is that part of the compared time.
    """
    twin_stamps, twin_states = timeline(twin)
    monitor_stamps, monitor_states = timeline(monitor)
    changes = [(twin_stamps[i], twin_states[i][0]) for i in range(1, len(twin_states))
               if twin_states[i] != twin_states[i - 1] and start - SWITCH_MARGIN <= twin_stamps[i] <= end]
    grid = np.arange(start, end, GRID)
    compared = [t for t in grid if all(abs(t - stamp) > SWITCH_MARGIN for stamp, _ in changes)]
    judged = [(t, state_at(twin_stamps, twin_states, t)[0], state_at(monitor_stamps, monitor_states, t))
              for t in compared]
    judged = [(t, twin_state, state) for t, twin_state, (state, held) in judged if not held]
    return dict(fraction=sum(a == b for _, a, b in judged) / len(judged), seconds=len(compared) * GRID,
                held=1.0 - len(judged) / len(compared), changes=changes, disagreements=spans(judged))


def spans(judged: list[tuple]) -> list[tuple]:
    """(from, to, twin's state, monitor's state) [s of twin time] of each run of disagreeing comparisons."""
    found = []
    for t, twin_state, state in judged:
        if twin_state == state:
            continue
        if found and found[-1][2:] == (twin_state, state) and t - found[-1][1] <= 1.5 * GRID:
            found[-1] = (found[-1][0], t, twin_state, state)
        else:
            found.append((t, t, twin_state, state))
    return [(round(a, 2), round(b, 2), twin_state, state) for a, b, twin_state, state in found]


@pytest.fixture(scope="module")
def fig7_run(dds, tmp_path_factory):
    """Twin (scenario parameters, REAL_TIME_FACTOR), both monitors and the relay; the player plays SCENARIO.

    Returns the probe's statuses by name, the twin time of the reset and of the scenario's end, the
    processes' exit codes and logs.
    """
    tmp_path = tmp_path_factory.mktemp("sync_monitor")
    scenario = load_scenario(SCENARIO)
    parameter_file = tmp_path / "fig7_parameters.yaml"
    parameter_file.write_text(yaml.safe_dump(to_dict(scenario.parameters)))
    domain = dds.domain()
    probe = dds.probe(domain, "plant_monitor", topics={"/diagnostics": DiagnosticArray})
    relay = NoiseRelay(probe.node)
    twin_arguments = ["-p", "rerun:=off", "-p", f"real_time_factor:={REAL_TIME_FACTOR}",
                      "-p", f"parameter_file:={parameter_file}"]
    twin = dds.process("conveyor_twin", "vibsync_ros.ros.twin_node", twin_arguments, domain, tmp_path)
    reliable = "qos_overrides./{}.subscription.reliability:=reliable"
    monitors = {CLEAN: dds.process("sync_monitor", "vibsync_ros.ros.sync_monitor",
                                   ["-p", reliable.format("trough/imu")], domain, tmp_path),
                NOISY: dds.process("sync_monitor", "vibsync_ros.ros.sync_monitor",
                                   ["-r", f"__node:={NOISY}", "-r", "trough/imu:=trough/imu_noisy",
                                    "-p", reliable.format("trough/imu_noisy")], domain, tmp_path)}
    names = {name: f"/{name}: synchronization" for name in monitors}
    player = None
    try:
        probe.spin_until(lambda: probe.statuses(SYNC_STATUS_NAME) and all(probe.statuses(n) for n in names.values()),
                         60.0, "the twin's and both monitors' diagnostics")
        player = dds.process("scenario_player", "vibsync_ros.ros.scenario_player", [], domain, tmp_path,
                             args=[SCENARIO])
        probe.spin_until(lambda: player.process.poll() is not None, 600.0, "the end of the scenario")
        twin_statuses = probe.statuses(SYNC_STATUS_NAME)
        times = [float(s["sim_time_s"]) for s in twin_statuses]
        reset = max(i for i in range(1, len(times)) if times[i] < times[i - 1])
        start = twin_statuses[reset]["stamp"] - float(twin_statuses[reset]["sim_time_s"])
        end = start + scenario.duration
        # The monitors may lag in wall time (best effort, queued): wait until both have judged the end.
        probe.spin_until(lambda: all(probe.statuses(n) and probe.statuses(n)[-1]["stamp"] >= end
                                     for n in names.values()), 60.0, "the monitors' status at the scenario's end")
    finally:
        player_code = player.stop()[0] if player is not None else None
        codes = {name: process.stop()[0] for name, process in monitors.items()}
        codes["twin"] = twin.stop()[0]
        probe.close()
    return dict(statuses={name: probe.statuses(n) for name, n in names.items()},
                twin=twin_statuses[reset - 1:], start=start, end=end, player_code=player_code, codes=codes,
                logs={name: process.log() for name, process in monitors.items()} | {"player": player.log()},
                relayed=relay.relayed)


@pytest.mark.parametrize("monitor", [CLEAN, NOISY])
@pytest.mark.slow
def test_the_monitor_agrees_with_the_twins_state_over_the_fig7_ramp(fig7_run, monitor, without_relocks):
    run = fig7_run
    assert run["player_code"] == 0, run["logs"]["player"]
    assert run["codes"] == {CLEAN: 0, NOISY: 0, "twin": 0}, run["logs"]
    result = agreement(run["twin"], run["statuses"][monitor], run["start"], run["end"])
    changes = result["changes"]
    print(f"\n{monitor}: agrees with the twin {100 * result['fraction']:.1f} % of {result['seconds']:.0f} s of twin "
          f"time outside {SWITCH_MARGIN:g} s around its {len(changes)} state changes (held for want of samples: "
          f"{100 * result['held']:.1f} %)")
    entered = [state for _, state in without_relocks(changes, lambda change: change[1])]
    assert entered == FIG7_STATES[-len(entered):], changes
    assert result["held"] <= MAX_HELD, result
    assert result["fraction"] >= AGREEMENT, result["disagreements"]


@pytest.mark.slow
def test_the_statuses_name_each_monitor_and_its_topic_and_say_what_they_measure(fig7_run):
    clean, noisy = ([s for s in fig7_run["statuses"][name] if s.get("held") == "false"][-1] for name in (CLEAN, NOISY))
    assert fig7_run["relayed"] > 0
    for status in (clean, noisy):
        assert status["state"] == "undesired" and status["level"] == b"\x02"   # Fig. 7 ends across the trough
        assert abs(float(status["direction_deg"])) > 60.0
        assert float(status["omega_rad_s"]) == pytest.approx(80.0, abs=3.0)  # the ramp's end
        assert float(status["sample_rate_hz"]) > 50.0
        assert float(status["rocking_amplitude_rad"]) > 0.0
        assert "none" not in (status["amplitude_m_s2"], status["frequency_hz"])
    assert clean["samples_rejected"] == "0"


def test_help_prints_the_usage_and_the_parameters_and_exits_0_without_starting(dds):
    result = subprocess.run(executable("sync_monitor", "vibsync_ros.ros.sync_monitor") + ["--help"],
                            capture_output=True,
                            text=True, env=dds.environment(dds.domain()), timeout=60)
    assert result.returncode == 0, result.stderr
    for text in ("usage: sync_monitor", "trough/imu", "sensor_position", "window", "drift_enter", "[m/s^2]"):
        assert text in result.stdout
    assert "monitoring" not in result.stdout + result.stderr   # the node never started


@pytest.mark.parametrize("override, reason", [
    ("window:=0.05", "window"),
    ("drift_exit:=0.5", "drift_exit = 0.5 rad/s must not exceed drift_enter = 0.3 rad/s"),
    ("sensor_position:=[0.0,1.0]", "sensor_position = (0.0, 1.0): expected 3 numbers [m]"),
])
def test_bad_parameters_end_it_with_exit_code_1_and_the_reason(dds, tmp_path, override, reason):
    monitor = dds.process("sync_monitor", "vibsync_ros.ros.sync_monitor", ["-p", override], dds.domain(), tmp_path)
    assert monitor.process.wait(60.0) == 1
    assert reason in monitor.log()


def test_a_silent_topic_warns_and_run_time_changes_are_checked(dds, tmp_path):
    domain = dds.domain()
    probe = dds.probe(domain, topics={"/diagnostics": DiagnosticArray})
    monitor = dds.process("sync_monitor", "vibsync_ros.ros.sync_monitor",
                          ["-r", "__ns:=/line1", "-p", "stale_timeout:=0.5"], domain, tmp_path)
    try:
        status = probe.spin_until(lambda: probe.statuses("/line1/sync_monitor: synchronization"), 30.0,
                                  "the 'no samples' status")[-1]
        rejected, accepted = probe.set_parameters(double("drift_exit", 0.5), node="/line1/sync_monitor") + \
            probe.set_parameters(double("window", 2.0), node="/line1/sync_monitor")
    finally:
        code, _ = monitor.stop()
        probe.close()
    assert code == 0
    assert status["level"] == b"\x01" and status["state"] == "starting"
    assert "no samples on /line1/trough/imu" in status["message"]
    assert not rejected.successful and "drift_exit = 0.5 rad/s must not exceed drift_enter" in rejected.reason
    assert accepted.successful
