"""Motor trips as a plant would test its monitoring (issue 14 §3, second bullet), over real DDS.

The real twin (REAL_TIME_FACTOR), the real scenario_player playing the shipped motor_trip and then
motor_trip_overload into it, and the real sync_monitor on the twin's trough/imu; a probe records
/diagnostics. While motor 2 has no supply (20-40 s of each scenario) the twin's synchronization status
names the fault and, for the supply loss, the maintenance margin at its speed. The monitor stays
desired through the maintained trip and reports the change (not desired) in the one that is not.
"""
from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray

from ros_probe import Probe, RosProcess, unique_domain_id

from vibsync_ros.ros_interface import SYNC_STATUS_NAME

REAL_TIME_FACTOR = "6.0"
"""As in test_sync_monitor.py: faster, a Python reader on a loaded 2-core machine falls behind."""
MONITOR = "sync_monitor: synchronization"
TRIP, BACK = 20.0, 40.0
"""[s] of scenario time: motor 2 loses its supply and gets it back (both scenarios)."""
SETTLE = 1.5
"""[s] of twin time after a fault step before its effects are judged (the player's input arrives ~0.1-0.7 s late,
the monitor reports a new state after its window and state_hold)."""


def _play(probe: Probe, domain: int, tmp_path, scenario: str) -> tuple[float, int, str]:
    """Play ``scenario`` into the running twin: (the twin's time at its reset [s], the player's exit code, its log)."""
    before = len(probe.statuses(SYNC_STATUS_NAME))
    player = RosProcess("scenario_player", "vibsync_ros.scenario_player", [], domain, tmp_path, args=[scenario])
    try:
        probe.spin_until(lambda: player.process.poll() is not None, 300.0, f"the end of {scenario}")
    finally:
        code = player.stop()[0]
    statuses = probe.statuses(SYNC_STATUS_NAME)[before:]
    times = [float(s["sim_time_s"]) for s in statuses]
    reset = next(i for i in range(1, len(times)) if times[i] < times[i - 1])
    return statuses[reset]["stamp"] - float(statuses[reset]["sim_time_s"]), code, player.log()


def _between(statuses: list[dict], start: float, end: float) -> list[dict]:
    return [s for s in statuses if start <= s["stamp"] <= end]


@pytest.fixture(scope="module")
def trips(tmp_path_factory):
    """Twin and monitor started once; motor_trip, then motor_trip_overload played. Statuses and reset times."""
    tmp_path = tmp_path_factory.mktemp("fault_monitoring")
    domain = unique_domain_id()
    probe = Probe(domain, "plant_monitor", topics={"/diagnostics": DiagnosticArray})
    twin = RosProcess("conveyor_twin", "vibsync_ros.node",
                      ["-p", "rerun:=off", "-p", f"real_time_factor:={REAL_TIME_FACTOR}"], domain, tmp_path)
    monitor = RosProcess("sync_monitor", "vibsync_ros.sync_monitor",
                         ["-p", "qos_overrides./trough/imu.subscription.reliability:=reliable"], domain, tmp_path)
    runs = {}
    try:
        probe.spin_until(lambda: probe.statuses(SYNC_STATUS_NAME) and probe.statuses(MONITOR), 60.0,
                         "the twin's and the monitor's diagnostics")
        for scenario in ("motor_trip", "motor_trip_overload"):
            runs[scenario] = _play(probe, domain, tmp_path, scenario)
        end = runs["motor_trip_overload"][0] + 60.0
        probe.spin_until(lambda: probe.statuses(MONITOR)[-1]["stamp"] >= end, 60.0, "the monitor's status at the end")
    finally:
        codes = {"monitor": monitor.stop()[0], "twin": twin.stop()[0]}
        probe.close()
    return dict(runs=runs, twin=probe.statuses(SYNC_STATUS_NAME), monitor=probe.statuses(MONITOR), codes=codes,
                logs={"twin": twin.log(), "monitor": monitor.log()})


@pytest.mark.slow
def test_the_monitor_stays_desired_while_the_tripped_vibrator_is_maintained(trips):
    reset, code, log = trips["runs"]["motor_trip"]
    assert code == 0, log
    judged = _between(trips["monitor"], reset + 10.0, reset + 60.0)
    assert len(judged) > 40 and {s["state"] for s in judged} == {"desired"}, [s["state"] for s in judged]
    twin = _between(trips["twin"], reset + 10.0, reset + 60.0)
    assert {s["state"] for s in twin} == {"desired"}


@pytest.mark.slow
def test_the_monitor_reports_the_change_when_the_tripped_vibrator_falls_out_of_step(trips):
    reset, code, log = trips["runs"]["motor_trip_overload"]
    assert code == 0, log
    before = _between(trips["monitor"], reset + 10.0, reset + TRIP)
    assert {s["state"] for s in before} == {"desired"}
    after = _between(trips["monitor"], reset + TRIP + SETTLE + 1.0, reset + 60.0)
    assert len(after) > 30 and "desired" not in {s["state"] for s in after}, [s["state"] for s in after]
    assert "unsynchronized" in {s["state"] for s in after}
    twin = _between(trips["twin"], reset + TRIP + SETTLE, reset + 60.0)
    assert {s["state"] for s in twin} == {"unsynchronized"}
    assert trips["codes"] == {"monitor": 0, "twin": 0}, trips["logs"]
