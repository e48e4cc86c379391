"""Plant monitoring over DDS: scenario_player drives the Fig. 7 ramp into conveyor_twin (FIG7_SPEED x
real time); a monitor that sees only /diagnostics and rotor_states observes the state sequence and the
switch speeds that ``vibsync-sim`` gives for the same scenario (issue 5, "Tests and CI")."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from vibsync_ros.model.parameters import to_dict
from vibsync_ros.ros.interface import SYNC_STATUS_NAME
from vibsync_ros.ros.testing.processes import executable
from vibsync_ros.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]

SCENARIO = "fig7"
FIG7_SPEED = "6.0"
"""real_time_factor of the Fig. 7 twin. In free run (30-70x here) the twin publishes rotor_states
faster than a Python monitor on a loaded 2-core machine reads them, and seconds of samples were lost
(the reader's history overflows); at 6x it sleeps between publications and the monitor keeps up."""
SWITCH_SPEED_TOLERANCE = 5.0
"""[rad/s] The player's inputs reach the twin (which does not wait for them) ~0.1-0.5 s of simulated time late
and at chunk
boundaries (not every 10 ms as in vibsync-sim). Away from resonances the switches agree within 1.5 rad/s;
the loss of lock near the x resonance (~99 rad/s) is sensitive to such differences (seen: 99.6-104.2
against 100.7)."""
RELOCK_TOLERANCE = 8.0
"""[rad/s] Relocking after slipping depends on the slip phase at which the ramp meets the capture range
(seen: 93.7-99.2 against 96.0)."""
SPEED_WINDOW = 0.5
"""[s] of twin time before a switch over which rotor_states are averaged: removes the ripple at twice the
rotor speed, and the speeds that part once slipping has begun."""


MAX_SAMPLE_GAP = 2.0
"""[s] of twin time: the oldest rotor_states sample that may stand for the speed at a switch (the
Fig. 7 ramp slows the rotors by 1 rad/s in that time)."""


def new_state(change: tuple) -> str:
    """The new state of a change: (new, speed) from vibsync-sim, (old, new, speed, speed) from the monitor."""
    return change[0 if len(change) == 2 else 1]


def vibsync_sim_changes(dds, tmp_path) -> list[tuple[str, float]]:
    """(new state, mean rotor speed [rad/s]) of every state change vibsync-sim reports for the scenario."""
    summary = tmp_path / "summary.json"
    command = executable("vibsync-sim", "vibsync_ros.sim_cli") + [SCENARIO, "--json", str(summary), "--quiet"]
    subprocess.run(command, check=True, cwd=REPO, env=dds.environment(0), timeout=600)
    return [(change["to"], change["omega"]) for change in json.loads(summary.read_text())["state_changes"]]


def speed_before(stamps: np.ndarray, speeds: np.ndarray, stamp: float) -> float:
    """Mean rotor speed over SPEED_WINDOW before ``stamp``; the last one before it if none fell in the window.

    A monitor that falls behind the twin loses rotor_states (FIG7_SPEED); the last sample must then
    be at most MAX_SAMPLE_GAP old.
    """
    window = (stamps > stamp - SPEED_WINDOW) & (stamps <= stamp)
    if window.any():
        return float(np.mean(speeds[window]))
    earlier = np.flatnonzero(stamps <= stamp)
    assert earlier.size and stamp - stamps[earlier[-1]] <= MAX_SAMPLE_GAP, f"no rotor_states near t = {stamp} s"
    return float(speeds[earlier[-1]])


def stamp_seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


class PlantMonitor:
    """What a plant's monitoring sees: the synchronization diagnostics and the rotor states."""

    def __init__(self, dds, domain_id: int):
        self.dds, self.domain_id = dds, domain_id
        self.probe = dds.probe(domain_id, "plant_monitor",
                               topics={"/diagnostics": DiagnosticArray, "rotor_states": JointState})

    def watch(self, tmp_path, twin_arguments: list[str], player_arguments: list[str], player_args=(),
              timeout: float = 120.0) -> tuple:
        """Start the twin, then the player once the twin's diagnostics arrive; watch until the player ends.

        Returns the player's and the twin's RosProcess and their exit codes (player, twin).
        """
        domain = self.domain_id
        twin = self.dds.process("conveyor_twin", "vibsync_ros.ros.twin_node", ["-p", "rerun:=off", *twin_arguments],
                                domain, tmp_path)
        player = None
        try:
            self.probe.spin_until(lambda: self.probe.statuses(SYNC_STATUS_NAME), 60.0, "the twin's diagnostics")
            player = self.dds.process("scenario_player", "vibsync_ros.ros.scenario_player", player_arguments, domain,
                                      tmp_path, args=list(player_args))
            self.probe.spin_until(lambda: player.process.poll() is not None, timeout, "the end of the scenario")
            self.probe.spin_for(0.5)
        finally:
            player_code = player.stop()[0] if player is not None else None
            twin_code, _ = twin.stop()
            self.probe.close()
        return player, twin, (player_code, twin_code)

    def statuses(self) -> list[dict]:
        """The synchronization diagnostics since the last reset (it shows as sim_time_s going back)."""
        statuses = self.probe.statuses(SYNC_STATUS_NAME)
        times = [float(s["sim_time_s"]) for s in statuses]
        since_reset = max([i for i in range(1, len(times)) if times[i] < times[i - 1]], default=0)
        return statuses[since_reset:]

    def state_changes(self) -> list[tuple[str, str, float, float]]:
        """(old state, new state, mean rotor speed of rotor_states just before the switch [rad/s], omega_rad_s of the
        diagnostic [rad/s]) of every state change since the last reset."""
        statuses = self.statuses()
        stamps, speeds = self.rotor_speeds()
        changes = []
        for previous, status in zip(statuses, statuses[1:]):
            if status["state"] != previous["state"]:
                changes.append((previous["state"], status["state"], speed_before(stamps, speeds, status["stamp"]),
                                float(status["omega_rad_s"])))
        return changes

    def rotor_speeds(self) -> tuple[np.ndarray, np.ndarray]:
        """Stamps [s] and mean rotor speeds [rad/s] of every rotor_states message."""
        messages = [m for _, m in self.probe.messages["rotor_states"]]
        return (np.array([stamp_seconds(m.header.stamp) for m in messages]),
                np.array([np.mean(m.velocity) for m in messages]))


@pytest.mark.slow
def test_the_monitor_sees_the_fig7_switches_that_vibsync_sim_gives(dds, tmp_path, without_relocks):
    expected = vibsync_sim_changes(dds, tmp_path)
    scenario = load_scenario(SCENARIO)
    assert len(expected) >= 3, f"vibsync-sim reports too few state changes to compare: {expected}"
    monitor = PlantMonitor(dds, dds.domain())
    parameter_file = tmp_path / "fig7_parameters.yaml"
    parameter_file.write_text(yaml.safe_dump(to_dict(scenario.parameters)))
    player, twin, (player_code, twin_code) = monitor.watch(
        tmp_path, ["-p", f"real_time_factor:={FIG7_SPEED}", "-p", f"parameter_file:={parameter_file}"], [],
        player_args=[SCENARIO], timeout=900.0)
    assert player_code == 0, player.log()
    assert twin_code == 0, twin.log()
    observed, expected = without_relocks(monitor.state_changes(), new_state), without_relocks(expected, new_state)
    assert [new for _, new, *_ in observed] == [state for state, _ in expected], (observed, expected)
    for (old, new, rotor_speed, diagnostic_speed), (_, sim_speed) in zip(observed, expected):
        tolerance = RELOCK_TOLERANCE if old == "unsynchronized" else SWITCH_SPEED_TOLERANCE
        for speed in (rotor_speed, diagnostic_speed):
            assert speed == pytest.approx(sim_speed, abs=tolerance), (old, new, observed, expected)


MAX_LAG = 8.0
"""[s] of simulated time that the player's inputs may reach a free-running twin late: that twin does not
wait for the player, so the player's delay in wall time counts times the twin's speed (seen: 0.1-0.7 s
at 13x; 1.9-2.8 s at 35-65x on a quiet machine, once more than 4 s in a full test run). Following the
wall clock instead of /clock would make them late by (real-time factor - 1) x the scenario time, 20 s x
35 here and more: far beyond this bound."""
SHORT_SCENARIO = """\
preset: table1_7a_7e
duration: {duration}
setpoint:
  - {{type: step, t: 0.0, omega_s: 100.0}}
  - {{type: ramp, t0: 0.2, t1: {ramp_end}, omega_s: 120.0}}
loads:
  delta_m_load:
    - {{type: step, t: 0.5, value: 0.1}}
"""


def play_short_scenario(dds, tmp_path, real_time_factor: str, duration: float):
    """Twin (case A) at ``real_time_factor``, a player on a short ramp; returns (player, codes, sync statuses)."""
    path = tmp_path / "short.yaml"
    path.write_text(SHORT_SCENARIO.format(duration=duration, ramp_end=0.8 * duration))
    monitor = PlantMonitor(dds, dds.domain())
    player, _, codes = monitor.watch(tmp_path, ["-p", f"real_time_factor:={real_time_factor}",
                                                "-p", "preset:=table1_7a_7e",
                                                "-p", "diagnostic_period:=0.1"], ["-p", f"scenario:={path}"])
    return player, codes, monitor.statuses(), load_scenario(path)


@pytest.mark.slow
def test_the_player_follows_the_twins_clock_in_free_run(dds, tmp_path):
    player, codes, statuses, scenario = play_short_scenario(dds, tmp_path, "0.0", 20.0)
    assert codes == (0, 0), player.log()
    assert "done at t = 20 s" in player.log()
    # The setpoint the twin holds is the (rising) program at its model time, never early, at most MAX_LAG late.
    for status in statuses[1:]:
        t, setpoint = float(status["sim_time_s"]), float(status["setpoint_rad_s"])
        assert scenario.setpoint_at(max(0.0, t - MAX_LAG)) - 1e-9 <= setpoint <= scenario.setpoint_at(t) + 1e-9, t
    assert float(statuses[-1]["setpoint_rad_s"]) == pytest.approx(120.0)
    assert float(statuses[-1]["delta_m_load_nm"]) == pytest.approx(0.1)


@pytest.mark.slow
def test_the_player_follows_the_wall_clock_when_the_twin_runs_in_real_time(dds, tmp_path):
    player, codes, statuses, scenario = play_short_scenario(dds, tmp_path, "1.0", 2.0)
    assert codes == (0, 0), player.log()
    assert float(statuses[-1]["setpoint_rad_s"]) == pytest.approx(120.0)
    assert float(statuses[-1]["delta_m_load_nm"]) == pytest.approx(0.1)
    # Real time: the twin's model time when the player ended covers the scenario's 2 s.
    assert float(statuses[-1]["sim_time_s"]) >= 2.0


@pytest.mark.slow
def test_the_player_refuses_a_twin_whose_read_only_parameters_differ(dds, tmp_path):
    domain = dds.domain()
    twin = dds.process("conveyor_twin", "vibsync_ros.ros.twin_node", ["-p", "rerun:=off", "-p", "conveyor.m_k:=80.0"],
                       domain,
                       tmp_path)
    try:
        player = dds.process("scenario_player", "vibsync_ros.ros.scenario_player", [], domain, tmp_path, args=["fig7"])
        code = player.process.wait(60.0)
    finally:
        twin.stop()
    assert code == 1
    assert "conveyor.m_k = 80.0 (scenario: 77.34)" in player.log()


def test_the_player_names_the_shipped_scenarios_for_an_unknown_one(dds, tmp_path):
    player = dds.process("scenario_player", "vibsync_ros.ros.scenario_player", [], dds.domain(), tmp_path,
                         args=["no_such_scenario"])
    assert player.process.wait(60.0) == 2
    assert "unknown scenario 'no_such_scenario'" in player.log() and "fig7" in player.log()
