"""Loads on the rotor shafts (eq 4.5): a resisting moment acts like dry friction, an aiding one as it is.

A resisting moment opposes rotation: it cannot accelerate a rotor, it stalls one whose motor it
exceeds and holds it at standstill up to its magnitude and no more. The presets' motors give
2.5 N m at breakdown and only 0.12 N m at standstill on 50 Hz (a stiff drive, docs/drive.md).
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vibsync_ros.model import drive
from vibsync_ros.model import equations as eq
from vibsync_ros.model.integrator import derivative, inverter_speed
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.simulation import ConveyorSimulation

ROTOR_SPEEDS = slice(8 + eq.PHI1, 8 + eq.PHI2 + 1)
ROTOR_ANGLES = slice(eq.PHI1, eq.PHI2 + 1)


def _at_50_hz(path="fast"):
    sim = ConveyorSimulation(load_preset("table1_5b_7c"), path=path)
    sim.y[eq.PHI2] = math.pi
    sim.step(7000)
    assert np.all(sim.y[ROTOR_SPEEDS] > 155.0)
    return sim


def _run(sim, seconds):
    """Step by step: rotor angles and speeds after every step."""
    angles, speeds = [], []
    for _ in range(round(seconds / sim.dt)):
        sim.step(1)
        angles.append(sim.y[ROTOR_ANGLES].copy())
        speeds.append(sim.y[ROTOR_SPEEDS].copy())
    return np.array(angles), np.array(speeds)


def test_standstill_torque_of_the_presets_motors():
    """The numbers the tests below rely on: 0.12 N m at standstill, 2.5 N m at breakdown (50 Hz)."""
    p = eq.pack(load_preset("table1_5b_7c"))
    omega_s = p[eq.P_OMEGA_BASE]
    args = (p[eq.P_BREAKDOWN_TORQUE][0], p[eq.P_BREAKDOWN_SLIP_SPEED][0], omega_s)
    assert drive.kloss_torque(0.0, omega_s, *args) == pytest.approx(0.1197, abs=1e-4)
    assert drive.kloss_torque(omega_s - args[1], omega_s, *args) == pytest.approx(2.5)


@pytest.mark.parametrize("load", [3.0, 1000.0])
def test_a_load_above_the_breakdown_torque_stalls_the_rotors_and_never_reverses(load):
    """[3, 3] stalls both rotors within 2.5 s, [1000, 1000] within 5 ms; neither turns them back, nothing diverges."""
    sim = _at_50_hz()
    start = sim.y[ROTOR_ANGLES].copy()
    sim.set_rotor_loads(load, load)
    angles, speeds = _run(sim, 3.0)
    assert np.all(speeds >= 0.0)                                           # never backwards
    assert np.all(np.diff(np.vstack((start, angles)), axis=0) >= -1e-9)    # the angle never goes back
    stalled = np.argmax(np.all(speeds == 0.0, axis=1))
    assert 0 < stalled * sim.dt < (2.5 if load < 10 else 5e-3)
    assert np.all(speeds[stalled:] == 0.0)                                 # exactly at rest from then on
    assert np.all(angles[stalled:] == angles[stalled])
    assert np.all(np.isfinite(sim.y)) and np.abs(sim.y[:6]).max() < 1e-2  # the trough comes to rest with them


def test_a_stalled_rotor_is_held_up_to_its_load_and_restarts_below_its_motor_torque():
    """Stalled at 50 Hz: a load of 1 N m holds it (motor: 0.12 N m at standstill); 0.05 N m lets it start again.

    (Started direct-on-line at 50 Hz with so little torque, the pair then hangs at the trough's y resonance,
    27 rad/s: the Sommerfeld effect. The inverter's own ramp from 0 Hz has the breakdown torque to pass it.)
    """
    sim = _at_50_hz()
    sim.set_rotor_loads(3.0, 3.0)
    sim.step(3000)
    sim.set_rotor_loads(1.0, 1.0)        # below breakdown, above what the motor gives at standstill
    angles, speeds = _run(sim, 1.0)
    assert np.all(speeds == 0.0) and np.all(angles == angles[0])
    sim.set_rotor_loads(0.05, 0.05)
    _, speeds = _run(sim, 3.0)
    assert np.all(speeds > 0.0)                                            # breaks away at once, runs up
    assert np.all(speeds[-1] > 9.0)                                        # (0.12 - 0.05) N m / 0.022 kg m^2 x 3 s



def test_an_aiding_load_drives_the_rotor_as_it_is():
    """A negative load (eq 4.5's rotor 2) adds its torque in the forward direction, also from standstill.

    Rotor 1's small resisting load holds it against the trough's reaction to rotor 2's start.
    """
    parameters = load_preset("table1_5b_7c").replace("motor", rated_torque=1e-12)  # no motor torque
    sim = ConveyorSimulation(parameters)
    sim.set_rotor_loads(0.01, -0.2)
    sim.step(100)
    d = sim.parameters.conveyor.J_w + sim.parameters.conveyor.m_w * sim.parameters.conveyor.e ** 2
    assert sim.y[8 + eq.PHI1] == 0.0
    assert sim.y[8 + eq.PHI2] == pytest.approx(0.2 / d * 0.1, rel=2e-2)  # the trough takes a little of it


def _error_with_a_sliding_load(dt, reference, y0, loads):
    sim = ConveyorSimulation(load_preset("table1_5b_7c"), dt=dt)
    sim.y, sim.omega_s = y0.copy(), 100.0
    sim.set_rotor_loads(*loads)
    sim.step(round(0.5 / dt))
    return np.abs(sim.y[:6] - reference[:6]).max() / np.abs(reference[:6]).max()


def test_rk4_keeps_fourth_order_with_resisting_loads_on_turning_rotors():
    """Rotors at 95 and 98 rad/s under 0.4 and 0.3 N m, inverter ramping up, 0.5 s: order 4 against DOP853."""
    parameters = load_preset("table1_5b_7c")
    p, loads = eq.pack(parameters), np.array([0.4, 0.3])
    y0 = np.zeros(16)
    y0[eq.PHI2], y0[ROTOR_SPEEDS] = 0.5, (95.0, 98.0)
    setpoint = parameters.inverter.omega_setpoint
    reference = solve_ivp(lambda t, y: derivative(y, inverter_speed(100.0, setpoint, p, t), loads, p), (0.0, 0.5),
                          y0, method="DOP853", rtol=1e-12, atol=1e-15).y[:, -1]
    errors = np.array([_error_with_a_sliding_load(dt, reference, y0, loads) for dt in (1e-3, 5e-4, 2.5e-4)])
    orders = np.log2(errors[:-1] / errors[1:])
    assert np.all(np.abs(orders - 4.0) < 0.25), (errors, orders)


def test_both_paths_stall_hold_and_restart_alike():
    """A stall under [40, 30] N m, a hold, a restart under [0.05, 0.02]: fast and reference paths agree."""
    start = _at_50_hz()
    sims = [ConveyorSimulation(load_preset("table1_5b_7c"), path=path) for path in ("fast", "reference")]
    for sim in sims:
        sim.y, sim.omega_s = start.y.copy(), start.omega_s
        sim.set_rotor_loads(40.0, 30.0)
        sim.step(200)
        assert np.all(sim.y[ROTOR_SPEEDS] == 0.0)
        sim.set_rotor_loads(0.05, 0.02)
        sim.step(300)
    fast, reference = sims
    assert np.all(fast.y[ROTOR_SPEEDS] > 0.5)
    np.testing.assert_allclose(fast.y, reference.y, rtol=1e-9, atol=1e-12)
