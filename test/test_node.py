"""The conveyor_twin node over real DDS: the real entry point as a subprocess, a probe node in-process.

Issue 5, "Tests and CI". Long simulated times run at real_time_factor 0 (free run), except where a
test needs every sample: a free-running twin publishes faster than the probe reads on a loaded machine.
"""
from __future__ import annotations

import math
import signal
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from vibsync_ros.model.estimator import MOTIONS
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.ros.interface import SIM_STATUS_NAME, SYNC_STATUS_NAME
from vibsync_ros.ros.testing.probe import assert_all_finite, double, stamp_seconds

REPO = Path(__file__).resolve().parents[1]

CASE_A = "table1_7a_7e"
"""Fig. 9 case A: soft suspension, desired at 157 rad/s, M_sync,max = 0.54 N m (eq 4.3, docs/model.md)."""
PRESET = load_preset(CASE_A)
GRAVITY = 9.80665


@pytest.fixture(scope="module")
def started_twin(dds, tmp_path_factory):
    """Case A, free run, started once for the synchronization and input tests (each uses it as ``running_twin``)."""
    twin = dds.twin(tmp_path_factory.mktemp("twin"), ["-p", "real_time_factor:=0.0", "-p", f"preset:={CASE_A}"])
    yield twin
    code, _ = twin.stop()
    assert code == 0


@pytest.fixture
def running_twin(started_twin):
    """The module's twin in one known state for every test, whatever ran before it: the parameters a test may
    change back at the preset's values, then reset (rotors at rest, setpoint and loads from the parameters),
    and the first status after the reset received."""
    probe = started_twin.probe
    assert probe.set_parameters(double("inverter.ramp_down", PRESET.inverter.ramp_down))[0].successful
    received = len(probe.messages["/diagnostics"])
    assert probe.reset().success

    def reset_seen():
        return any(status.name == SYNC_STATUS_NAME and float(value(status, "sim_time_s")) < 0.5
                   for _, array in probe.messages["/diagnostics"][received:] for status in array.status)
    probe.spin_until(reset_seen, 30.0, "the first status after the reset")
    return started_twin


def value(status, key: str) -> str:
    """The value of ``key`` in a DiagnosticStatus."""
    return next(kv.value for kv in status.values if kv.key == key)


def ramp_slope(times, speeds, low, high) -> float:
    """Least-squares slope [rad/s^2] of the speed while it runs between ``low`` and ``high``."""
    inside = (speeds > low) & (speeds < high)
    assert inside.sum() > 10, "too few samples on the ramp"
    return float(np.polyfit(times[inside], speeds[inside], 1)[0])


@pytest.mark.slow
def test_rotor_speeds_follow_a_setpoint_step_at_the_inverter_ramp(dds, tmp_path):
    """--params-file sets ramp_up 50, ramp_down 20 rad/s^2 and a 0 setpoint; steps 0 -> 150 -> 80 rad/s.

    The soft suspension of case A (table1_7a_7e) keeps every body resonance below 40 rad/s, so the
    rotors are not held at a resonance on the way (the stiff default preset holds them near 99 rad/s).
    """
    params = tmp_path / "twin.yaml"
    params.write_text("conveyor_twin:\n  ros__parameters:\n    real_time_factor: 4.0\n    preset: table1_7a_7e\n"
                      "    inverter: {ramp_up: 50.0, ramp_down: 20.0, omega_setpoint: 0.0}\n")
    twin = dds.twin(tmp_path, ["--params-file", str(params)])
    probe = twin.probe
    try:
        probe.spin_until(lambda: probe.messages["trough/imu"], 30.0, "the first IMU message")
        imu = probe.messages["trough/imu"][0][1]
        # At rest the virtual accelerometer reads the specific force -g = (0, 0, +g) (REP-145), level.
        a = imu.linear_acceleration
        assert (a.x, a.y, a.z) == pytest.approx((0.0, 0.0, GRAVITY), abs=1e-9)
        assert imu.orientation.w == pytest.approx(1.0)
        probe.spin_until(lambda: probe.latest("rotor_states") is not None, 30.0, "the first rotor_states")
        assert probe.latest("rotor_states").name == ["vibrator_1", "vibrator_2"]

        probe.wait_for_subscribers("speed_setpoint")
        probe.publish("speed_setpoint", 150.0)
        probe.spin_until(lambda: min(probe.latest("rotor_states").velocity) > 145.0, 60.0, "rotors near 150 rad/s")
        up = len(probe.messages["rotor_states"])
        probe.spin_for(1.0)
        probe.publish("speed_setpoint", 80.0)
        probe.spin_until(lambda: max(probe.latest("rotor_states").velocity) < 82.0, 60.0, "rotors near 80 rad/s")
        probe.spin_for(1.0)
    finally:
        code, _ = twin.stop()
    assert code == 0
    states = [m for _, m in probe.messages["rotor_states"]]
    times = np.array([stamp_seconds(m) for m in states])
    speeds = np.array([m.velocity for m in states])
    assert np.all(np.diff(times) > 0)
    for rotor in range(2):
        rising = ramp_slope(times[:up], speeds[:up, rotor], 60.0, 140.0)
        falling = ramp_slope(times[up:], speeds[up:, rotor], 90.0, 140.0)
        assert rising == pytest.approx(50.0, rel=0.05)
        assert falling == pytest.approx(-20.0, rel=0.05)
    # The rotor settles just below the synchronous speed (small no-load slip of the Kloss motor).
    assert speeds[-1] == pytest.approx([80.0, 80.0], rel=0.01)
    positions = np.array([m.position for m in states])
    assert np.all((positions >= -math.pi) & (positions < math.pi))
    assert_all_finite(probe)


def test_reaches_the_desired_state_and_the_diagnostic_says_ok(running_twin):
    status = running_twin.wait_for_state("desired")
    probe = running_twin.probe
    nominal = PRESET.inverter.omega_setpoint

    def settled_ok():
        last = probe.statuses(SYNC_STATUS_NAME)[-1]
        return (last["level"] == DiagnosticStatus.OK and abs(float(last["omega_rad_s"]) - nominal) < 0.01 * nominal
                and last)

    ok = probe.spin_until(settled_ok, 60.0, "level OK at the nominal speed")
    assert ok["state"] == ok["predicted_state"] == "desired"
    assert float(ok["setpoint_rad_s"]) == pytest.approx(PRESET.inverter.omega_setpoint)
    assert float(ok["margin_nm"]) > 0.0
    # alpha = pi: the desired, conveying state (docs/model.md); no load, so no phase lag. The newest phase the
    # probe has read may be older than the OK status (a free-running twin publishes fast): wait for one.
    probe.spin_until(lambda: abs(math.remainder(probe.latest("phase_difference").data - math.pi, 2 * math.pi)) < 0.2,
                     30.0, "alpha near pi")
    assert status["state"] == "desired"
    # The IMU at P = C reads the acceleration of C minus gravity, in body axes (rotations ~1e-4 rad).
    accel = {stamp_seconds(m): m.accel.linear for _, m in probe.messages["trough/accel"][-50:]}
    for _, imu in probe.messages["trough/imu"][-50:]:
        linear = accel.get(stamp_seconds(imu))
        if linear is not None:
            a = imu.linear_acceleration
            assert (a.x, a.y, a.z) == pytest.approx((linear.x, linear.y, linear.z + GRAVITY), abs=0.02)
    sim = probe.statuses(SIM_STATUS_NAME)[-1]
    assert sim["real_time_factor_target"] == "as fast as possible"
    assert float(sim["sim_time_s"]) > 5.0
    assert_all_finite(probe)


def test_out_of_range_parameters_are_rejected_with_a_reason(running_twin):
    probe = running_twin.probe
    negative, too_fast, read_only, good = probe.set_parameters(double("inverter.ramp_up", -1.0)) + \
        probe.set_parameters(double("inverter.omega_setpoint", 1000.0)) + \
        probe.set_parameters(double("conveyor.m_k", 50.0)) + \
        probe.set_parameters(double("inverter.ramp_down", 40.0))
    assert not negative.successful and "inverter.ramp_up" in negative.reason
    assert not too_fast.successful
    assert "inverter.omega_setpoint" in too_fast.reason and "188.496" in too_fast.reason
    assert not read_only.successful and "read-only" in read_only.reason
    assert good.successful


def test_a_non_finite_setpoint_is_rejected_and_the_twin_carries_on(running_twin):
    probe = running_twin.probe
    for topic in ("speed_setpoint", "load_torques", "load_torque"):
        probe.wait_for_subscribers(topic)
    for bad in (math.nan, math.inf, -5.0):
        probe.publish("speed_setpoint", bad)
    probe.publish("load_torques", [0.1, 0.2, 0.3])
    probe.publish("load_torque", math.nan)
    texts = ("speed_setpoint = nan rad/s", "speed_setpoint = inf rad/s", "speed_setpoint = -5.0 rad/s",
             "load_torques", "load_torque: delta_m_load = nan N m is out of range: allowed [-1000, 1000] N m")
    probe.spin_until(lambda: all(probe.rosout_containing(text) for text in texts), 20.0, "five rejections")
    for text in texts[:3]:
        assert "allowed [0, 188.496] rad/s" in probe.rosout_containing(text)[0]
    assert "expected 2" in probe.rosout_containing("load_torques")[0]
    count = len(probe.messages["rotor_states"])
    probe.spin_until(lambda: len(probe.messages["rotor_states"]) > count + 100, 30.0, "more rotor states")
    last = probe.statuses(SYNC_STATUS_NAME)[-1]
    assert float(last["setpoint_rad_s"]) == pytest.approx(PRESET.inverter.omega_setpoint)
    probe.publish("speed_setpoint", 150.0)
    probe.spin_until(lambda: float(probe.statuses(SYNC_STATUS_NAME)[-1]["setpoint_rad_s"]) == 150.0, 30.0,
                     "the good setpoint")
    assert_all_finite(probe)


def test_a_load_above_m_sync_max_turns_the_state_to_error_unsynchronized(running_twin):
    desired = running_twin.wait_for_state("desired")
    probe = running_twin.probe
    m_sync_max = float(desired["m_sync_max_nm"])
    assert 0.0 < m_sync_max < 10.0
    probe.wait_for_subscribers("load_torque")
    probe.publish("load_torque", 1.5 * m_sync_max)
    lost = running_twin.wait_for_state("unsynchronized")
    assert lost["level"] == DiagnosticStatus.ERROR
    assert float(lost["delta_m_load_nm"]) == pytest.approx(1.5 * m_sync_max)
    assert float(lost["margin_nm"]) < 0.0
    assert_all_finite(probe)


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("rtf", ["1.0", "0.0"], ids=["paced", "free_run"])
def test_a_signal_ends_the_twin_with_exit_code_0_within_2_s(dds, tmp_path, signum, rtf):
    twin = dds.twin(tmp_path, ["-p", f"real_time_factor:={rtf}"])
    try:
        twin.probe.spin_until(lambda: twin.probe.messages["rotor_states"], 30.0, "the first rotor state")
    finally:
        code, seconds = twin.stop(signum)
    assert code == 0, twin.process.log()
    assert seconds < 2.0
    stopped = [line for line in twin.process.log().splitlines() if "stopped at t = " in line]
    assert len(stopped) == 1 and "s of model time" in stopped[0] and " overruns" in stopped[0], twin.process.tail()


# --- the pure parts of the adapter (no DDS) ------------------------------------------------------

def a_sample(**changes):
    """A real model sample with some fields replaced."""
    import dataclasses

    from vibsync_ros.model.simulation import ConveyorSimulation
    return dataclasses.replace(ConveyorSimulation(PRESET).sample(), **changes)


def test_the_imu_reports_specific_force_and_rates_in_the_rotated_body_axes():
    from vibsync_ros.model.simulation import ConveyorSimulation
    from vibsync_ros.ros.interface import stamp, trough_imu
    sim = ConveyorSimulation(PRESET)
    sim.y[3], sim.y[8 + 3] = math.pi / 2, 0.5                         # Psi = 90 deg about z, turning at 0.5 rad/s
    sample = sim.sample()                                             # the model computes the IMU (Sample.imu_*)
    imu = trough_imu(sample, stamp(1.5), "imu")
    a, w, q = imu.linear_acceleration, imu.angular_velocity, imu.orientation
    # world a_P - g = (a_x, a_y, a_z + g) seen from axes turned by +90 deg about z: (a_y, -a_x, a_z + g)
    a_p = sample.point_acceleration
    assert (a.x, a.y, a.z) == pytest.approx((a_p[1], -a_p[0], a_p[2] + GRAVITY))
    assert (w.x, w.y, w.z) == pytest.approx((0.0, 0.0, 0.5))
    assert (q.x, q.y, q.z, q.w) == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))
    assert (imu.header.stamp.sec, imu.header.stamp.nanosec) == (1, 500_000_000)


def test_rotor_positions_are_wrapped_to_minus_pi_inclusive_pi_exclusive():
    from vibsync_ros.ros.interface import rotor_states, stamp
    message = rotor_states(a_sample(phi=np.array([math.pi, 7.0])), stamp(0.0))
    assert message.position[0] == pytest.approx(-math.pi)
    assert message.position[1] == pytest.approx(7.0 - 2 * math.pi)


def status_like(**values):
    from vibsync_ros.model.estimator import SyncStatus
    base = dict(t=1.0, state="desired", alpha=math.pi, alpha_rate=0.0, phase_lag=0.0, slip_count=0, omega=157.0,
                delta_m_load=0.0, m_sync_max=0.5, margin=0.5, c_factor=0.5, machine_class="conveyor",
                predicted_state="desired", nearest_transition=math.nan)
    return SyncStatus(**{**base, **values})


@pytest.mark.parametrize("values, level", [
    ({}, DiagnosticStatus.OK),
    ({"state": "starting"}, DiagnosticStatus.WARN),
    ({"margin": 0.05}, DiagnosticStatus.WARN),                                   # below margin_warn = 0.1 N m
    ({"nearest_transition": 160.0}, DiagnosticStatus.WARN),                      # 3 rad/s away, within 5 rad/s
    ({"nearest_transition": 170.0}, DiagnosticStatus.OK),
    ({"predicted_state": "undesired"}, DiagnosticStatus.WARN),     # held desired where undesired is predicted
    ({"state": "undesired"}, DiagnosticStatus.ERROR),
    ({"state": "unsynchronized", "margin": -0.2}, DiagnosticStatus.ERROR),
])
def test_synchronization_diagnostic_levels(values, level):
    from vibsync_ros.ros.interface import synchronization_status
    status = synchronization_status(status_like(**values), 157.08, "twin", margin_warn=0.1,
                                    transition_warn_distance=5.0)
    assert status.level == level
    assert status.name == SYNC_STATUS_NAME
    keys = {kv.key: kv.value for kv in status.values}
    assert {"state", "predicted_state", "alpha_rad", "phase_lag_deg", "omega_rad_s", "setpoint_rad_s",
            "delta_m_load_nm", "m_sync_max_nm", "margin_nm", "c_factor", "machine_class",
            "nearest_transition_rad_s", "slip_count", "motion", "alpha_swing_rad"} <= keys.keys()
    assert keys["motion"] in MOTIONS
    assert "nan" not in keys.values()


@pytest.mark.slow
def test_a_namespace_moves_every_topic_and_the_service(dds, tmp_path):
    domain = dds.domain()
    probe = dds.probe(domain, topics={"/line1/rotor_states": JointState, "/line1/trough/imu": Imu})
    process = dds.process("conveyor_twin", "vibsync_ros.ros.twin_node", ["-p", "rerun:=off", "-r", "__ns:=/line1"],
                          domain,
                          tmp_path)
    try:
        probe.spin_until(lambda: probe.messages["/line1/rotor_states"] and probe.messages["/line1/trough/imu"],
                         30.0, "/line1/rotor_states and /line1/trough/imu")
        assert probe.call(Trigger, "/line1/reset", Trigger.Request()).success
    finally:
        code, _ = process.stop()
        probe.close()
    assert code == 0


@pytest.mark.parametrize("override, reason", [
    ("conveyor.m_k:=-1.0", "conveyor.m_k"),
    ("preset:=no_such_preset", "unknown preset 'no_such_preset'"),
    ("publish_rate:=5000.0", "publish_rate = 5000 Hz is out of range"),
])
@pytest.mark.slow
def test_a_bad_configuration_ends_the_twin_with_exit_code_1_and_the_reason(dds, tmp_path, override, reason):
    process = dds.process("conveyor_twin", "vibsync_ros.ros.twin_node", ["-p", "rerun:=off", "-p", override],
                          dds.domain(), tmp_path)
    assert process.process.wait(60.0) == 1
    assert reason in process.log()


@pytest.mark.parametrize("arguments, reason", [
    (["--params-file", "SCENARIO"], "is not a ROS 2 parameter file (expected 'conveyor_twin:' or '/**:' with "
                                    "'ros__parameters:' under it); a scenario is played with scenario_player"),
    (["--params-file", "PRESET"], "a preset or parameter file is given with -p parameter_file:="),
    (["--params-file", "MISSING"], "MISSING: no such file"),
    (["--params-file", "MALFORMED"], "MALFORMED:4:1: malformed YAML: expected ',' or ']', but got '<stream end>' "
                                     "(while parsing a flow sequence at line 3)"),
], ids=["scenario", "preset", "missing", "malformed"])
def test_a_wrong_params_file_ends_the_twin_with_one_line_and_exit_code_1(dds, tmp_path, arguments, reason):
    """A shipped preset, a scenario, a missing or a malformed file as --params-file: one line naming the fix (or
    the file, line and column), no traceback."""
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("preset: table1_4\nduration: 1.0\n")
    (tmp_path / "MALFORMED").write_text("conveyor_twin:\n  ros__parameters:\n    real_time_factor: [1.0\n")
    files = {"SCENARIO": str(scenario), "PRESET": str(REPO / "config" / "presets" / "table1_4.yaml"),
             "MISSING": str(tmp_path / "MISSING"), "MALFORMED": str(tmp_path / "MALFORMED")}
    process = dds.process("conveyor_twin", "vibsync_ros.ros.twin_node", [files.get(a, a) for a in arguments],
                          dds.domain(), tmp_path)
    assert process.process.wait(60.0) == 1
    log = process.log().strip()
    name = arguments[1]
    assert reason.replace(name, files[name]) in log and len(log.splitlines()) == 1, log


@pytest.mark.slow
@pytest.mark.parametrize("override, reason", [
    ("conveyor.kx:=1.0", "not a parameter of conveyor_twin: conveyor.kx (did you mean conveyor.k_x?)"),
    ("real_time_factor:=0", "expecting type 'DOUBLE': real_time_factor; write 0.0 (a double needs a decimal point)"),
], ids=["typo", "integer"])
def test_a_typed_mistake_ends_the_twin_with_the_fix_and_exit_code_1(dds, tmp_path, override, reason):
    process = dds.process("conveyor_twin", "vibsync_ros.ros.twin_node", ["-p", "rerun:=off", "-p", override],
                          dds.domain(), tmp_path)
    assert process.process.wait(60.0) == 1
    assert reason in process.log() and "Traceback" not in process.log()


@pytest.mark.slow
def test_hz_typed_as_rad_s_is_warned_naming_both(dds, tmp_path):
    twin = dds.twin(tmp_path, ["-p", "inverter.omega_setpoint:=50.0"])
    try:
        twin.probe.spin_until(lambda: twin.probe.messages["rotor_states"], 30.0, "the first rotor state")
    finally:
        code, _ = twin.stop(signal.SIGINT)
    assert code == 0
    assert ("inverter.omega_setpoint = 50 rad/s is 15.9 Hz; if 50 Hz was meant, that is 157.08 rad/s "
            "(omega_s = 2 pi f / p, p = 2): write -p inverter.omega_setpoint:=157.08") in twin.process.log()
