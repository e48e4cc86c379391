"""The outcome of holding a setpoint (issue 18 §1; docs/model.md "Held speeds"): which state the pair ends in
and at which speed, from the averaged speed dynamics with drivability.py's holding torques and the locks'
growth rates of stability.py (averaged model and Floquet exponents). No ROS, no Rerun."""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from . import analysis, drivability, stability
from .parameters import Parameters

ESCAPE_PHASE = 1.0
"""[rad] a lock whose phase deviation has grown to this is lost (the pair leaves it)."""

PHASE_FLOOR = 1e-3
"""[rad] the smallest phase deviation a lock keeps (imperfections): an instability grows from at least this."""

ARRIVAL_PHASE = 0.3
"""[rad] phase deviation with which a pair arrives in a lock from the other lock or from slipping."""

GROWTH_STEP = 0.25
"""[rad/s] speed step of the growth-rate tables (``growth_tables``), interpolated linearly."""

LOCKS = ("desired", "undesired")


@dataclass(frozen=True)
class HeldOutcome:
    """What a setpoint held from a start at it leads to (``held_outcome``)."""

    state: str            # "desired", "undesired" or "unsynchronized"
    omega: float          # mean rotor speed it settles at [rad/s]
    captured: bool        # omega lies more than drivability.CAPTURE_SLIP below the suspension-free speed
    route: tuple          # the states passed through, in order, with the speed each was left or held at


@functools.lru_cache(maxsize=16)
def growth_tables(parameters: Parameters) -> tuple[np.ndarray, dict]:
    """(speeds, {lock: growth rate}) on a grid GROWTH_STEP apart up to 1.05 omega_max: the largest real part of
    the lock's non-neutral roots (stability.synchronous_eigenvalues, max with stability.floquet_growth where
    that is computed) [1/s]; > 0 a perturbation of the lock grows at that rate."""
    speeds = np.arange(GROWTH_STEP, 1.05 * parameters.omega_max + GROWTH_STEP, GROWTH_STEP)
    rates = {}
    for lock in LOCKS:
        roots = stability.synchronous_eigenvalues(parameters, speeds, stability.STATES[lock])
        averaged = np.nan_to_num(np.max(roots.real, axis=-1), nan=np.inf)
        rates[lock] = np.maximum(averaged, stability.floquet_growth_table(parameters, speeds, lock, averaged))
    return speeds, rates


def held_outcome(parameters: Parameters, omega_s: float, alpha0: float, duration: float = 60.0) -> HeldOutcome:
    """Predicted outcome of holding the setpoint omega_s [rad/s] for ``duration`` [s] from the rotors at omega_s,
    phase difference alpha0 [rad]: the averaged speed dynamics J_r omega' = M_el(omega, omega_s) - M_hold(omega)
    of the state the pair is in, walked on drivability's CAPTURE_STEP grid, while the phase deviation from its
    lock grows or decays at the lock's growth rate (``growth_tables``). A lock whose deviation reaches ESCAPE_PHASE is
    lost: to the other lock where that holds for the rest of ``duration`` at the speed it settles at
    (``_lock_or_slip``), else to slipping (unsynchronized, the largest M_hold over alpha), which does not hold a
    balance narrower than its rotors' ``slip_swing`` above a deficit (``_crossed_windows``) and ends in a lock
    as the lost one does. It ends where the torque balances in a state that is held there, or after ``duration``."""
    spacing = drivability.CAPTURE_STEP
    speeds = np.arange(omega_s, max(omega_s - drivability.CAPTURE_SPAN, spacing), -spacing)
    surplus = {state: drivability.motor_torque(parameters, speeds, omega_s)
               - drivability.holding_torque(parameters, speeds, state, omega_s)
               for state in (*LOCKS, "unsynchronized")}
    surplus["unsynchronized"] = _crossed_windows(parameters, speeds, surplus["unsynchronized"])
    grid, rates = growth_tables(parameters)
    growth = {lock: np.interp(speeds, grid, rates[lock]) for lock in LOCKS}
    inertia = analysis.general_model(parameters).rotor_inertia
    distance = {lock: abs(math.remainder(alpha0 - drivability.STATE_PHASES[lock], 2.0 * math.pi)) for lock in LOCKS}
    state = min(LOCKS, key=distance.get)
    deviation, index, t, route = max(distance[state], PHASE_FLOOR), 0, 0.0, []
    while t < duration:
        if state not in LOCKS or deviation >= ESCAPE_PHASE:
            state, deviation = _lock_or_slip(state, {lock: growth[lock][_balance(surplus[lock], index)]
                                                     for lock in LOCKS}, duration - t, route, speeds[index])
        torque = surplus[state][index]
        step = 1 if torque < 0.0 else -1
        settled = (torque >= 0.0) and (index == 0 or surplus[state][index - 1] < 0.0) or not (
            0 <= index + step < len(speeds))
        rate = growth[state][index] if state in LOCKS else 0.0
        if settled:
            if state == "unsynchronized" or rate <= 0.0:
                break
            dt = math.log(ESCAPE_PHASE / deviation) / rate + 1e-9
        else:
            dt = inertia * spacing / max(abs(torque), 1e-9)
            index += step
        t += dt
        if state in LOCKS:
            deviation = min(max(deviation * math.exp(rate * dt), PHASE_FLOOR), 10.0)
    route.append((state, float(speeds[index])))
    omega = float(speeds[index])
    return HeldOutcome(state, omega, bool(drivability.captured(parameters, omega_s, omega)), tuple(route))


def slip_swing(parameters: Parameters, omega) -> np.ndarray:
    """Swing [rad/s] of each rotor's speed about the pair's mean while the pair slips at omega: the phase
    difference falls from the unstable lock to the stable one through the synchronization potential, 2 M_sync,max
    deep, with the pair's reduced inertia J_r / 2 for the difference, so |alpha'| reaches sqrt(8 M_sync,max / J_r)
    and each rotor sqrt(2 M_sync,max / J_r) (analysis.general_sync_moment_amplitude, damped)."""
    moment = np.abs(analysis.general_sync_moment_amplitude(parameters, omega, damping=True))
    return np.sqrt(2.0 * moment / analysis.general_model(parameters).rotor_inertia)


def _crossed_windows(parameters: Parameters, speeds: np.ndarray, surplus: np.ndarray) -> np.ndarray:
    """The slipping pair's surplus torque with the balances it cannot hold made negative: a run of speeds with
    surplus >= 0 above a deficit (a resonance below) narrower than the rotors' ``slip_swing`` at its top, which
    carries a rotor through into the deficit, gets the deficit's largest shortfall (descending speed grid)."""
    out = surplus.copy()
    held_speeds = np.flatnonzero(surplus >= 0.0)
    if held_speeds.size == 0:
        return out
    runs = np.split(held_speeds, np.flatnonzero(np.diff(held_speeds) > 1) + 1)
    for run, below in zip(runs, [*runs[1:], [len(speeds)]]):
        deficit = surplus[run[-1] + 1:below[0]]
        if deficit.size and speeds[run[0]] - speeds[run[-1]] < slip_swing(parameters, speeds[run[0]]):
            out[run] = np.min(deficit)      # crossed as fast as the pair falls through the deficit
    return out


def _balance(surplus: np.ndarray, index: int) -> int:
    """Index of the torque balance a state moves to from ``index`` on the descending speed grid: up while the
    surplus is >= 0, down while it is < 0 (the end of the grid where none is reached)."""
    if surplus[index] >= 0.0:
        while index > 0 and surplus[index - 1] >= 0.0:
            index -= 1
        return index
    while index + 1 < len(surplus) and surplus[index] < 0.0:
        index += 1
    return index


def _lock_or_slip(state: str, rates: dict, remaining: float, route: list, omega: float) -> tuple[str, float]:
    """The state after a lock is lost or while the pair slips: the other lock (or, slipping, either) where the
    pair would hold it for the ``remaining`` time [s], its growth rate ``rates`` at the speed it settles at there
    (a deviation grows from ARRIVAL_PHASE to ESCAPE_PHASE no sooner), the least unstable first; else slipping."""
    hold = math.log(ESCAPE_PHASE / ARRIVAL_PHASE)
    held_locks = [lock for lock in LOCKS if lock != state and (rates[lock] <= 0.0 or hold / rates[lock] > remaining)]
    new = min(held_locks, key=rates.get) if held_locks else "unsynchronized"
    if new != state:
        route.append((state, float(omega)))
    return new, ARRIVAL_PHASE
