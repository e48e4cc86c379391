"""Issue 18 §4-5: the look-ahead (model/lookahead.py) against what the simulation then does.

Sudden trips: on row 5b at 50 and 40 Hz, for each rotor, the boundary of the extra bearing loss b
that a sudden supply trip survives is found by bisection on long runs of the simulation itself
(ConveyorSimulation, 40 s after the trip); the look-ahead's outcome equals the simulated one at
every b of a grid around it, and its boundary is within 0.0002 N m s/rad. The Fig. 7 ramp: each
state change is forecast at least 5 s of simulated time before it happens.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from vibsync_ros.model import analysis, batch, lookahead
from vibsync_ros.model import equations as eq
from vibsync_ros.model.estimator import STATES, SynchronizationEstimator
from vibsync_ros.model.simulation import ConveyorSimulation
from vibsync_ros.scenario import load_preset, load_scenario
from vibsync_ros.sim_cli import main

ROW_5B = "table1_5b_7c"
AFTER_TRIP = 40.0   # [s] the reference runs' time after the trip
GRID = (-1e-3, -5e-4, -2e-4, -1e-4, -5e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3)   # [N m s/rad] around the boundary


def _held_at(parameters, frequency: float) -> ConveyorSimulation:
    """Row 5b at ``frequency`` [Hz], started on the desired state's orbit (general eq 2.15) and run 8 s."""
    omega_s = 2.0 * math.pi * frequency / parameters.motor.pole_pairs
    sim = ConveyorSimulation(parameters)
    sim.set_speed_setpoint(omega_s)
    omega = 0.997 * omega_s
    a = analysis.general_steady_state(parameters, omega, math.pi, damping=True)
    sim.y[:6], sim.y[eq.N_DOF:eq.N_DOF + 6] = a.real, (1j * omega * a).real
    sim.y[eq.PHI2], sim.y[eq.N_DOF + eq.PHI1], sim.y[eq.N_DOF + eq.PHI2], sim.omega_s = math.pi, omega, omega, omega_s
    sim.step(8000)
    return sim


def _tripped(parameters, rotor: int, b: float):
    supply, loss = [True, True], [0.0, 0.0]
    supply[rotor - 1], loss[rotor - 1] = False, b
    return parameters.replace("faults", motor_supply=tuple(supply), bearing_loss=tuple(loss))


def _stays_in_step(held: ConveyorSimulation, rotor: int, b: float) -> bool:
    """The simulation itself: motor ``rotor`` loses its supply and the rotor b more bearing loss; no full slip of
    alpha in AFTER_TRIP seconds."""
    sim = ConveyorSimulation(_tripped(held.parameters, rotor, b))
    sim.y, sim.omega_s, sim.setpoint = held.y.copy(), held.omega_s, held.setpoint
    start = sim.y[eq.PHI2] - sim.y[eq.PHI1]
    for _ in range(round(AFTER_TRIP / 0.1)):
        sim.step(100)
        if abs(sim.y[eq.PHI2] - sim.y[eq.PHI1] - start) >= 2.0 * math.pi:
            return False
    return True


def _simulated_boundary(held: ConveyorSimulation, rotor: int, tolerance: float = 1e-5) -> float:
    low, high = 0.0, 0.02
    assert _stays_in_step(held, rotor, low) and not _stays_in_step(held, rotor, high)
    while high - low > tolerance:
        middle = 0.5 * (low + high)
        low, high = (middle, high) if _stays_in_step(held, rotor, middle) else (low, middle)
    return 0.5 * (low + high)


@pytest.fixture(scope="module", params=[50.0, 40.0], ids=["50 Hz", "40 Hz"])
def held(request):
    return _held_at(load_preset(ROW_5B), request.param)


@pytest.mark.slow
@pytest.mark.parametrize("rotor", [1, 2])
def test_trip_outlook_is_the_simulated_outcome_around_the_boundary(held, rotor):
    """At every b of a grid around the simulated boundary the look-ahead says what the simulation does, and its
    boundary (b + margin) is within 0.0002 N m s/rad of the simulated one (the static figure: 0.0100 at 50 Hz,
    where the simulation keeps the rotor only up to 0.0076)."""
    boundary = _simulated_boundary(held, rotor)
    snapshot = lookahead.Snapshot.of(held)
    speed = float(held.y[eq.N_DOF + eq.ROTOR_INDEX[rotor - 1]])
    static = float(analysis.maintenance_margin(_tripped(held.parameters, rotor, 0.0), speed,
                                               held.parameters.motor.friction * speed, rotor=rotor)) / speed
    print(f"{held.setpoint:.2f} rad/s, rotor {rotor}: simulated boundary {boundary:.5f}, static {static:.5f} "
          f"N m s/rad")
    for offset in GRID:
        b = boundary + offset
        if b < 0.0:
            continue
        predicted = lookahead.trip_outlook(snapshot, rotor, eq.pack(_tripped(held.parameters, rotor, b)))
        print(f"  b = {b:.5f}: simulated {'in step' if _stays_in_step(held, rotor, b) else 'out of step'}, "
              f"look-ahead {predicted}")
        assert predicted.in_step == _stays_in_step(held, rotor, b) == (offset < 0.0)
        assert predicted.in_step == (predicted.margin_bearing_loss > 0.0)
        assert b + predicted.margin_bearing_loss == pytest.approx(boundary, abs=2e-4)
        assert predicted.margin == pytest.approx(predicted.margin_bearing_loss * speed)


@pytest.mark.parametrize("b", [0.0, 0.0011, 0.0030])
def test_a_guess_only_speeds_the_search_up(held, b):
    """From an earlier margin, near or far off, the bisection ends at the same boundary (within its tolerance)."""
    packed = eq.pack(_tripped(held.parameters, 2, b))
    snapshot = lookahead.Snapshot.of(held)
    plain = lookahead.outlook(snapshot, packed, 2)
    for guess in (plain.margin_bearing_loss, plain.margin_bearing_loss + 3e-5, 0.5 * plain.margin_bearing_loss,
                  -plain.margin_bearing_loss, 3.0 * plain.margin_bearing_loss):
        guessed = lookahead.outlook(snapshot, packed, 2, guess=guess)
        assert guessed.in_step == plain.in_step
        assert guessed.margin_bearing_loss == pytest.approx(plain.margin_bearing_loss,
                                                            abs=lookahead.MARGIN_TOLERANCE), guess


def test_trip_outlook_refuses_a_third_rotor():
    held = ConveyorSimulation(load_preset(ROW_5B))
    with pytest.raises(ValueError, match="rotor"):
        lookahead.trip_outlook(lookahead.Snapshot.of(held), 3)


@pytest.mark.parametrize("b", [0.0070, 0.0074, 0.0078, 0.0082])
def test_vibsync_sim_fault_record_expects_what_follows(tmp_path, b):
    """vibsync-sim's JSON fault record: motor 2 trips at 50 Hz together with a bearing loss b on rotor 2;
    prediction.expected is what followed (the static margin, +0.28 N m and more here, expected "in step"
    for all four)."""
    data = {"preset": ROW_5B, "duration": 14.0, "decimation": 10,
            "initial": {"phi2": 3.14159, "omega1": 156.6, "omega2": 156.6, "omega_s": 157.08},
            "faults": [{"t": 6.0, "motor_supply": [True, False], "bearing_loss": [0.0, b]}]}
    scenario, out_json = tmp_path / "trip.yaml", tmp_path / "trip.json"
    scenario.write_text(yaml.safe_dump(data))
    assert main([str(scenario), "--json", str(out_json), "--quiet"]) == 0
    records = json.loads(out_json.read_text())["faults"]
    assert {record["kind"] for record in records} == {"motor_supply", "bearing_loss"}
    for record in records:
        prediction, followed = record["prediction"], record["followed"]
        print(b, record["kind"], prediction, {k: followed[k] for k in ("state", "in_step", "out_of_step_t")})
        assert prediction["static_margin"] > 0.25
        assert prediction["expected"] == ("in step" if followed["in_step"] else "out of step")
        assert (prediction["out_of_step_after"] is None) == (followed["out_of_step_t"] is None)


# --- the forecast (§5) ---------------------------------------------------------------------------

LEAD = 5.0   # [s] of simulated time a state change must be forecast before it happens


def _run_with_forecasts(name: str):
    """The scenario's run in 1 s blocks (batch.advance, as vibsync-sim) and a forecast after each block with the
    setpoint ramp of the last second (what the node sees of a ramp in progress): (state changes (t, to), forecasts)."""
    scenario = load_scenario(name)
    sim = scenario.create_simulation()
    estimator = SynchronizationEstimator(scenario.parameters, scenario.output_interval)
    estimator.update(sim.sample())
    interval, state, changes, forecasts = scenario.output_interval, estimator.status_values[1], [], []
    for second in range(int(scenario.duration)):
        times = second + interval * np.arange(1, round(1.0 / interval) + 1)
        before = np.round(times - interval, 9)
        rows = batch.advance(sim, estimator, times, np.full(len(times), scenario.decimation, np.int64),
                             scenario.setpoint.at(before), scenario.delta_m_load.at(before),
                             scenario.m_load_common.at(before))
        for row in rows[np.flatnonzero(np.diff(np.concatenate([[state], rows[:, batch.ROW.state]])))]:
            changes.append((round(float(row[batch.ROW.t]), 9), STATES[int(row[batch.ROW.state])]))
        state = rows[-1, batch.ROW.state]
        t = second + 1.0
        rate = scenario.setpoint.at(t) - scenario.setpoint.at(t - 1.0)
        forecasts.append(lookahead.forecast(lookahead.Snapshot.of(sim, estimator=estimator), setpoint_rate=rate))
    return changes, forecasts


@pytest.mark.slow
def test_forecast_names_each_state_change_of_the_fig7_ramp_5_s_ahead():
    """Fig. 7 (row 5b, 50 Hz, then the setpoint ramps down at 0.51 rad/s^2): every state change the run makes
    is in the forecast made at least LEAD seconds before it (the newest such one), to within 0.5 s: the
    forecast ramps the setpoint smoothly where the run holds it per output sample, and a lock reached after an
    unsynchronized passage moves with that (the last change, undesired near 126.7 s, by 0.34 s)."""
    changes, forecasts = _run_with_forecasts("fig7")
    assert len(changes) >= 6
    for t, to in changes:
        made = [f for f in forecasts if f.t <= t - LEAD]
        if not made:
            continue
        latest = made[-1]
        named = [(latest.t + after, state) for after, state in latest.changes]
        print(f"{to} at {t:.2f} s: forecast at {latest.t:.0f} s names {named}")
        assert any(state == to and abs(when - t) < 0.5 for when, state in named)
    held = [f for f in forecasts if not f.changes]
    assert held and all(f.state == f.changes[-1][1] for f in forecasts if f.changes)


def test_forecast_leaves_the_twin_as_it_was():
    """The forecast runs on copies: model and estimator are as they were (the start-up from rest is forecast)."""
    scenario = load_scenario("fig7")
    sim = scenario.create_simulation()
    estimator = SynchronizationEstimator(scenario.parameters, scenario.output_interval)
    estimator.update(sim.sample())
    y, memory, status = sim.y.copy(), estimator.memory.copy(), estimator.status_values.copy()
    ahead = lookahead.forecast(lookahead.Snapshot.of(sim, estimator=estimator), horizon=8.0)
    assert ahead.horizon == pytest.approx(8.0) and ahead.t == 0.0
    assert ahead.next_state == "desired" and 5.0 < ahead.change_in < 8.0   # the start-up to 50 Hz takes 5 s
    np.testing.assert_array_equal(sim.y, y)
    np.testing.assert_array_equal(estimator.memory, memory)
    np.testing.assert_array_equal(estimator.status_values, status)
