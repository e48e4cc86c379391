"""Fixed-step classical Runge-Kutta (RK4) stepper of the full model: the reference path.

State y = (q, u) with q, u as in ``equations`` (16 values); the inverter output speed
omega_s follows its ramp analytically inside the step, so a setpoint change between
steps is honoured exactly at the stage times. Setpoint and loads are held over a step.

Resisting loads act like dry friction (drive.py): each rotor's sliding direction is that of the
step's start and is held over the step, so the forces RK4 sees are smooth and its order 4 is kept.
A step in which a resisting load would turn a rotor back is cut at the stop, located by linear
interpolation of the rotor speed: the rotor's speed is set to exactly 0 there (it stands: a held
rotor keeps an acceleration of exactly 0 while its load can hold it) and the step is finished from
that state. A held rotor breaks away inside a step when its load can no longer hold it.
"""
from __future__ import annotations

import numpy as np

from . import drive
from .equations import (
    N_DOF,
    P_BREAKDOWN_SLIP_SPEED,
    P_BREAKDOWN_TORQUE,
    P_OMEGA_BASE,
    P_RAMP_DOWN,
    P_RAMP_UP,
    PHI1,
    PHI2,
    ROTOR_INDEX,
    accelerations,
)

N_STATE = 2 * N_DOF


def motor_torques(u: np.ndarray, omega_s: float, p: np.ndarray) -> np.ndarray:
    """Electromagnetic torques (M_el1, M_el2) [N m] of both motors fed at synchronous speed omega_s."""
    return np.array([drive.kloss_torque(u[j], omega_s, torque, slip_speed, p[P_OMEGA_BASE]) for j, torque, slip_speed
                     in zip((PHI1, PHI2), p[P_BREAKDOWN_TORQUE], p[P_BREAKDOWN_SLIP_SPEED])])


def sliding_directions(y: np.ndarray) -> np.ndarray:
    """Per rotor +1, -1 or 0 (standstill) from its speed in y (drive.sliding_direction)."""
    return np.array([drive.sliding_direction(y[N_DOF + j]) for j in ROTOR_INDEX])


def derivative(y: np.ndarray, omega_s: float, rotor_loads: np.ndarray, p: np.ndarray,
               directions: np.ndarray | None = None) -> np.ndarray:
    """dy/dt of the full model; rotor_loads = (M_load1, M_load2) [N m]: > 0 resisting, < 0 aiding (drive.py).

    ``directions``: the rotors' sliding directions that the resisting loads oppose (default: y's own).
    A rotor at standstill under a resisting load is held (drive.hold_torques): the response of the
    accelerations to a unit torque on each rotor gives the torque that keeps it at rest.
    """
    q, u = y[:N_DOF], y[N_DOF:]
    directions = sliding_directions(y) if directions is None else directions
    torques = motor_torques(u, omega_s, p) + [drive.load_torque(m, d) for m, d in zip(rotor_loads, directions)]
    held = [drive.is_held(m, d) for m, d in zip(rotor_loads, directions)]
    a = accelerations(q, u, torques, p)
    if any(held):
        response = [accelerations(q, u, torques + unit, p) - a for unit in np.eye(2)]  # per N m on rotor 1, 2
        g = [[response[j][i] for j in range(2)] for i in ROTOR_INDEX]
        lambda1, lambda2, *holds = drive.hold_torques(a[PHI1], a[PHI2], *g[0], *g[1], *rotor_loads, *held)
        a = a + lambda1 * response[0] + lambda2 * response[1]
        for j, holds_j in zip(ROTOR_INDEX, holds):
            if holds_j:
                a[j] = 0.0  # exactly at rest
    return np.concatenate((u, a))


def inverter_speed(omega_s: float, setpoint: float, p: np.ndarray, duration: float) -> float:
    """omega_s after ``duration`` of ramping toward ``setpoint``."""
    return drive.ramp_toward(omega_s, setpoint, p[P_RAMP_UP], p[P_RAMP_DOWN], duration)


def _rk4(y, omega_s, setpoint, rotor_loads, directions, p, h):
    """One classical RK4 step of length h with the sliding directions held: the new state and inverter speed."""
    omega_half = inverter_speed(omega_s, setpoint, p, 0.5 * h)
    omega_end = inverter_speed(omega_s, setpoint, p, h)
    k1 = derivative(y, omega_s, rotor_loads, p, directions)
    k2 = derivative(y + 0.5 * h * k1, omega_half, rotor_loads, p, directions)
    k3 = derivative(y + 0.5 * h * k2, omega_half, rotor_loads, p, directions)
    k4 = derivative(y + h * k3, omega_end, rotor_loads, p, directions)
    return y + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), omega_end


def rk4_step(y: np.ndarray, omega_s: float, setpoint: float, rotor_loads: np.ndarray, p: np.ndarray,
             dt: float) -> tuple[np.ndarray, float]:
    """One step of length dt: the new state and the new inverter speed (a stop of a rotor located inside it)."""
    remaining = dt
    for _ in range(3):  # at most one stop per rotor, then the rest of the step
        directions = sliding_directions(y)
        candidate, omega_end = _rk4(y, omega_s, setpoint, rotor_loads, directions, p, remaining)
        fraction, stopped = stop_fraction(y, candidate, rotor_loads, directions)
        if stopped < 0:
            return candidate, omega_end
        h = fraction * remaining
        y, omega_s = _rk4(y, omega_s, setpoint, rotor_loads, directions, p, h)
        stand_still(y, rotor_loads, directions, stopped)
        remaining -= h
        if remaining <= 0.0:
            break
    return y, omega_s


def stand_still(y: np.ndarray, rotor_loads: np.ndarray, directions: np.ndarray, stopped: int) -> None:
    """Set to exactly 0 the speed of rotor ``stopped`` and of any other that its resisting load has turned back."""
    for rotor, j in enumerate(ROTOR_INDEX):
        if rotor == stopped or drive.stop_fraction(rotor_loads[rotor], directions[rotor], 1.0, y[N_DOF + j]) <= 1.0:
            y[N_DOF + j] = 0.0


def stop_fraction(y: np.ndarray, candidate: np.ndarray, rotor_loads: np.ndarray, directions: np.ndarray):
    """(fraction of the step at which a resisting load first stops a rotor, that rotor) or (1.0, -1) if none."""
    fraction, stopped = 1.0, -1
    for rotor, j in enumerate(ROTOR_INDEX):
        at = drive.stop_fraction(rotor_loads[rotor], directions[rotor], y[N_DOF + j], candidate[N_DOF + j])
        if at <= 1.0 and (stopped < 0 or at < fraction):
            fraction, stopped = at, rotor
    return fraction, stopped
