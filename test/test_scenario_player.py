"""scenario_player's command line, run as its real executable: --help, waiting for a twin, progress, exit codes,
and a fault program played as the twin's fault parameters."""
from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from vibsync_ros.ros.interface import SYNC_STATUS_NAME
from vibsync_ros.ros.testing.processes import executable
from vibsync_ros.testing import wait_until

REPO = Path(__file__).resolve().parents[1]

SCENARIO = """\
preset: table1_7a_7e
duration: 5.0
setpoint:
  - {type: step, t: 0.0, omega_s: 100.0}
loads:
  delta_m_load:
    - {type: step, t: 2.0, value: 0.1}
"""


def test_help_lists_the_parameters_and_exit_codes_and_starts_nothing(dds):
    start = time.monotonic()
    result = subprocess.run(executable("scenario_player", "vibsync_ros.ros.scenario_player") + ["--help"], cwd=REPO,
                            env=dds.environment(dds.domain()), capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    text = result.stdout
    for parameter in ("scenario", "twin", "configure_twin", "wait_timeout", "rate"):
        assert re.search(rf"^  {parameter} +\S", text, re.MULTILINE), parameter
    for code in ("0", "1", "2", "130"):
        assert re.search(rf"^  {code} +\S", text, re.MULTILINE), code
    assert "``" not in text and "speed_setpoint" in text and "load_torques" in text
    assert "waiting" not in result.stderr                      # it did not start looking for a twin
    assert time.monotonic() - start < 30.0


@pytest.mark.slow
def test_without_a_twin_it_says_what_it_waits_for_and_gives_up_with_exit_1(dds, tmp_path):
    domain = dds.domain()
    player = dds.process("scenario_player", "vibsync_ros.ros.scenario_player", ["-p", "wait_timeout:=2.0"], domain,
                         tmp_path, args=["fig7"])
    assert player.process.wait(60.0) == 1
    log = player.log()
    assert (f"waiting up to 2 s for a twin subscribed to speed_setpoint and load_torques (ROS_DOMAIN_ID {domain}, "
            "namespace /)") in log
    assert (f"gave up after 2 s waiting for a twin subscribed to speed_setpoint and load_torques: is conveyor_twin "
            f"running in ROS_DOMAIN_ID {domain}, namespace /?") in log
    player.stop()


@pytest.mark.slow
def test_it_waits_for_a_late_twin_then_reports_progress_to_the_end(dds, tmp_path):
    """The player starts first, the twin 2 s later (at 2x real time: the player follows its /clock)."""
    scenario = tmp_path / "short.yaml"
    scenario.write_text(SCENARIO)
    domain = dds.domain()
    player = dds.process("scenario_player", "vibsync_ros.ros.scenario_player", [], domain, tmp_path,
                         args=[str(scenario)])
    twin = None
    try:
        wait_until(lambda: "waiting up to" in player.log(), 60.0, "the player to wait for a twin")
        twin = dds.process("conveyor_twin", "vibsync_ros.ros.twin_node",
                           ["-p", "rerun:=off", "-p", "preset:=table1_7a_7e", "-p", "real_time_factor:=2.0"], domain,
                           tmp_path)
        code = player.process.wait(90.0)
    finally:
        player.stop()
        if twin is not None:
            twin.stop()
    log = player.log()
    assert code == 0, log
    assert "waiting up to 30 s for a twin subscribed to speed_setpoint and load_torques" in log
    progress = re.findall(r"t = (\d+\.\d) of 5 s \((\d+) %\): setpoint (\S+) rad/s, dM (\S+) N m", log)
    # A line in each tenth of the 5 s that the player's clock reaches (on a loaded machine it may skip one).
    tenths = [int(float(t) / 0.5) for t, _, _, _ in progress]
    assert tenths[0] == 0 and len(tenths) >= 6 and tenths == sorted(set(tenths)) and tenths[-1] <= 9, progress
    assert all(abs(int(percent) - 20 * float(t)) <= 1.5 for t, percent, _, _ in progress)
    assert {setpoint for _, _, setpoint, _ in progress} == {"100.00"}
    for t, _, _, dm in progress:                                           # the load steps to 0.1 N m at 2 s
        assert dm in (("+0.100",) if float(t) > 2.05 else ("+0.000",) if float(t) < 1.95 else ("+0.000", "+0.100"))
    assert "scenario 'short' done at t = 5 s" in log


def _reset_time(statuses: list[dict]) -> float:
    """The twin's time [s] of the player's reset: where its diagnostics' model time sim_time_s starts again."""
    times = [float(status["sim_time_s"]) for status in statuses]
    after = next(i for i in range(1, len(times)) if times[i] < times[i - 1])
    return statuses[after]["stamp"] - times[after]


TRIP = {"preset": "table1_5b_7c", "duration": 4.0, "setpoint": [{"type": "step", "t": 0.0, "frequency_hz": 50.0}],
        "faults": [{"t": 1.5, "motor_supply": [True, False]}, {"t": 2.5, "rotor": 2, "motor_supply": True}]}


TRIP_FACTOR = 2.0
"""The twin's real-time factor in the fault-program test: the player goes by its /clock, not the wall's."""
SERVICE_LATENCY = 0.3
"""[s] wall time a parameter change may take from the player's call to the twin's stepping thread on a loaded
machine (0.19 s seen at load 2.5-3 with a CPU hog on 2 cores; milliseconds on a quiet one)."""


@pytest.mark.slow
def test_it_plays_the_fault_program_as_the_twins_fault_parameters_at_their_times(dds, tmp_path):
    """Issue 14: faults.motor_supply goes to the twin at 1.5 s and back at 2.5 s of its /clock after the reset (the twin
    at TRIP_FACTOR x real time): rotor_states' effort (M_el) of motor 2 is 0 for that second, give or take the
    delivery (SERVICE_LATENCY), and only then, motor 1's is not."""
    scenario = tmp_path / "trip.yaml"
    scenario.write_text(yaml.safe_dump(TRIP))
    domain = dds.domain()
    probe = dds.probe(domain, "fault_probe", topics={"rotor_states": JointState, "/diagnostics": DiagnosticArray})
    twin = dds.process("conveyor_twin", "vibsync_ros.ros.twin_node",
                       ["-p", "rerun:=off", "-p", f"real_time_factor:={TRIP_FACTOR}"], domain, tmp_path)
    player = None
    try:
        probe.spin_until(lambda: probe.messages["rotor_states"], 60.0, "the twin's rotor_states")
        player = dds.process("scenario_player", "vibsync_ros.ros.scenario_player", [], domain, tmp_path,
                             args=[str(scenario)])
        probe.spin_until(lambda: player.process.poll() is not None, 90.0, "the end of the scenario")
        probe.spin_for(0.3)
    finally:
        code = player.stop()[0] if player is not None else None
        twin.stop()
        probe.close()
    log = player.log()
    assert code == 0, log
    assert re.search(r"t = 1\.5\d s: faults motor_supply\[2\] = false \(faults.motor_supply sent\)", log), log
    assert re.search(r"t = 2\.5\d s: faults none \(healthy\) \(faults.motor_supply sent\)", log), log
    states = [(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, *m.velocity, *m.effort)
              for _, m in probe.messages["rotor_states"]]
    stamp, _, _, effort1, effort2 = np.array(states).T
    reset = _reset_time(probe.statuses(SYNC_STATUS_NAME))
    off = stamp[(stamp > reset + 0.05) & (effort2 == 0.0)]
    late = TRIP_FACTOR * SERVICE_LATENCY   # [s] of twin time
    assert 1.45 <= off[0] - reset <= 1.6 + late and abs(off[-1] - off[0] - 1.0) <= late, (reset, off[0], off[-1])
    window = (stamp >= off[0]) & (stamp <= off[-1])
    assert np.all(effort2[window] == 0.0) and np.all(effort1[window] != 0.0)


def test_a_scenario_for_another_preset_says_the_command_to_type():
    """The mismatch message names the conveyor_twin command line: the preset, then what the preset lacks."""
    from vibsync_ros.ros.scenario_player import restart_command
    from vibsync_ros.scenario import load_scenario

    scenario = load_scenario("fig4")                                  # preset table1_4
    conflicts = {"conveyor.k_x": (8.4e5, 1.65e5), "motor.pole_pairs": (2, 2)}
    assert restart_command(scenario, conflicts) == "conveyor_twin --ros-args -p preset:=table1_4"
    conflicts["conveyor.k_y"] = (6.2e4, 1.0e4)                          # not the preset's: an override
    assert restart_command(scenario, conflicts) == (
        "conveyor_twin --ros-args -p preset:=table1_4 -p conveyor.k_y:=10000.0")
