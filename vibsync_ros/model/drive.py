"""Drive: two induction motors with a static Kloss characteristic on one V/f frequency inverter.

NOTES.md: M_el = 2 M_k / (s/s_k + s_k/s), s = (omega_s - omega)/omega_s, omega_s = 2 pi f / p.
Under V/f control below base frequency the flux is constant, so the breakdown torque M_k
and the breakdown slip *speed* s_k omega_s stay at their base-frequency values; above it
(field weakening) M_k falls as (omega_base/omega_s)^2. Written with the slip speed the
characteristic has no singularity at s = 0 or at omega_s = 0:

    M_el = 2 M_k x / (1 + x^2),   x = (omega_s - omega) / (s_k omega_base).
"""
from __future__ import annotations

import math


def kloss_torque(omega: float, omega_s: float, breakdown_torque: float, breakdown_slip_speed: float,
                 omega_base: float) -> float:
    """Electromagnetic torque [N m] of one motor at rotor speed ``omega`` relative to its stator [rad/s]."""
    x = (omega_s - omega) / breakdown_slip_speed
    field_weakening = min(1.0, (omega_base / omega_s) ** 2) if omega_s > omega_base else 1.0
    return 2.0 * breakdown_torque * field_weakening * x / (1.0 + x * x)


def ramp_toward(omega_s: float, setpoint: float, ramp_up: float, ramp_down: float, duration: float) -> float:
    """Inverter output speed after ``duration`` [s]: moves toward ``setpoint`` at most at the ramp rates."""
    if setpoint >= omega_s:
        return min(setpoint, omega_s + ramp_up * duration)
    return max(setpoint, omega_s - ramp_down * duration)


def frequency_to_omega_s(frequency: float, pole_pairs: int) -> float:
    """Synchronous speed omega_s = 2 pi f / p [rad/s] of an inverter frequency f [Hz]."""
    return 2.0 * math.pi * frequency / pole_pairs
