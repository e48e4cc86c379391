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
    run = Rundown(parameters, times, setpoints, dt=dt, point_p=point_p, alpha0=alpha0, delta_m_load=delta_m_load,
                  lead_in=lead_in)
    run.advance(len(run.steps))
    return run.result()


class Rundown:
    """``simulate_imu``'s run, sampled in pieces: ``advance(k)`` fills the samples up to k, so a caller that has seen
    enough of the run can stop it early (the samples are the same as in one piece). With ``every`` > 1 only the
    samples k with k % every == 0 are filled (the run itself is the same)."""

    def __init__(self, parameters: Parameters, times, setpoints, *, dt: float = DEFAULT_DT, point_p=(0.0, 0.0, 0.0),
                 alpha0: float = math.pi, delta_m_load: float = 0.0, lead_in: float = 5.0, every: int = 1):
        t = np.asarray(times, float)
        self.setpoint = np.asarray(setpoints, float)
        if t.ndim != 1 or t.shape != self.setpoint.shape or t.size < 2:
            raise ValueError("times and setpoints must be 1-d arrays of the same length (at least 2)")
        steps = np.rint(np.diff(t) / dt).astype(np.int64)
        if np.any(steps < 1) or np.max(np.abs(steps * dt - np.diff(t))) > 1e-6 * dt + 1e-9:
            raise ValueError(f"sample times must be spaced by whole model steps of dt = {dt} s")
        self.steps, self.dt, self.every = np.concatenate([[0], steps]), dt, int(every)
        self.y = _on_orbit(parameters, float(self.setpoint[0]), alpha0)
        self.loads = np.array([0.5 * delta_m_load, -0.5 * delta_m_load])
        self.packed, self.work = eq.pack(parameters), fast.new_work()
        self.point_p, self.gravity = np.asarray(point_p, float), np.asarray(GRAVITY, float)
        self.omega_s, self.finite = fast.rk4_steps(self.y, float(self.setpoint[0]), float(self.setpoint[0]),
                                                   self.loads, self.packed, dt, int(round(lead_in / dt)), self.work)
        self.imu, self.omega, self.alpha = np.empty((t.size, 6)), np.empty((t.size, 2)), np.empty(t.size)
        self.done = 0

    def advance(self, until: int) -> int:
        """Fill the samples before index ``until`` (at most all); returns how many are done (fewer where the model
        diverged)."""
        until = min(until, len(self.steps))
        if self.finite and self.done < until:
            done, self.omega_s = _run(self.y, self.omega_s, self.work, self.packed, self.dt, self.point_p,
                                      self.gravity, self.steps, self.setpoint, self.loads, self.imu, self.omega,
                                      self.alpha, self.done, until, self.every)
            self.finite, self.done = done == until, done
        return self.done

    def result(self) -> SimulatedRun:
        """The samples done so far; ``finite`` False where the model diverged."""
        done = self.done
        return SimulatedRun(self.imu[:done], self.omega[:done], self.alpha[:done],
                            self.finite and done == len(self.steps))


@numba.njit(cache=True, nogil=True)
def _run(y, omega_s, work, p, dt, point_p, gravity, steps, setpoints, loads, imu, omega, alpha, begin, end, every):
    """The loop of ``Rundown.advance``: for samples begin..end - 1, steps[k] model steps (at setpoints[k - 1]), then
    sample k if k % every == 0; returns the index after the last sample done and the inverter's output then."""
    outputs = np.empty(fast.OUTPUT_SIZE)
    for k in range(begin, end):
        if steps[k] > 0:
            omega_s, finite = fast.rk4_steps(y, omega_s, setpoints[k - 1], loads, p, dt, steps[k], work)
            if not finite:
                return k, omega_s
        if k % every:
            continue
        fast.outputs_into(y, omega_s, loads, p, point_p, gravity, outputs)
        imu[k] = outputs[_IMU:_IMU + 6]
        omega[k, 0], omega[k, 1] = y[eq.N_DOF + eq.PHI1], y[eq.N_DOF + eq.PHI2]
        alpha[k] = y[eq.PHI2] - y[eq.PHI1]
    return end, omega_s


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
