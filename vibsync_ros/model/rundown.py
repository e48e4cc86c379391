"""The IMU of a recorded inverter run, simulated: what the twin's IMU at P reads under a setpoint series.

``simulate_imu`` drives the full model (the compiled RK4 path of fast.py, the same equations and step
as the twin) with a sampled setpoint series and returns the virtual IMU's six channels at the
sample times (kinematics.body_point: specific force and angular velocity in body axes). It is the
forward model of the calibration (vibsync_ros/calibration.py): one call per parameter set, no Python
per step.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import analysis, fast
from . import equations as eq
from .integrator import N_STATE
from .jit import numba
from .parameters import Parameters
from .simulation import DEFAULT_DT, GRAVITY

IMU_CHANNELS = ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz")
"""Specific force [m/s^2] and angular velocity [rad/s] in body axes, the twin's IMU convention."""
_IMU = N_STATE + 9   # first IMU value in the fast.outputs_into vector (kinematics.body_point's out[9:15])


class SimulatedRun(NamedTuple):
    """The simulated run at the requested sample times."""

    imu: np.ndarray        # (n, 6) IMU_CHANNELS [m/s^2, rad/s]
    omega: np.ndarray      # (n, 2) rotor speeds relative to the trough [rad/s]
    alpha: np.ndarray      # (n,) phi2 - phi1 [rad], unwrapped
    finite: bool           # False: the model diverged; the arrays end at the last finite sample


def simulate_imu(parameters: Parameters, times, setpoints, *, dt: float = DEFAULT_DT, point_p=(0.0, 0.0, 0.0),
                 alpha0: float = math.pi, delta_m_load: float = 0.0, lead_in: float = 5.0) -> SimulatedRun:
    """The IMU at ``point_p`` [m, body axes] at ``times`` [s] (ascending, spaced by whole steps of ``dt``).

    The inverter follows ``setpoints`` [rad/s] (setpoints[k] holds from times[k] to times[k+1]; the
    inverter's ramp limits apply). Before times[0] the machine runs ``lead_in`` seconds at setpoints[0]
    from the rotors at that speed with phase difference ``alpha0`` [rad] and the body at rest, so the run
    starts settled as a recording taken in operation does. ``delta_m_load`` [N m] is the differential
    load of eq 4.5, split as the twin splits it.
    """
    t = np.asarray(times, float)
    setpoint = np.asarray(setpoints, float)
    if t.ndim != 1 or t.shape != setpoint.shape or t.size < 2:
        raise ValueError("times and setpoints must be 1-d arrays of the same length (at least 2)")
    steps = np.rint(np.diff(t) / dt).astype(np.int64)
    if np.any(steps < 1) or np.max(np.abs(steps * dt - np.diff(t))) > 1e-6 * dt + 1e-9:
        raise ValueError(f"sample times must be spaced by whole model steps of dt = {dt} s")
    y = _on_orbit(parameters, float(setpoint[0]), alpha0)
    loads = np.array([0.5 * delta_m_load, -0.5 * delta_m_load])
    packed = eq.pack(parameters)
    work = fast.new_work()
    omega_s, finite = fast.rk4_steps(y, float(setpoint[0]), float(setpoint[0]), loads, packed, dt,
                                     int(round(lead_in / dt)), work)
    imu, omega, alpha = np.empty((t.size, 6)), np.empty((t.size, 2)), np.empty(t.size)
    done = _run(y, omega_s, work, packed, dt, np.asarray(point_p, float), np.asarray(GRAVITY, float),
                np.concatenate([[0], steps]), setpoint, loads, imu, omega, alpha) if finite else 0
    return SimulatedRun(imu[:done], omega[:done], alpha[:done], done == t.size)


@numba.njit(cache=True, nogil=True)
def _run(y, omega_s, work, p, dt, point_p, gravity, steps, setpoints, loads, imu, omega, alpha):
    """The loop of ``simulate_imu``: steps[k] model steps (at setpoints[k - 1]), then sample k; returns samples done."""
    outputs = np.empty(fast.OUTPUT_SIZE)
    for k in range(steps.shape[0]):
        if steps[k] > 0:
            omega_s, finite = fast.rk4_steps(y, omega_s, setpoints[k - 1], loads, p, dt, steps[k], work)
            if not finite:
                return k
        fast.outputs_into(y, omega_s, loads, p, point_p, gravity, outputs)
        imu[k] = outputs[_IMU:_IMU + 6]
        omega[k, 0], omega[k, 1] = y[eq.N_DOF + eq.PHI1], y[eq.N_DOF + eq.PHI2]
        alpha[k] = y[eq.PHI2] - y[eq.PHI1]
    return steps.shape[0]


def _on_orbit(parameters: Parameters, omega: float, alpha: float) -> np.ndarray:
    """State vector: rotors at speed omega [rad/s], phi1 = 0, phi2 = alpha, body on the linear orbit there."""
    y = np.zeros(N_STATE)
    y[eq.PHI2] = alpha
    y[eq.N_DOF + eq.PHI1] = y[eq.N_DOF + eq.PHI2] = omega
    amplitudes = analysis.general_steady_state(parameters, omega, alpha, damping=True)
    if np.all(np.isfinite(amplitudes)):
        y[:eq.PHI1] = amplitudes.real                       # q = Re[A exp(i phi1)] at phi1 = 0
        y[eq.N_DOF:eq.N_DOF + eq.PHI1] = (1j * omega * amplitudes).real
    return y
