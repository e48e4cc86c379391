"""Faults in the model (parameters.FaultParameters): a motor's supply, a rotor's bearing loss and unbalance,
motor asymmetry.

Default preset (row 5b) at 50 Hz. With its supply lost, vibrator 2 keeps turning in step, driven
through the trough alone (vibrational maintenance of rotation), as long as the synchronizing
moment covers its resistance: here up to an added bearing loss of 0.007 N m s/rad (1.1 N m at
157 rad/s; 0.008 is too much) or a load of 1 N m (1.5 N m is too much) when the trip and the
resistance come at once. At the end: the shipped motor_trip scenarios on vibsync-sim's path.
"""
import dataclasses
import math

import numpy as np
import pytest

from vibsync_ros import runner, sim_cli
from vibsync_ros.model import drive, estimator
from vibsync_ros.model import equations as eq
from vibsync_ros.model.batch import ROW
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.simulation import ConveyorSimulation
from vibsync_ros.model.vibration_monitor import MonitorSettings, VibrationMonitor
from vibsync_ros.scenario import load_scenario

HEALTHY = load_preset("table1_5b_7c")


def _at_50_hz():
    sim = ConveyorSimulation(HEALTHY)
    sim.y[eq.PHI2] = math.pi
    sim.step(8000)
    return sim


def _record(sim, seconds):
    """(alpha unwrapped, rotor speeds, M_el) every 10 ms."""
    samples = []
    for _ in range(round(seconds / 0.01)):
        sim.step(10)
        samples.append(sim.sample())
    alpha = np.unwrap([s.alpha for s in samples])
    return alpha, np.array([s.omega for s in samples]), np.array([s.m_el for s in samples])


def _faulty(**faults):
    return HEALTHY.replace("faults", **faults)


def test_without_its_supply_a_vibrator_is_kept_in_step_through_the_trough():
    sim = _at_50_hz()
    _, healthy_speeds, _ = _record(sim, 2.0)
    sim.set_parameters(_faulty(motor_supply=(True, False)))
    alpha, speeds, m_el = _record(sim, 15.0)
    assert np.all(m_el[:, 1] == 0.0) and m_el[:, 0].mean() > 0.1   # motor 1 drives both
    assert np.ptp(alpha) < 0.2                                   # no slip: alpha stays locked (near pi)
    assert abs(math.remainder(alpha[-1] - math.pi, 2 * math.pi)) < 0.1
    assert np.ptp(alpha[-500:]) < 0.01
    last = speeds[-500:].mean(axis=0)
    assert last[1] == pytest.approx(last[0], rel=1e-5)           # in step
    assert last[1] == pytest.approx(healthy_speeds.mean(), rel=2e-3)


@pytest.mark.parametrize("faults, loads, kept", [
    ({"bearing_loss": (0.0, 0.005)}, (0.0, 0.0), True),
    ({"bearing_loss": (0.0, 0.007)}, (0.0, 0.0), True),
    ({"bearing_loss": (0.0, 0.008)}, (0.0, 0.0), False),
    ({}, (0.0, 1.0), True),
    ({}, (0.0, 1.5), False),
], ids=["loss 0.005", "loss 0.007", "loss 0.008", "load 1.0", "load 1.5"])
def test_an_unsupplied_vibrator_falls_out_of_step_and_runs_down_when_its_resistance_is_too_large(faults, loads, kept):
    sim = _at_50_hz()
    sim.set_parameters(_faulty(motor_supply=(True, False), **faults))
    sim.set_rotor_loads(*loads)
    alpha, speeds, _ = _record(sim, 10.0)
    if kept:
        assert np.ptp(alpha) < 2.0 and np.ptp(alpha[-300:]) < 0.05
        assert speeds[-1, 1] > 150.0
    else:
        assert np.ptp(alpha) > 100 * 2 * math.pi                # slipped, and kept slipping
        assert abs(speeds[-300:, 1].mean()) < 10.0              # run down (rocked by the trough)
        assert speeds[-300:, 0].mean() > 155.0                  # vibrator 1 runs on


def test_when_the_supply_comes_back_the_vibrator_recovers():
    """Supply lost and 0.01 N m s/rad more bearing loss for 0.5 s: out of step, down to ~100 rad/s; then healthy again.

    It restarts on the inverter's present frequency (50 Hz) and locks in the desired state again.
    (Run down below the x resonance at 99 rad/s, this stiff motor, 0.12 N m at standstill, would
    hang at a trough resonance instead: the Sommerfeld effect.)
    """
    sim = _at_50_hz()
    sim.set_parameters(_faulty(motor_supply=(True, False), bearing_loss=(0.0, 0.01)))
    alpha_fault, speeds_fault, _ = _record(sim, 0.5)
    assert np.ptp(alpha_fault) > 2 * math.pi and speeds_fault[-1, 1] < 120.0
    sim.set_parameters(HEALTHY)
    alpha, speeds, m_el = _record(sim, 20.0)
    assert m_el[0, 1] > 0.0
    assert abs(math.remainder(alpha[-1] - math.pi, 2 * math.pi)) < 0.01 and np.ptp(alpha[-300:]) < 1e-3
    np.testing.assert_allclose(speeds[-300:].mean(axis=0), 157.0, rtol=1e-3)


def test_faults_reach_the_packed_parameters():
    """Per rotor: m_w x unbalance factor, friction + bearing loss, M_k x torque factor x supply, s_k x slip factor."""
    p = eq.pack(_faulty(motor_supply=(False, True), bearing_loss=(0.002, 0.0), unbalance_factor=(1.2, 0.9),
                        rated_torque_factor=(1.0, 0.97), rated_slip_factor=(1.05, 1.0)))
    m, c = HEALTHY.motor, HEALTHY.conveyor
    np.testing.assert_allclose(p[eq.P_M_W], (1.2 * c.m_w, 0.9 * c.m_w))
    np.testing.assert_allclose(p[eq.P_FRICTION], (m.friction + 0.002, m.friction))
    np.testing.assert_allclose(p[eq.P_BREAKDOWN_TORQUE], (0.0, 0.97 * m.breakdown_torque))
    np.testing.assert_allclose(p[eq.P_BREAKDOWN_SLIP_SPEED],
                               np.array([1.05, 1.0]) * m.breakdown_slip * HEALTHY.omega_base)
    assert np.array_equal(eq.pack(HEALTHY), eq.pack(_faulty()))


def test_a_weaker_motor_takes_the_lag():
    """Motor 2 with 3 % less rated torque and 5 % more slip: M_el2 is its own Kloss torque; the pair stays in step."""
    sim = _at_50_hz()
    faulty = _faulty(rated_torque_factor=(1.0, 0.97), rated_slip_factor=(1.0, 1.05))
    sim.set_parameters(faulty)
    alpha, speeds, m_el = _record(sim, 5.0)
    p, omega_s = eq.pack(faulty), sim.omega_s
    expected = drive.kloss_torque(speeds[-1, 1], omega_s, p[eq.P_BREAKDOWN_TORQUE][1], p[eq.P_BREAKDOWN_SLIP_SPEED][1],
                                  p[eq.P_OMEGA_BASE])
    assert m_el[-1, 1] == pytest.approx(expected, rel=1e-12)
    assert np.ptp(alpha[-200:]) < 0.01 and alpha[-1] != pytest.approx(alpha[0], abs=1e-3)  # a new, locked lag


def test_the_analysis_tables_read_only_the_unbalance_of_the_faults():
    """estimator.analysis_parameters leaves out the motors' supply, bearing loss and motor factors: the tables the
    estimator would build with them are the healthy ones (so a trip needs no rebuild), and an unbalance changes them."""
    def tables(**faults):
        return dataclasses.replace(estimator.analysis_tables(_faulty(**faults)), parameters=None)

    healthy = tables()
    others = {"motor_supply": (True, False), "bearing_loss": (0.0, 0.01), "rated_torque_factor": (1.0, 0.97),
              "rated_slip_factor": (1.05, 1.0)}
    assert tables(**others) == healthy
    assert estimator.analysis_parameters(_faulty(**others)) == HEALTHY
    unbalanced = _faulty(unbalance_factor=(1.0, 1.2), **others)
    assert estimator.analysis_parameters(unbalanced).faults.active() == ("unbalance_factor[2] = 1.2 1",)
    assert tables(unbalance_factor=(1.0, 1.2)).m_sync_max != healthy.m_sync_max


def _shipped_trip(name):
    """The shipped scenario run on vibsync-sim's compiled path: (JSON summary, rows of batch.ROW_FIELDS)."""
    blocks = []
    summary = runner.run_scenario(load_scenario(name), [blocks.append]).as_dict()
    return summary, np.concatenate(blocks)


def _between(rows, start, end):
    return rows[(rows[:, ROW.t] > start + 1e-9) & (rows[:, ROW.t] <= end + 1e-9)]


def test_motor_trip_keeps_vibrator_2_in_step_and_desired_as_the_maintenance_margin_says():
    """config/scenarios/motor_trip.yaml: motor 2 without supply from 20 to 40 s at 50 Hz (margin +1.57 N m)."""
    summary, rows = _shipped_trip("motor_trip")
    assert [(c["from"], c["to"]) for c in summary["state_changes"]] == [("starting", "desired")]   # desired throughout
    trip, back = summary["faults"]
    assert (trip["t"], trip["kind"], trip["rotor"], trip["value"]) == (20.0, "motor_supply", 2, False)
    assert trip["prediction"]["kind"] == "maintenance" and trip["prediction"]["margin"] > 1.0
    assert trip["followed"]["in_step"] and trip["followed"]["state"] == "desired" and trip["followed"]["slips"] == 0
    tripped = _between(rows, 20.0, 40.0)
    assert np.all(tripped[:, ROW.m_el2] == 0.0) and tripped[:, ROW.m_el1].mean() > 0.1   # motor 1 drives both
    assert np.all(np.abs(np.abs(tripped[:, ROW.alpha]) - math.pi) < 0.2)              # locked near pi
    steady = _between(rows, 30.0, 40.0)
    assert steady[:, ROW.omega2].mean() == pytest.approx(steady[:, ROW.omega1].mean(), rel=1e-5)
    assert (back["t"], back["value"], back["prediction"]["kind"]) == (40.0, True, "synchronization")
    supplied = _between(rows, 40.0, 60.0)[:, ROW.m_el2]          # rippling with the trough's vibration
    assert back["followed"]["in_step"] and np.all(supplied != 0.0) and supplied.mean() > 0.05
    assert summary["final"]["state"] == "desired" and summary["synchronism_lost"] is None


def test_motor_trip_overload_falls_out_of_step_runs_down_and_hangs_at_the_y_resonance_after_the_supply_returns():
    """motor_trip_overload.yaml: with 0.012 N m s/rad more bearing loss (margin -0.31 N m) vibrator 2 falls out of step
    and runs down; with supply and bearing back at 40 s it runs up only to the y resonance, sqrt(k_y / m_k*) = 27 rad/s,
    and hangs there (Sommerfeld effect) while vibrator 1 runs on at 50 Hz: unsynchronized to the end."""
    summary, rows = _shipped_trip("motor_trip_overload")
    trip, loss, back, freed = summary["faults"]
    assert [(f["t"], f["kind"], f["value"]) for f in (trip, loss, back, freed)] == [
        (20.0, "motor_supply", False), (20.0, "bearing_loss", 0.012), (40.0, "motor_supply", True),
        (40.0, "bearing_loss", 0.0)]
    assert trip["prediction"]["kind"] == "maintenance" and trip["prediction"]["margin"] < -0.2
    followed = trip["followed"]
    assert not followed["in_step"] and 20.0 < followed["out_of_step_t"] < 21.0
    assert followed["ran_down_t"][0] is None and 20.0 < followed["ran_down_t"][1] < 22.0
    assert followed["lowest_omega"][1] < 5.0 and followed["lowest_omega"][0] > 140.0
    assert np.all(_between(rows, 20.0, 40.0)[:, ROW.m_el2] == 0.0)
    assert back["prediction"]["kind"] == "none"          # the pair is not in step when the supply returns
    assert not back["followed"]["in_step"] and back["followed"]["state"] == "unsynchronized"
    hung = _between(rows, 50.0, 60.0)
    conveyor = HEALTHY.conveyor
    assert hung[:, ROW.omega2].mean() == pytest.approx(math.sqrt(conveyor.k_y / conveyor.m_k_star), rel=0.1)
    assert hung[:, ROW.omega1].mean() == pytest.approx(157.0, rel=0.01)
    assert summary["final"]["state"] == "unsynchronized" and summary["synchronism_lost"]["t"] > 20.0


def test_vibsync_sim_prints_each_fault_with_its_margin_and_outcome(capsys):
    assert sim_cli.main(["motor_trip", "--duration", "30"]) == 0
    # the look-ahead's margin; the static one is +1.57 N m
    assert ("t =    20.000 s  fault motor_supply[2] = false (maintenance margin +1.19"
            in capsys.readouterr().out)


def _monitor_states(name):
    """(t, state) of the accelerometer monitor (model/vibration_monitor.py) on the shipped scenario's trough IMU."""
    monitor, states = VibrationMonitor(MonitorSettings()), []

    def observe(sample, status):
        if monitor.add(sample.t, sample.imu_specific_force, sample.imu_angular_velocity):
            states.append((sample.t, monitor.status.state))

    runner.run_scenario_per_sample(load_scenario(name), [observe])
    return np.array([t for t, _ in states]), np.array([state for _, state in states])


@pytest.mark.slow
def test_the_accelerometer_monitor_stays_desired_through_a_maintained_trip_and_sees_the_one_that_is_not():
    """Issue 14 §3 offline: the IMU alone says desired through motor_trip's trip (20-40 s) and after it; in
    motor_trip_overload it leaves desired within 1 s of the trip and never returns to it."""
    t, states = _monitor_states("motor_trip")
    assert np.all(states[t >= 10.0] == "desired")
    t, states = _monitor_states("motor_trip_overload")
    assert np.all(states[(t >= 10.0) & (t < 20.0)] == "desired")
    assert np.all(states[t >= 21.0] != "desired") and np.any(states[t >= 21.0] == "unsynchronized")
