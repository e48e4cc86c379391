"""Many output samples in one compiled call: the model stepped and sampled, its estimator updated.

``vibsync-sim`` and ``vibsync-sweep`` run a scenario as blocks of output samples. For each
sample k of a block the caller gives its time, the number of model steps before it and the
inputs held over those steps (inverter setpoint [rad/s], differential and common load [N m],
eq 4.5); ``advance`` steps the model (fast.rk4_steps), derives its outputs
(fast.outputs_into), updates the synchronization estimator (estimator.digest) and writes
one row of ROW_FIELDS. That is what ConveyorSimulation.step and .sample and
SynchronizationEstimator.update do per sample, with the same arithmetic, without a Python
object per sample: test/test_sim_cli.py holds the CSV and JSON of both paths equal bit for bit.
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from . import estimator, fast
from .equations import N_DOF, PHI, PHI1, PHI2, PSI, THETA, X, Y, Z
from .estimator import (
    M_REJECTED,
    S_M_SYNC_MAX,
    S_MARGIN,
    S_OMEGA,
    S_PHASE_LAG,
    S_SLIP_COUNT,
    S_STATE,
    SynchronizationEstimator,
)
from .jit import numba
from .simulation import ConveyorSimulation

ROW_FIELDS = ("t", "omega1", "omega2", "phi1", "phi2", "alpha", "x_c", "y_c", "z_c", "psi", "theta", "phi",
              "m_el1", "m_el2", "delta_m_load", "state", "omega_s", "setpoint", "m_sync_max", "margin",
              "phase_lag", "slip_count", "omega", "x_c_rate", "y_c_rate", "psi_rate")
"""One output sample [SI]: the Sample values of sim_cli.CSV_COLUMNS (state as its code in estimator.STATES,
then the estimator's M_sync,max, margin, phase lag and slip count), the estimator's filtered mean
rotor speed ``omega`` [rad/s] and the rates of x_C, y_C [m/s] and Psi [rad/s]."""

ROW = namedtuple("Row", ROW_FIELDS)(*range(len(ROW_FIELDS)))
"""Column of each ROW_FIELDS entry: rows[:, ROW.y_c]."""

M_EL1, M_EL2 = fast.OUTPUT_M_EL, fast.OUTPUT_M_EL + 1
"""M_el1, M_el2 in the fast.outputs_into vector (as ConveyorSimulation.sample reads them)."""

_compile = numba.njit(cache=True, nogil=True, error_model="numpy")


def advance(simulation: ConveyorSimulation, synchronization: SynchronizationEstimator,
            times, steps, setpoints, delta_m_loads, common_loads) -> np.ndarray:
    """Rows (len(steps) x ROW_FIELDS) of the next output samples; ``simulation`` ends at the last one.

    Sample k comes after steps[k] model steps with the setpoint, dM and common load of index k
    held, at time times[k]. A sample the estimator rejects (not finite) repeats its last status, as
    SynchronizationEstimator.update does.
    Fewer rows than samples: the model diverged in the step after the last row (``simulation``
    is left at that row).
    """
    rows = np.empty((len(steps), len(ROW_FIELDS)))
    done, simulation.omega_s = _advance(
        simulation.y, simulation.omega_s, fast.new_work(), simulation.packed, simulation.dt, simulation.point_p,
        simulation.gravity, np.asarray(times, float), np.asarray(steps, np.int64), np.asarray(setpoints, float),
        np.asarray(delta_m_loads, float), np.asarray(common_loads, float),
        synchronization.memory, synchronization.packed_tables, synchronization.status_values, rows)
    synchronization.resume()
    if done:
        simulation.t = float(rows[done - 1, ROW.t])
        simulation.set_speed_setpoint(float(setpoints[done - 1]))
        simulation.set_loads(float(delta_m_loads[done - 1]), float(common_loads[done - 1]))
    return rows[:done]


@_compile
def _advance(y, omega_s, work, p, dt, point_p, gravity, times, steps, setpoints, delta_m_loads, common_loads,
             memory, tables, status, rows):
    """The loop of ``advance``; returns (rows written, inverter speed omega_s at the last row)."""
    loads, outputs, before = np.empty(2), np.empty(fast.OUTPUT_SIZE), np.empty_like(y)
    for k in range(steps.shape[0]):
        loads[0] = common_loads[k] + 0.5 * delta_m_loads[k]          # eq 4.5, as simulation._split_loads
        loads[1] = common_loads[k] - 0.5 * delta_m_loads[k]
        before[:] = y
        stepped, finite = fast.rk4_steps(y, omega_s, setpoints[k], loads, p, dt, steps[k], work)
        if not finite:
            y[:] = before
            return k, omega_s
        omega_s = stepped
        fast.outputs_into(y, omega_s, loads, p, point_p, gravity, outputs)
        t, phi_difference = times[k], y[PHI2] - y[PHI1]
        omega, delta_m = 0.5 * (y[N_DOF + PHI1] + y[N_DOF + PHI2]), loads[0] - loads[1]
        if np.isfinite(t) and np.isfinite(phi_difference) and np.isfinite(omega) and np.isfinite(delta_m):
            estimator.digest(memory, tables, t, phi_difference, omega, delta_m, status)
        else:
            memory[M_REJECTED] += 1.0
        _write_row(rows[k], t, y, outputs, delta_m, omega_s, setpoints[k], status)
    return steps.shape[0], omega_s


@_compile
def _write_row(row, t, y, outputs, delta_m, omega_s, setpoint, status):
    row[ROW.t], row[ROW.omega1], row[ROW.omega2] = t, y[N_DOF + PHI1], y[N_DOF + PHI2]
    row[ROW.phi1], row[ROW.phi2], row[ROW.alpha] = y[PHI1], y[PHI2], estimator.wrap_to_pi(y[PHI2] - y[PHI1])
    row[ROW.x_c], row[ROW.y_c], row[ROW.z_c] = y[X], y[Y], y[Z]
    row[ROW.psi], row[ROW.theta], row[ROW.phi] = y[PSI], y[THETA], y[PHI]
    row[ROW.m_el1], row[ROW.m_el2], row[ROW.delta_m_load] = outputs[M_EL1], outputs[M_EL2], delta_m
    row[ROW.state], row[ROW.omega_s], row[ROW.setpoint] = status[S_STATE], omega_s, setpoint
    row[ROW.m_sync_max], row[ROW.margin] = status[S_M_SYNC_MAX], status[S_MARGIN]
    row[ROW.phase_lag] = status[S_PHASE_LAG]
    row[ROW.slip_count], row[ROW.omega] = status[S_SLIP_COUNT], status[S_OMEGA]
    row[ROW.x_c_rate], row[ROW.y_c_rate], row[ROW.psi_rate] = y[N_DOF + X], y[N_DOF + Y], y[N_DOF + PSI]
