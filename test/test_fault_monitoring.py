"""Faults over ROS (issue 14 §1 node, §3 second bullet), with the real executables over real DDS.

The twin's faults are run-time parameters faults.<field> with descriptors, checked like the rest; a
change builds analysis tables only where the analysis reads it (an unbalance). The synchronization
status names an active fault and, for a supply loss, the maintenance margin at the current speed.
As a plant would test its monitoring: the real twin (REAL_TIME_FACTOR), the real scenario_player
playing the shipped motor_trip and then motor_trip_overload into it, the real sync_monitor on the
twin's trough/imu, and a probe recording /diagnostics. While motor 2 has no supply (20-40 s of each
scenario) the twin's status names the fault; the monitor stays desired through the maintained trip
and reports the change (not desired) in the one that is not.
"""
from __future__ import annotations

import math
import re

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters
from rclpy.parameter import Parameter as RclpyParameter

from vibsync_ros.model import analysis
from vibsync_ros.ros.interface import SYNC_STATUS_NAME
from vibsync_ros.scenario import load_scenario

REAL_TIME_FACTOR = "6.0"
"""As in test_sync_monitor.py: faster, a Python reader on a loaded 2-core machine falls behind."""
MONITOR = "/sync_monitor: synchronization"
TRIP = 20.0
"""[s] of scenario time: motor 2 loses its supply (both scenarios; it gets it back at 40 s)."""
SETTLE = 1.5
"""[s] of twin time after a fault step before its effects are judged (the player's input arrives ~0.1-0.7 s late,
the monitor reports a new state after its window and state_hold)."""
FAULTS = {"faults.motor_supply": (ParameterType.PARAMETER_BOOL_ARRAY, "true or false"),
          "faults.bearing_loss": (ParameterType.PARAMETER_DOUBLE_ARRAY, "[0, 10]"),
          "faults.unbalance_factor": (ParameterType.PARAMETER_DOUBLE_ARRAY, "(0, 5]"),
          "faults.rated_torque_factor": (ParameterType.PARAMETER_DOUBLE_ARRAY, "[0.1, 10]"),
          "faults.rated_slip_factor": (ParameterType.PARAMETER_DOUBLE_ARRAY, "[0.1, 10]")}
"""The fault parameters, their type and the allowed range of each rotor's value."""


def bools(name: str, values) -> Parameter:
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_BOOL_ARRAY,
                                                     bool_array_value=list(values)))


def doubles(name: str, values) -> Parameter:
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                                     double_array_value=list(values)))


def test_fault_parameters_are_described_checked_and_named_by_the_diagnostic(conveyor_twin):
    """As ros2 param describe / set would: each fault parameter is a run-time array with its unit and range; bad
    values are refused with the parameter and the range; motor 2 off at 50 Hz makes the status WARN, naming the
    fault and the static maintenance margin (+1.57 N m, analysis.maintenance_margin) beside the look-ahead's (pending
    or made: docs/predictions.md); healthy again, the status says none.
    Driven with the test kit (docs/testing.md): its handle trips and restores the motor."""
    twin = conveyor_twin(real_time_factor=5.0)
    probe = twin.bench.probe
    twin.wait_for_state("desired", 60.0)
    reply = probe.call(DescribeParameters, "/conveyor_twin/describe_parameters",
                       DescribeParameters.Request(names=list(FAULTS)))
    for descriptor in reply.descriptors:
        kind, allowed = FAULTS[descriptor.name]
        assert descriptor.type == kind and not descriptor.read_only, descriptor
        assert "per rotor (1, 2), each allowed " + allowed in descriptor.description, descriptor.description
    refused = probe.set_parameters(bools("faults.motor_supply", [True, False, True]),
                                   doubles("faults.bearing_loss", [0.0, 20.0]),
                                   doubles("faults.unbalance_factor", [1.0, math.nan]),
                                   doubles("faults.rated_torque_factor", [0.05, 1.0]),
                                   doubles("faults.motor_supply", [1.0, 0.0]))
    assert [r.successful for r in refused] == [False] * 5
    assert "faults.motor_supply = [True, False, True]: expected 2 values (rotor 1, rotor 2)" in refused[0].reason
    assert "faults.bearing_loss[2] = 20.0 is out of range: allowed [0, 10] N m s/rad" in refused[1].reason
    assert "faults.unbalance_factor[2] = nan is out of range: allowed (0, 5] 1" in refused[2].reason
    assert "faults.rated_torque_factor[1] = 0.05 is out of range: allowed [0.1, 10] 1" in refused[3].reason
    assert "BOOL_ARRAY" in refused[4].reason            # rclpy's own type check (it names no parameter)
    twin.trip(2)
    tripped = twin.wait_for_status(lambda status: status["active_faults"] is not None, 30.0, "a fault")
    assert tripped["active_faults"] == "motor_supply[2] = false" and tripped["level"] == DiagnosticStatus.WARN[0]
    assert tripped["state"] == "desired"
    assert tripped["static_maintenance_margin_nm"] == pytest.approx(1.57, abs=0.05)
    expected = (r"; fault: motor_supply\[2\] = false \(rotor 2 (in step through the trough; look-ahead pending|"
                r"kept in step through the trough: maintenance margin \+1\.\d+ N m by look-ahead), "
                r"static \+1\.5\d N m\)$")
    assert re.search(expected, tripped["message"]), tripped["message"]
    twin.restore(2)
    healthy = twin.wait_for_status(lambda status: status["active_faults"] is None, 30.0, "no fault")
    assert healthy["static_maintenance_margin_nm"] is None and "fault" not in healthy["message"]


def test_a_fault_change_builds_analysis_tables_only_for_an_unbalance(twin_in_process):
    """A trip, a bearing loss and motor factors are outside the analysis (estimator.analysis_parameters): no tables
    at all; an unbalance changes the vibrators' masses: tables built off the stepping thread."""
    node, builds = twin_in_process.node, twin_in_process.builds
    at_start = len(builds)
    for name, value in (("faults.motor_supply", [True, False]), ("faults.bearing_loss", [0.0, 0.01]),
                        ("faults.rated_torque_factor", [1.0, 0.97]), ("faults.rated_slip_factor", [1.05, 1.0])):
        assert node.set_parameters([RclpyParameter(name, value=value)])[0].successful
    twin_in_process.served()                                  # the stepping thread has applied them
    assert node.stepper.tables_wanted is twin_in_process.wanted_at_start and len(builds) == at_start, builds
    assert node.parameters.faults.active() == ("motor_supply[2] = false", "bearing_loss[2] = 0.01 N m s/rad",
                                               "rated_torque_factor[2] = 0.97 1", "rated_slip_factor[1] = 1.05 1")
    assert node.set_parameters([RclpyParameter("faults.unbalance_factor", value=[1.0, 1.2])])[0].successful
    assert twin_in_process.wait_for_a_build(at_start) == ["conveyor_twin_analysis"]


def _play(dds, probe, domain: int, tmp_path, scenario: str) -> tuple[float, int, str]:
    """Play ``scenario`` into the running twin: (the twin's time at its reset [s], the player's exit code, its log)."""
    before = len(probe.statuses(SYNC_STATUS_NAME))
    player = dds.process("scenario_player", "vibsync_ros.ros.scenario_player", [], domain, tmp_path, args=[scenario])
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


def _fault_windows(statuses: list[dict], reset: float) -> tuple[list[dict], list[dict], float]:
    """The twin's statuses of the scenario started at stamp ``reset``, split where its first fault step shows:
    (from SETTLE after the first status with the fault to the first without it again, from SETTLE after that
    to the end; the stamp of the first status with the fault). Anchored on what the twin reports, not on the
    scenario's clock: the player applies a step when its own pace reaches it, later on a loaded machine."""
    segment, last = [], -math.inf
    for status in sorted((s for s in statuses if s["stamp"] >= reset - 1e-6), key=lambda s: s["stamp"]):
        t = float(status["sim_time_s"])
        if t < last:                                    # the next reset: another scenario
            break
        last = t
        segment.append(status)
    seen = [(s["sim_time_s"], s["active_faults"]) for s in segment]
    trip = next((s["stamp"] for s in segment if s["active_faults"] != "none"), None)
    assert trip is not None, seen
    back = next((s["stamp"] for s in segment if s["stamp"] > trip and s["active_faults"] == "none"), None)
    assert back is not None, seen
    return ([s for s in segment if trip + SETTLE <= s["stamp"] < back],
            [s for s in segment if s["stamp"] >= back + SETTLE], trip)


@pytest.fixture(scope="module")
def trips(dds, tmp_path_factory):
    """Twin and monitor started once; motor_trip, then motor_trip_overload played. Statuses and reset times."""
    tmp_path = tmp_path_factory.mktemp("fault_monitoring")
    domain = dds.domain()
    probe = dds.probe(domain, "plant_monitor", topics={"/diagnostics": DiagnosticArray})
    twin = dds.process("conveyor_twin", "vibsync_ros.ros.twin_node",
                       ["-p", "rerun:=off", "-p", f"real_time_factor:={REAL_TIME_FACTOR}"], domain, tmp_path)
    monitor = dds.process("sync_monitor", "vibsync_ros.ros.sync_monitor",
                          ["-p", "qos_overrides./trough/imu.subscription.reliability:=reliable"], domain, tmp_path)
    runs = {}
    try:
        probe.spin_until(lambda: probe.statuses(SYNC_STATUS_NAME) and probe.statuses(MONITOR), 60.0,
                         "the twin's and the monitor's diagnostics")
        for scenario in ("motor_trip", "motor_trip_overload"):
            runs[scenario] = _play(dds, probe, domain, tmp_path, scenario)
        end = runs["motor_trip_overload"][0] + 60.0
        probe.spin_until(lambda: probe.statuses(MONITOR)[-1]["stamp"] >= end, 60.0, "the monitor's status at the end")
    finally:
        codes = {"monitor": monitor.stop()[0]}   # while the twin's samples still arrive, as a plant stops it
        codes["twin"] = twin.stop()[0]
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
    during, back, _ = _fault_windows(trips["twin"], reset)
    assert {s["active_faults"] for s in during} == {"motor_supply[2] = false"}
    assert_static_margin_is_the_analysis(during, "motor_trip")
    # the look-ahead's margin (1.2 N m), or, until it has delivered, pending: how many statuses come before it
    # depends on the machine's load (at factor 6 on 2 loaded cores 0 and 7 of 18 were seen), not on the twin
    # (on a loaded machine it may not deliver within the window at all: test_trip_status holds its value)
    kept = [s for s in during if s["maintenance_margin_nm"] != "none"]
    delivered = during.index(kept[0]) if kept else len(during)
    assert all(s["maintenance_margin_nm"] != "none" for s in during[delivered:]), [s["message"] for s in during]
    wrong = [s for s in kept if float(s["maintenance_margin_nm"]) <= 1.0 or not re.search(
        r"\(rotor 2 kept in step through the trough: maintenance margin \+1\.\d+ N m by look-ahead, "
        r"static \+1\.5\d N m\)$", s["message"])]
    wrong += [s for s in during if s not in kept and not re.search(r"look-ahead pending, static \+1\.5\d N m\)$",
                                                                   s["message"])]
    assert not wrong, wrong
    assert {s["active_faults"] for s in back} == {"none"}


def assert_static_margin_is_the_analysis(statuses: list[dict], scenario: str) -> None:
    """Each reported static maintenance margin is analysis.MaintenanceTable's at the rotor speeds reported with
    it (omega1_rad_s, omega2_rad_s): load-independent, where a fixed window of time is not (rotor 1 dips below
    152 rad/s, where the margin is positive, while rotor 2 slips)."""
    parameters, table = load_scenario(scenario).parameters_at(TRIP + SETTLE), analysis.MaintenanceTable()
    assert statuses
    for s in statuses:
        speeds = (float(s["omega1_rad_s"]), float(s["omega2_rad_s"]))
        expected = table.margin(parameters, speeds, (0.0, 0.0))
        assert float(s["static_maintenance_margin_nm"]) == pytest.approx(expected, abs=2e-3), s


@pytest.mark.slow
def test_the_monitor_reports_the_change_when_the_tripped_vibrator_falls_out_of_step(trips):
    reset, code, log = trips["runs"]["motor_trip_overload"]
    assert code == 0, log
    during, back, trip = _fault_windows(trips["twin"], reset)
    before = _between(trips["monitor"], reset + 10.0, trip)
    assert {s["state"] for s in before} == {"desired"}
    changed, twin_changed = (next(s["stamp"] for s in _between(trips[source], trip, reset + 60.0)
                                  if s["state"] != "desired") for source in ("monitor", "twin"))
    print(f"\nmotor_trip_overload: the monitor leaves desired {changed - trip:.2f} s after the twin reports the "
          f"trip (the twin's state: {twin_changed - trip:.2f} s); states after it: "
          f"{sorted({s['state'] for s in _between(trips['monitor'], changed, reset + 60.0)})}")
    after = _between(trips["monitor"], trip + SETTLE + 1.0, reset + 60.0)
    assert len(after) > 30 and "desired" not in {s["state"] for s in after}, [s["state"] for s in after]
    assert "unsynchronized" in {s["state"] for s in after}
    assert {s["state"] for s in during + back} == {"unsynchronized"}
    assert {s["active_faults"] for s in during} == {"motor_supply[2] = false, bearing_loss[2] = 0.012 N m s/rad"}
    wrong = [s for s in during if s["maintenance_margin_nm"] != "none"
             or not s["message"].endswith("(rotor 2 out of step: the trough does not keep it)")]
    assert not wrong, wrong                                               # no margin while it slips (issue 18 §6)
    assert_static_margin_is_the_analysis(during, "motor_trip_overload")
    # rotor 2 hangs from 20.65 s; rotor 1 alone runs near its 157 rad/s, where the trough cannot keep rotor 2
    # in step (the static margin is positive only below ~152 rad/s, which rotor 1 passes while rotor 2 slips)
    alone = [s for s in during if float(s["omega1_rad_s"]) > 153.0]
    assert len(alone) > len(during) / 2 and all(float(s["static_maintenance_margin_nm"]) < 0.0 for s in alone)
    assert {s["active_faults"] for s in back} == {"none"}
    assert trips["codes"] == {"monitor": 0, "twin": 0}, trips["logs"]
