"""Fixed-step classical Runge-Kutta (RK4) stepper of the full model: the reference path.

State y = (q, u) with q, u as in ``equations`` (16 values); the inverter output speed
omega_s follows its ramp analytically inside the step, so a setpoint change between
steps is honoured exactly at the stage times. Setpoint and loads are held over a step.
"""
from __future__ import annotations

import numpy as np

from . import drive
from .equations import (N_DOF, P_BREAKDOWN_SLIP_SPEED, P_BREAKDOWN_TORQUE, P_OMEGA_BASE, P_RAMP_DOWN,
                        P_RAMP_UP, PHI1, PHI2, accelerations)

N_STATE = 2 * N_DOF


def motor_torques(u: np.ndarray, omega_s: float, p: np.ndarray) -> np.ndarray:
    """Electromagnetic torques (M_el1, M_el2) [N m] of both motors fed at synchronous speed omega_s."""
    return np.array([drive.kloss_torque(u[j], omega_s, torque, slip_speed, p[P_OMEGA_BASE]) for j, torque, slip_speed
                     in zip((PHI1, PHI2), p[P_BREAKDOWN_TORQUE], p[P_BREAKDOWN_SLIP_SPEED])])


def derivative(y: np.ndarray, omega_s: float, rotor_loads: np.ndarray, p: np.ndarray) -> np.ndarray:
    """dy/dt of the full model; rotor_loads = (M_load1, M_load2) opposing rotation [N m]."""
    q, u = y[:N_DOF], y[N_DOF:]
    torques = motor_torques(u, omega_s, p) - rotor_loads
    return np.concatenate((u, accelerations(q, u, torques, p)))


def inverter_speed(omega_s: float, setpoint: float, p: np.ndarray, duration: float) -> float:
    """omega_s after ``duration`` of ramping toward ``setpoint``."""
    return drive.ramp_toward(omega_s, setpoint, p[P_RAMP_UP], p[P_RAMP_DOWN], duration)


def rk4_step(y: np.ndarray, omega_s: float, setpoint: float, rotor_loads: np.ndarray, p: np.ndarray,
             dt: float) -> tuple[np.ndarray, float]:
    """One RK4 step of length dt: the new state and the new inverter speed."""
    omega_half = inverter_speed(omega_s, setpoint, p, 0.5 * dt)
    omega_end = inverter_speed(omega_s, setpoint, p, dt)
    k1 = derivative(y, omega_s, rotor_loads, p)
    k2 = derivative(y + 0.5 * dt * k1, omega_half, rotor_loads, p)
    k3 = derivative(y + 0.5 * dt * k2, omega_half, rotor_loads, p)
    k4 = derivative(y + dt * k3, omega_end, rotor_loads, p)
    return y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), omega_end
