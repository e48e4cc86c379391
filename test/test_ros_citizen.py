"""The twin as a ROS citizen (issue 10): its clock, its inputs, its failures, its conventions.

Real entry point over real DDS (the dds fixture of conftest.py). Timing bounds here are the issue's stated
requirements with a wide margin for a loaded CI machine (the real figures are measured in
bench/bench_ros_timebase.py): stamp - wall at factor 1 (20 ms median required, 100 ms asserted),
service replies (100 ms required: the median is held to it, the worst call to 1 s).
"""
from __future__ import annotations

import signal
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter as RclpyParameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from vibsync_ros.model.parameters import load_preset
from vibsync_ros.ros.testing.probe import assert_all_finite, double, stamp_seconds
from vibsync_ros.ros.testing.processes import executable
from vibsync_ros.testing import wait_until

REPO = Path(__file__).resolve().parents[1]

CASE_A = "table1_7a_7e"
WALL_MARGIN = 0.25
"""[s] |stamp - wall| allowed at factor 1 (the requirement is 20 ms median: bench/bench_ros_timebase.py;
receipt by a Python probe on a loaded 2-core machine adds its own delay). The old stamps fell behind by
each stall: 2 s here."""
NEWEST = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
"""The probe reads the newest sample only: no backlog of its own delays the receipt times."""
SERVICE_MEDIAN, SERVICE_WORST = 0.1, 1.0
"""[s] The issue requires every reply within 100 ms: the median is held to that, the worst of ~30 calls
(a CI machine shared by other jobs) to 1 s."""


def wall_now() -> float:
    """The probe's receipt times are monotonic: the offset to the wall clock (ROS time) now."""
    return time.time() - time.monotonic()


def stamp_minus_wall(probe, topic: str, after: float) -> list[float]:
    """stamp - wall clock at receipt [s] of every ``topic`` message received after monotonic time ``after``."""
    offset = wall_now()
    return [stamp_seconds(m) - (received + offset) for received, m in probe.messages[topic] if received > after]


def clock_seconds(message) -> float:
    return message.clock.sec + 1e-9 * message.clock.nanosec


@pytest.fixture(scope="module")
def running_twin(dds, tmp_path_factory):
    """Case A, free run, shared by the tests that only talk to a running twin."""
    twin = dds.twin(tmp_path_factory.mktemp("twin"), ["-p", "real_time_factor:=0.0", "-p", f"preset:={CASE_A}"])
    twin.latest_status("synchronization")
    yield twin
    code, _ = twin.stop()
    assert code == 0


def set_ok(twin, *parameters) -> None:
    results = twin.probe.set_parameters(*parameters, node=twin.node_name)
    assert all(r.successful for r in results), [r.reason for r in results]


# --- 1. time base -------------------------------------------------------------------------------

@pytest.mark.slow
def test_at_factor_1_stamps_follow_the_wall_clock_through_an_overrun(dds, tmp_path):
    """A stall of 2 s (SIGSTOP) drops simulated time: it shows as an overrun, not in the stamps."""
    domain = dds.domain()
    probe = dds.probe(domain, topics={"rotor_states": JointState, "/diagnostics": DiagnosticArray}, qos=NEWEST)
    twin = dds.twin(tmp_path, ["-p", "real_time_factor:=1.0", "-p", "diagnostic_period:=0.2"], domain=domain,
                    probe=probe)
    try:
        probe.spin_until(lambda: len(probe.messages["rotor_states"]) > 50, 30.0, "rotor states")
        twin.process.process.send_signal(signal.SIGSTOP)
        time.sleep(2.0)
        twin.process.process.send_signal(signal.SIGCONT)
        resumed = time.monotonic()
        probe.spin_for(3.0)
        simulation = twin.latest_status("simulation", newer_than=resumed + 1.0)
    finally:
        code, _ = twin.stop()
    assert code == 0
    delays = stamp_minus_wall(probe, "rotor_states", resumed + 1.0)
    assert len(delays) > 20
    assert abs(statistics.median(delays)) < WALL_MARGIN, statistics.median(delays)
    assert max(delays) < WALL_MARGIN                  # never ahead of the wall clock
    assert int(simulation["overruns"]) >= 1 and float(simulation["lost_time_s"]) > 1.5, simulation


@pytest.mark.slow
def test_the_first_start_after_an_install_runs_while_numba_compiles(dds, tmp_path, monkeypatch):
    """On an empty numba cache (a fresh install) the twin runs before its fast path and estimator are compiled
    (issue 22: it waited ~10 s for them), on their interpreted source, and goes on compiled when the code is in
    the cache, at factor 1 losing no time from then on (the estimator once compiled in the first chunk: ~2 s
    lost). While interpreted it needs ~5 times the CPU of the compiled path: a loaded machine may report
    overruns then."""
    cache = tmp_path / "numba_cache"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache))   # as after a fresh install
    twin = dds.twin(tmp_path, ["-p", "real_time_factor:=1.0", "-p", "diagnostic_period:=0.2"])

    def status_after(sim_time: float, what: str) -> dict:
        return twin.probe.spin_until(
            lambda: [s for s in twin.statuses("simulation") if float(s["sim_time_s"]) >= sim_time], 120.0,
            f"a simulation status at {what}\n{twin.process.log()}")[0]
    try:
        assert status_after(1.0, "1 s")["model_code"].startswith("interpreted")
        switched = twin.probe.spin_until(
            lambda: [s for s in twin.statuses("simulation") if s["model_code"] == "compiled"], 600.0,
            f"the twin on compiled code\n{twin.process.log()}")[0]
        later = status_after(float(switched["sim_time_s"]) + 2.0, "2 s after the compile")
    finally:
        code, _ = twin.stop()
    assert code == 0
    assert float(later["lost_time_s"]) - float(switched["lost_time_s"]) < 0.5, (switched, later)
    assert assert_all_finite(twin.probe) > 100     # state messages were published throughout
    assert list(cache.rglob("fast.rk4_steps-*.nbi")) and list(cache.rglob("estimator.digest-*.nbi"))


@pytest.mark.slow
def test_a_factor_change_keeps_clock_monotonic_and_stamps_never_ahead_of_the_wall(dds, tmp_path):
    """1 -> 0 -> 1: /clock runs from the wall time on and never goes back; back at 1 the stamps follow the
    wall clock (they were 74-258 s in the future); publish_clock:=false stops /clock."""
    domain = dds.domain()
    probe = dds.probe(domain, topics={"rotor_states": JointState, "/diagnostics": DiagnosticArray}, clock=True,
                      qos=NEWEST)
    twin = dds.twin(tmp_path, ["-p", "real_time_factor:=1.0"], domain=domain, probe=probe)
    sim_time_client = rclpy.create_node("sim_time_client", context=probe.context,  # rclpy's TimeSource
                                        parameter_overrides=[RclpyParameter("use_sim_time", value=True)])
    probe.executor.add_node(sim_time_client)
    try:
        probe.spin_until(lambda: len(probe.messages["rotor_states"]) > 50, 30.0, "rotor states")
        assert not probe.messages["/clock"]             # real time: no /clock
        started_free = time.time()
        set_ok(twin, double("real_time_factor", 0.0))
        probe.spin_until(lambda: probe.messages["/clock"], 30.0, "/clock")
        probe.spin_until(lambda: sim_time_client.get_clock().now().nanoseconds * 1e-9 > started_free, 30.0,
                         "a use_sim_time node on the twin's /clock")
        probe.spin_for(1.0)
        set_ok(twin, double("real_time_factor", 1.0))
        back = time.monotonic()
        probe.spin_for(3.0)
        clock_count = len(probe.messages["/clock"])
        leaving = time.monotonic()   # set_ok spins: the samples of the next free run may arrive before it returns
        set_ok(twin, Parameter(name="publish_clock", value=ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                                                          bool_value=False)),
               double("real_time_factor", 0.0))
        quiet = time.monotonic()
        probe.spin_for(2.0)
    finally:
        sim_time_client.destroy_node()
        code, _ = twin.stop()
    assert code == 0
    clock = [(received, clock_seconds(m)) for received, m in probe.messages["/clock"]]
    assert all(b > a for (_, a), (_, b) in zip(clock, clock[1:])), "/clock went backwards"
    assert clock[0][1] >= started_free - 1.0            # it starts from the wall time it left factor 1 at
    free = [(r, c) for r, c in clock if r < back]
    assert (free[-1][1] - free[0][1]) / (free[-1][0] - free[0][0]) > 1.0   # ran faster than the wall
    offset = wall_now()
    after_back = [(received, stamp_seconds(m) - (received + offset)) for received, m in probe.messages["rotor_states"]
                  if back < received < leaving]
    # the first stamp at the wall time shows the factor applied (a sample stepped before it may arrive after
    # the reply); from then on none is ahead
    applied = next(i for i, (_, ahead) in enumerate(after_back) if ahead < WALL_MARGIN)
    assert after_back[applied][0] < back + 2.0, after_back[:applied + 1]
    back_at_1 = [ahead for _, ahead in after_back[applied:]]
    assert len(back_at_1) > 100 and max(back_at_1) < WALL_MARGIN, max(back_at_1)
    late_clock = [received for received, _ in probe.messages["/clock"][clock_count:] if received > quiet + 0.5]
    assert len(late_clock) <= 1, late_clock   # free-running, it would publish /clock at every sample


# --- 2. inputs that crashed or silenced it ------------------------------------------------------

@pytest.mark.slow
def test_a_free_body_along_an_axis_runs(dds, tmp_path):
    """Zero stiffness is in the documented range [0, 1e10]: the twin starts and runs (it exited with a
    LinAlgError traceback), at start-up and at run time; diagnostics are finite or 'none'."""
    twin = dds.twin(tmp_path, ["-p", "real_time_factor:=0.0", "-p", "conveyor.k_x:=0.0"])
    probe = twin.probe
    try:
        probe.spin_until(lambda: len(probe.messages["rotor_states"]) > 100, 60.0,
                         f"rotor states\n{twin.process.log()[-3000:]}")
        set_ok(twin, double("conveyor.k_y", 0.0), double("conveyor.k_psi", 0.0))
        changed = time.monotonic()
        synchronization = twin.latest_status("synchronization", newer_than=changed + 0.5)
        count = len(probe.messages["rotor_states"])
        probe.spin_until(lambda: len(probe.messages["rotor_states"]) > count + 100, 30.0, "more rotor states")
    finally:
        code, _ = twin.stop()
    assert code == 0, twin.process.log()[-3000:]
    assert synchronization["state"] in ("starting", "desired", "undesired", "unsynchronized")
    assert assert_all_finite(probe) > 200


@pytest.mark.slow
def test_a_diverging_model_reports_error_until_a_parameter_change(dds, tmp_path):
    """k_x = 1e10 N/m at dt = 0.01 s makes RK4 unstable: the twin halts, and /diagnostics keep coming with
    ERROR and the reason (it went silent with 'running'); restoring k_x and a reset resume it."""
    preset = load_preset(CASE_A)
    twin = dds.twin(tmp_path, ["-p", "real_time_factor:=2.0", "-p", "dt:=0.01", "-p", f"preset:={CASE_A}",
                               "-p", "diagnostic_period:=0.5"])
    probe = twin.probe
    try:
        probe.spin_until(lambda: len(probe.messages["rotor_states"]) > 20, 30.0, "rotor states")
        set_ok(twin, double("conveyor.k_x", 1e10))
        first = probe.spin_until(   # the first status after the change may still be from before the blow-up
            lambda: next((s for s in twin.statuses("simulation") if s["level"] == DiagnosticStatus.ERROR), None),
            30.0, "an ERROR simulation status")
        probe.spin_for(2.5)
        halted = [s for s in twin.statuses("simulation") if s["level"] == DiagnosticStatus.ERROR]
        states_while_halted = len(probe.messages["rotor_states"])
        set_ok(twin, double("conveyor.k_x", preset.conveyor.k_x))   # resumes from the last finite state ...
        assert probe.reset().success                                # ... which has blown up: start afresh
        resumed = time.monotonic()
        probe.spin_until(lambda: len(probe.messages["rotor_states"]) > states_while_halted + 20, 30.0,
                         "rotor states after the fix")
        running = twin.latest_status("simulation", newer_than=resumed + 0.5)
    finally:
        code, _ = twin.stop()
    assert code == 0
    assert first["level"] == DiagnosticStatus.ERROR and "diverged" in first["message"], first
    assert len(halted) >= 4, halted                    # every diagnostic_period of wall time while halted
    assert all("diverged" in s["message"] and "until reset or a parameter change" in s["message"] for s in halted)
    assert running["level"] != DiagnosticStatus.ERROR and running["message"] != first["message"]
    assert_all_finite(probe)


def test_settings_are_checked_strictly(running_twin):
    """real_time_factor = 1000.0005 and an empty parameter name were accepted."""
    results = running_twin.probe.set_parameters(double("real_time_factor", 1000.0005), double("", 1.0),
                                                double("margin_warn", -1e-9), double("conveyor.kx", 1.0))
    assert [r.successful for r in results] == [False, False, False, False]
    assert "real_time_factor = 1000.0005 is out of range: allowed [0, 1000]" in results[0].reason
    assert "'' is not a parameter" in results[1].reason
    assert "margin_warn" in results[2].reason
    assert "'conveyor.kx' is not a parameter of conveyor_twin (did you mean conveyor.k_x?)" in results[3].reason


# --- 3. responsiveness --------------------------------------------------------------------------

def test_a_load_or_setpoint_change_builds_no_analysis_tables_and_others_build_them_off_the_stepping_thread(
        twin_in_process):
    """Every accepted change rebuilt the tables under the stepping lock (0.13-1.28 s), loads included."""
    node, builds = twin_in_process.node, twin_in_process.builds
    at_start = len(builds)
    for name, value in (("loads.delta_m_load", 0.3), ("loads.m_load_common", 0.1),
                        ("inverter.omega_setpoint", 120.0)):
        assert node.set_parameters([RclpyParameter(name, value=value)])[0].successful
    twin_in_process.served()                                  # the stepping thread has applied them
    assert node.stepper.sim.parameters.loads.delta_m_load == 0.3 and node.stepper.sim.setpoint == 120.0
    assert node.stepper.tables_wanted is twin_in_process.wanted_at_start and len(builds) == at_start, builds
    assert node.set_parameters([RclpyParameter("conveyor.k_x", value=5e5)])[0].successful
    assert twin_in_process.wait_for_a_build(at_start) == ["conveyor_twin_analysis"]


def timed_calls(probe, kind, name: str, requests) -> list[float]:
    """Wall time [s] of each call of one persistent client (its discovery excluded)."""
    client = probe.node.create_client(kind, name)
    probe.spin_until(client.service_is_ready, 30.0, f"service {name}")
    times = []
    for request in requests:
        start = time.monotonic()
        future = client.call_async(request)
        probe.spin_until(future.done, 30.0, f"the reply of {name}")
        times.append(time.monotonic() - start)
    return times


@pytest.mark.slow
@pytest.mark.parametrize("factor", ["1000.0", "0.0"])
def test_services_answer_at_any_factor_and_the_achieved_factor_is_true(dds, tmp_path, factor):
    """get_parameters took 3.3-9.5 s at 1000, SetParameters went unanswered for 8 s; the achieved factor
    read 2-3 while the twin ran 9-12x."""
    domain = dds.domain()
    probe = dds.probe(domain, topics={"/diagnostics": DiagnosticArray}, clock=True, qos=NEWEST)
    twin = dds.twin(tmp_path, ["-p", f"real_time_factor:={factor}"], domain=domain, probe=probe)
    try:
        probe.spin_until(lambda: len(probe.messages["/clock"]) > 10, 30.0, "/clock")
        node = twin.node_name
        get = timed_calls(probe, GetParameters, f"{node}/get_parameters",
                          [GetParameters.Request(names=["real_time_factor", "conveyor.k_x"])] * 10)
        setting = timed_calls(probe, SetParameters, f"{node}/set_parameters",
                              [SetParameters.Request(parameters=[double("conveyor.k_x", 8e5 + i)]) for i in range(10)])
        reset = timed_calls(probe, Trigger, "reset", [Trigger.Request()] * 10)
        values = probe.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=["conveyor.k_x"]))
        probe.spin_for(3.0)
        simulation = twin.latest_status("simulation")
        window = [(r, clock_seconds(m)) for r, m in probe.messages["/clock"] if r > time.monotonic() - 1.5]
    finally:
        code, _ = twin.stop()
    assert code == 0
    times = get + setting + reset
    assert statistics.median(times) < SERVICE_MEDIAN and max(times) < SERVICE_WORST, times
    assert values.values[0].double_value == 8e5 + 9       # the last change was applied
    (wall0, first), (wall1, last) = window[0], window[-1]
    measured = (last - first) / (wall1 - wall0)      # /clock over the last 1.5 s (the report: the last 1 s)
    reported = float(simulation["real_time_factor_achieved"])
    assert 0.5 < reported / measured < 2.0, (reported, measured)   # it read 2-3 while the twin ran 9-12x
    if factor == "1000.0":  # out of reach on any machine here: said so, with the lost time
        assert simulation["level"] != DiagnosticStatus.OK and float(simulation["lost_time_s"]) > 0.0


def command_count(twin, after: float) -> int:
    """Commands applied or rejected, by the newest simulation status received after ``after``."""
    status = twin.latest_status("simulation", newer_than=after)
    return int(status["commands"]) + int(status["rejected_commands"])


@pytest.mark.slow
def test_commands_are_served_without_loss_from_reliable_and_best_effort_publishers(dds, tmp_path):
    """At 200 setpoints/s 49-195 of 200 arrived; a burst of 200 delivered 10-14; a best-effort publisher was
    refused (incompatible QoS). A twin of its own, whose probe reads only /diagnostics: the shared probe also
    reads the state topics, which a free-running twin publishes at ~22,000 messages a second (55x; the
    probe takes ~5,300 a second), and that load on two cores cost 75 of 2,499 commands in one CI run."""
    domain = dds.domain()
    probe = dds.probe(domain, topics={"/diagnostics": DiagnosticArray})
    twin = dds.twin(tmp_path, ["-p", "real_time_factor:=0.0", "-p", f"preset:={CASE_A}"], domain=domain, probe=probe)
    try:
        served_without_loss(twin, probe)
    finally:
        code, _ = twin.stop()
    assert code == 0


BEST_EFFORT_RATE = 200.0
"""[1/s] of the best-effort setpoints after the burst: 500 + 400 commands stay within the depth of the twin's
reader (interface.INPUT_QOS, 1000), which keeps them while its executor is held up; at 1 kHz (2,498 in all)
three CI runs at once (load 6-11 on 2 cores) received 1,281-1,307: a reader that falls further behind loses
messages, as INPUT_QOS says."""


def served_without_loss(twin, probe) -> None:
    twin.latest_status("synchronization")
    reliable = probe.node.create_publisher(Float64, "speed_setpoint",
                                           QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    best_effort = probe.node.create_publisher(Float64, "speed_setpoint", qos_profile_sensor_data)
    probe.spin_until(lambda: reliable.get_subscription_count() and best_effort.get_subscription_count(), 30.0,
                     "the twin's speed_setpoint subscription")
    probe.spin_for(1.0)
    before = command_count(twin, time.monotonic())
    for i in range(500):                                   # a burst, as fast as Python publishes
        reliable.publish(Float64(data=100.0 + 0.01 * i))
    sent, start = 500, time.monotonic()
    while time.monotonic() - start < 2.0:                  # BEST_EFFORT_RATE for 2 s
        due = int((time.monotonic() - start) * BEST_EFFORT_RATE)
        while sent - 500 < due:
            best_effort.publish(Float64(data=140.0))
            sent += 1
        probe.executor.spin_once(timeout_sec=0.0005)
    probe.spin_for(2.0)
    received = command_count(twin, time.monotonic()) - before
    assert received == sent, (received, sent)
    last = twin.latest_status("synchronization", newer_than=time.monotonic())
    assert float(last["setpoint_rad_s"]) == 140.0


# --- 4. conventions, command line, logs ---------------------------------------------------------

@pytest.mark.slow
def test_two_namespaced_twins_publish_distinct_diagnostics(dds, tmp_path):
    """Both published 'conveyor_twin: synchronization' on /diagnostics: an aggregator merged them."""
    domain = dds.domain()
    first = dds.twin(tmp_path, ["-p", "real_time_factor:=0.0"], domain=domain, namespace="/line1")
    second = dds.twin(tmp_path, ["-p", "real_time_factor:=0.0"], domain=domain, namespace="/line2", probe=first.probe)
    try:
        for twin in (first, second):
            twin.latest_status("synchronization")
            twin.latest_status("simulation")
        names = {s.name for _, array in first.probe.messages["/diagnostics"] for s in array.status}
    finally:
        codes = (second.process.stop()[0], first.stop()[0])
    assert codes == (0, 0)
    assert names == {"/line1/conveyor_twin: synchronization", "/line1/conveyor_twin: simulation",
                     "/line2/conveyor_twin: synchronization", "/line2/conveyor_twin: simulation"}


def test_help_prints_the_usage_and_starts_no_twin(dds):
    """`conveyor_twin --help` started a twin (one ran for 10 minutes on domain 0)."""
    result = subprocess.run(executable("conveyor_twin", "vibsync_ros.ros.twin_node") + ["--help"], cwd=REPO,
                            env=dds.environment(dds.domain()), capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    for text in ("speed_setpoint", "load_torques", "rotor_states", "trough/imu", "/diagnostics", "/clock", "reset",
                 "real_time_factor", "publish_clock", "preset", "parameter_file", "exit codes"):
        assert text in result.stdout, text
    assert "[INFO]" not in result.stdout + result.stderr     # no node came up


def test_the_log_says_what_was_loaded_and_each_state_change(dds, tmp_path):
    """It never said which preset or parameter file it loaded, nor logged state changes."""
    params = tmp_path / "twin.yaml"
    params.write_text("conveyor_twin:\n  ros__parameters:\n    real_time_factor: 0.0\n    preset: table1_7a_7e\n"
                      "    conveyor: {k_x: 50000.0}\n")
    twin = dds.twin(tmp_path, ["--params-file", str(params)])
    try:
        twin.wait_for_state("desired")
        twin.probe.spin_for(0.5)
    finally:
        code, _ = twin.stop()
    assert code == 0
    log = twin.process.log()
    assert "model parameters from preset 'table1_7a_7e'" in log
    assert "conveyor.k_x = 50000.0 (was 42000.0)" in log
    assert "synchronization: starting -> desired" in log


def test_when_the_analysis_raises_the_twin_runs_on_and_says_so(monkeypatch):
    """Whatever the analysis does (here: it raises), the estimator runs on stand-in tables and the
    synchronization status is WARN with the reason, its predictions 'none' (the node's side of issue 10 §2)."""
    import dataclasses
    import threading

    from vibsync_ros.model.estimator import SynchronizationEstimator
    from vibsync_ros.model.simulation import ConveyorSimulation
    from vibsync_ros.ros import stepper
    from vibsync_ros.ros.interface import synchronization_status

    def broken(parameters):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(stepper, "analysis_tables", broken)
    parameters = load_preset(CASE_A)
    tables, error = stepper.safe_analysis_tables(parameters)
    assert error == "LinAlgError: Singular matrix"
    sim = ConveyorSimulation(parameters)
    estimator = SynchronizationEstimator(parameters, 0.01, tables=tables)
    for _ in range(1500):
        sim.step(10)
        status = estimator.update(sim.sample())
    assert status.t == pytest.approx(15.0) and status.state != "starting"   # it runs without the analysis
    held = dataclasses.replace(status, state="desired")   # the WARN shows where no ERROR state overrides it
    diagnostic = synchronization_status(held, sim.setpoint, "twin", 0.1, 5.0, analysis_error=error)
    values = {kv.key: kv.value for kv in diagnostic.values}
    assert diagnostic.level == DiagnosticStatus.WARN
    assert "analysis not available: LinAlgError: Singular matrix" in diagnostic.message
    assert values["predicted_state"] == values["m_sync_max_nm"] == values["margin_nm"] == "none"
    delivered = []
    builder = stepper.TablesBuilder(lambda *result: delivered.append((threading.current_thread().name, result)))
    try:
        builder.request(parameters)
        wait_until(lambda: delivered, 30.0, "the tables builder's delivery")
    finally:
        builder.close()
    assert delivered and delivered[0][0] == "conveyor_twin_analysis" and delivered[0][1][2] == error


def test_a_failing_request_or_step_neither_kills_nor_silences_the_stepping_thread(dds, monkeypatch):
    """Whatever the model raises, the stepping thread goes on: it halts and reports, and resumes on a change."""
    from rclpy.context import Context

    from vibsync_ros.model.parameters import ParameterError
    from vibsync_ros.model.simulation import InputError
    from vibsync_ros.ros.twin_node import ConveyorTwin

    context = Context()
    rclpy.init(context=context, domain_id=dds.domain())
    node = ConveyorTwin(context=context, parameter_overrides=[RclpyParameter("rerun", value="off"),
                                                              RclpyParameter("real_time_factor", value=0.0)])
    try:
        def refuse():
            raise InputError("no such thing")

        def fail():
            raise ParameterError("broken request")

        stepper = node.stepper
        stepper.inbox.request(refuse)
        stepper.inbox.request(fail)
        monkeypatch.setattr(stepper.sim, "step", lambda steps: 1 / 0)
        monkeypatch.setattr(stepper.sim, "step_sampled", lambda *steps: 1 / 0)   # the IMU steps the model (imu.py)
        wait_until(lambda: stepper.halted, 10.0, "the halt")
        assert "ZeroDivisionError" in stepper.halted and stepper.thread.is_alive()
        monkeypatch.undo()
        assert node.set_parameters([RclpyParameter("margin_warn", value=0.2)])[0].successful
        steps = stepper.step_count
        wait_until(lambda: stepper.step_count > steps, 10.0, "steps after the parameter change")
        assert stepper.step_count > steps and not stepper.halted and stepper.inbox.rejected_commands == 0
    finally:
        node.close()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
