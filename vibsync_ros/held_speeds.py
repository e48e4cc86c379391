"""Held speeds (issue 18): what a run at a held setpoint did, beside what held.held_outcome predicts.

A study with ``compare: held`` (vibsync-sweep, config/sweeps/held_speeds_*.yaml) adds HELD_COLUMNS to each
row. The simulated outcome is read off the run's last OUTCOME_WINDOW: "unsynchronized" where the phase
difference slipped a turn or swung over SWING_LIMIT or more (peak to peak) there, else the lock whose band
alpha is in (|alpha| > pi/2: desired); its speed is the mean rotor speed there, and it is captured where
that lies more than drivability.CAPTURE_SLIP below the suspension-free speed of the setpoint. The
prediction agrees when the state is the same and, where either says the speed is captured in a lock, the
speeds differ by at most SPEED_TOLERANCE. docs/model.md ("Held speeds") lists what disagrees and why.
"""
from __future__ import annotations

import math

import numpy as np

from .model import drivability, held
from .model.batch import ROW

HELD_COLUMNS = ("outcome", "omega_settled", "alpha_swing", "outcome_predicted", "omega_predicted",
                "captured_predicted", "agrees")
"""[-, rad/s, rad, -, rad/s, -, -]"""

OUTCOME_WINDOW = 10.0   # [s] the end of the run the outcome is read from
SWING_LIMIT = 0.25      # [rad] peak-to-peak swing of alpha there from which the pair does not hold its phase
SPEED_TOLERANCE = 1.0   # [rad/s] captured speeds agree within this


def simulated_outcome(rows: np.ndarray) -> dict:
    """outcome, omega_settled [rad/s] and alpha_swing [rad] of a run's rows (batch.ROW_FIELDS)."""
    t = rows[:, ROW.t]
    last = t >= t[-1] - OUTCOME_WINDOW
    alpha = np.unwrap(rows[:, ROW.alpha])[last]
    slips = rows[last, ROW.slip_count]
    swing = float(alpha.max() - alpha.min())
    mean_alpha = math.remainder(float(alpha.mean()), 2.0 * math.pi)
    if slips[-1] > slips[0] or swing >= SWING_LIMIT:
        outcome = "unsynchronized"
    else:
        outcome = "desired" if abs(mean_alpha) > 0.5 * math.pi else "undesired"
    omega = float(np.mean(0.5 * (rows[last, ROW.omega1] + rows[last, ROW.omega2])))
    return {"outcome": outcome, "omega_settled": omega, "alpha_swing": swing}


def compare(scenario, rows: np.ndarray) -> dict:
    """HELD_COLUMNS of a run of ``scenario`` (a setpoint held from a start at it) from its rows."""
    simulated = simulated_outcome(rows)
    omega_s = scenario.setpoint_at(scenario.duration)
    alpha0 = scenario.initial.phi2 - scenario.initial.phi1
    predicted = held.held_outcome(scenario.parameters, omega_s, alpha0, scenario.duration)
    captured = predicted.captured or bool(drivability.captured(scenario.parameters, omega_s,
                                                               simulated["omega_settled"]))
    speeds_agree = (predicted.state == "unsynchronized" or not captured
                    or abs(predicted.omega - simulated["omega_settled"]) <= SPEED_TOLERANCE)
    return simulated | {"outcome_predicted": predicted.state, "omega_predicted": predicted.omega,
                        "captured_predicted": predicted.captured,
                        "agrees": predicted.state == simulated["outcome"] and speeds_agree}
