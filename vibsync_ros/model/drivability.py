"""Drivability of the synchronous states (issue 18 §1): the torque each orbit draws and what the motors hold.

On the synchronous orbit of a state the body's motion acts against each rotor with a mean moment
<M_vib,i> (eq 4.1 averaged; analysis._rotor_means, to second order in the rotors' speed ripple). Their
sum is the power the orbit draws from the drive, the suspension's damping (eq 2.10) and the drives' own
slip losses over the speed ripple, divided by omega. Each motor of the pair then carries the holding torque

    M_hold = b_r omega + M_load,common + (<M_vib1> + <M_vib2> - dM_el1 - dM_el2) / 2

(b_r the bearing loss, dM_el,i the mean change of the motor torque over the ripple; a differential load
changes the motors' shares, not their sum). The orbit is computed with the drive's slip stiffness at the
operating point (omega, omega_s) of the Kloss curve (drive.py). Unsynchronized, the phase difference
runs through every value and the pair carries the mean over alpha.

The Kloss characteristic gives at most the breakdown torque M_k. Near a suspension resonance M_hold peaks
far above it (row 5b, undesired, ~98 rad/s: ~30 N m against 2.5 N m): no setpoint holds the pair there.
Started at a setpoint omega_s, the speed falls to the highest omega <= omega_s where the motor supplies
M_hold (``settled_speed``; M_el - M_hold > 0 just below it, < 0 just above). Where that lies more than
CAPTURE_SLIP below the suspension-free speed (``free_speed``) the speed is captured below a resonance
(the Sommerfeld effect). No ROS, no Rerun; vectorized over the speeds.
"""
from __future__ import annotations

import math

import numpy as np

from . import analysis
from .parameters import Parameters

CAPTURE_SLIP = 0.5
"""[rad/s] the settled speed lies this far below the suspension-free one: the speed is captured (Sommerfeld)."""

CAPTURE_STEP = 0.02
"""[rad/s] speed step of the grid on which ``settled_speed`` looks for the torque balance."""

CAPTURE_SPAN = 60.0
"""[rad/s] how far below the setpoint ``settled_speed`` looks for it; nan if none is found."""

UNSYNCHRONIZED_PHASES = 8
"""Phase differences over which the unsynchronized pair's holding torque is averaged (M_hold is a
trigonometric polynomial of degree <= 2 in alpha: 8 samples give its mean exactly)."""

STATE_PHASES = {"desired": math.pi, "undesired": 0.0}


def breakdown_torque(parameters: Parameters, omega_s) -> np.ndarray:
    """Largest torque M_k one motor gives on the synchronous speed omega_s (field weakening above base) [N m]."""
    s = np.abs(np.asarray(omega_s, float))
    return parameters.motor.breakdown_torque * np.minimum(1.0, (parameters.omega_base / np.maximum(s, 1e-9)) ** 2)


def _slip(parameters: Parameters, omega, omega_s) -> np.ndarray:
    """Normalized slip x = (omega_s - omega) / (s_k omega_base) of the Kloss curve (drive.py)."""
    return (np.asarray(omega_s, float) - np.asarray(omega, float)) / (parameters.motor.breakdown_slip
                                                                        * parameters.omega_base)


def motor_torque(parameters: Parameters, omega, omega_s) -> np.ndarray:
    """Kloss torque M_el of one healthy motor at rotor speed omega on the synchronous speed omega_s [N m]
    (drive.kloss_torque, vectorized)."""
    x = _slip(parameters, omega, omega_s)
    return 2.0 * breakdown_torque(parameters, omega_s) * x / (1.0 + x * x)


def free_speed(parameters: Parameters, omega_s) -> np.ndarray:
    """Speed [rad/s] the setpoint omega_s holds without the suspension's load (bearing loss and common load
    only): the stable root of M_el(omega, omega_s) = b_r omega + M_load,common (fixed point, 4 passes)."""
    s = np.asarray(omega_s, float)
    w = s.copy()
    breakdown = breakdown_torque(parameters, s)
    for _ in range(4):
        load = parameters.motor.friction * w + parameters.loads.m_load_common
        with np.errstate(invalid="ignore"):
            x = load / (breakdown + np.sqrt(breakdown ** 2 - load ** 2))
        w = s - x * parameters.motor.breakdown_slip * parameters.omega_base
    return w


def holding_torque(parameters: Parameters, omega, state: str, omega_s=None) -> np.ndarray:
    """M_hold of each motor [N m] (module docstring) at the speeds omega in ``state`` ("desired", "undesired" or
    "unsynchronized": the mean over alpha), the drives at the operating point on the synchronous speed omega_s
    (broadcast with omega; None: the light-load point of analysis.drive_slopes). nan where not computable."""
    w = np.abs(np.asarray(omega, float))
    if omega_s is None:
        slope = None
    else:
        s = np.broadcast_to(np.asarray(omega_s, float), w.shape)
        slope = analysis.kloss_slopes(parameters, _slip(parameters, w, s), breakdown_torque(parameters, s))
    orbit = analysis.synchronous_orbit(parameters, w, True, False, slope)
    if state == "unsynchronized":
        phases = np.exp(2j * math.pi * np.arange(UNSYNCHRONIZED_PHASES) / UNSYNCHRONIZED_PHASES)
    else:
        phases = np.array([np.exp(1j * STATE_PHASES[state])])
    means = analysis._rotor_means(orbit, np.broadcast_to(phases, w.shape + phases.shape))
    drawn = 0.5 * (means[0][0] + means[1][0] - means[0][1] - means[1][1]).max(axis=-1)
    return parameters.motor.friction * w + parameters.loads.m_load_common + np.where(w > 0.0, drawn, 0.0)


def drivable(parameters: Parameters, omega, state: str) -> np.ndarray:
    """True where a setpoint holds the pair at omega in ``state`` on the stable side of the Kloss curve:
    M_hold at the breakdown point (omega_s = omega + s_k omega_base) <= M_k."""
    w = np.asarray(omega, float)
    top = w + parameters.motor.breakdown_slip * parameters.omega_base
    with np.errstate(invalid="ignore"):
        return holding_torque(parameters, w, state, top) <= breakdown_torque(parameters, top)


def holding_setpoint(parameters: Parameters, omega, state: str) -> np.ndarray:
    """Synchronous speed omega_s [rad/s] at which the motors hold the pair at omega in ``state`` on the stable
    side of the Kloss curve (fixed point over the operating point, 3 passes); nan where M_hold exceeds M_k."""
    w = np.asarray(omega, float)
    omega_s = w
    for _ in range(3):
        torque = holding_torque(parameters, w, state, omega_s)
        breakdown = breakdown_torque(parameters, omega_s)
        with np.errstate(invalid="ignore"):
            x = torque / (breakdown + np.sqrt(breakdown ** 2 - torque ** 2))
        omega_s = w + x * parameters.motor.breakdown_slip * parameters.omega_base
    return omega_s


def settled_speed(parameters: Parameters, omega_s, state: str) -> np.ndarray:
    """Speed [rad/s] at which the setpoint omega_s holds the pair in ``state``, started at the setpoint: the
    highest omega <= omega_s with M_el(omega, omega_s) >= M_hold(omega) (linear between grid points
    CAPTURE_STEP apart); nan if there is none within CAPTURE_SPAN."""
    s = np.atleast_1d(np.asarray(omega_s, float))
    speeds = s[:, None] - np.arange(0.0, CAPTURE_SPAN + CAPTURE_STEP / 2, CAPTURE_STEP)
    surplus = motor_torque(parameters, speeds, s[:, None]) - holding_torque(parameters, speeds, state, s[:, None])
    return _first_balance(speeds, surplus).reshape(np.shape(omega_s))


def _first_balance(speeds: np.ndarray, surplus: np.ndarray) -> np.ndarray:
    """Per row, where the surplus torque first reaches 0 along the row (descending speeds), linear; nan if never."""
    surplus = np.where(np.isfinite(surplus), surplus, -np.inf)
    held = (surplus >= 0.0) & (speeds > 0.0)
    rows = np.arange(len(speeds))
    first = np.argmax(held, axis=-1)
    low, high = surplus[rows, first], surplus[rows, np.maximum(first - 1, 0)]
    with np.errstate(all="ignore"):
        fraction = np.where((first > 0) & np.isfinite(high), low / (low - high), 0.0)
    speed = speeds[rows, first] + fraction * (speeds[rows, np.maximum(first - 1, 0)] - speeds[rows, first])
    return np.where(held.any(axis=-1), speed, np.nan)


def captured(parameters: Parameters, omega_s, omega) -> np.ndarray:
    """True where the speed omega held by the setpoint omega_s lies more than CAPTURE_SLIP below ``free_speed``."""
    return free_speed(parameters, omega_s) - np.asarray(omega, float) > CAPTURE_SLIP
