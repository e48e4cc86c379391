"""Drive: two induction motors with a static Kloss characteristic on one V/f frequency inverter,
and the loads on the rotor shafts.

docs/model.md: M_el = 2 M_k / (s/s_k + s_k/s), s = (omega_s - omega)/omega_s, omega_s = 2 pi f / p.
Under V/f control below base frequency the flux is constant, so the breakdown torque M_k
and the breakdown slip *speed* s_k omega_s stay at their base-frequency values; above it
(field weakening) M_k falls as (omega_base/omega_s)^2. Written with the slip speed the
characteristic has no singularity at s = 0 or at omega_s = 0:

    M_el = 2 M_k x / (1 + x^2),   x = (omega_s - omega) / (s_k omega_base).

Loads (eq 4.5): M_load_i > 0 is a resisting moment, like dry friction: it opposes the rotor's motion
relative to the trough with its full magnitude while the rotor turns (it cannot accelerate it), and
at standstill it holds the rotor against up to that magnitude and no more. M_load_i < 0 aids the
rotor in its forward direction and is applied as it is (eq 4.5 gives rotor 2 the aiding -dM/2).
The stepper keeps the sliding direction of each rotor fixed over a step (so RK4 sees smooth forces)
and locates the instant a resisting load stops a rotor (integrator.rk4_step, fast.rk4_steps).
"""
from __future__ import annotations

import math

from numba.extending import register_jitable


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


MAINS_FREQUENCIES = (50.0, 60.0)
"""[Hz] the numbers most often typed where a speed in rad/s is meant."""


def hz_typed_as_rad_s(omega_s: float, parameters, where: str) -> str | None:
    """A warning when a synchronous speed [rad/s] is the number of a frequency [Hz] (the inverter's base or highest
    frequency, or a mains frequency) that as a frequency gives another legal speed: "omega_s: 50" meant as 50 Hz
    runs at 16 Hz. None when it does not look so. ``where`` names the field, ``parameters`` are the model's; the
    caller adds how to give a frequency there."""
    pole_pairs = parameters.motor.pole_pairs
    frequencies = {parameters.inverter.base_frequency, parameters.inverter.max_frequency, *MAINS_FREQUENCIES}
    if not any(abs(omega_s - f) < 1e-9 for f in frequencies):
        return None
    as_hz = frequency_to_omega_s(omega_s, pole_pairs)
    if not (omega_s < 0.75 * as_hz <= parameters.omega_max):
        return None
    return (f"{where} = {omega_s:g} rad/s is {omega_s * pole_pairs / (2.0 * math.pi):.3g} Hz; if {omega_s:g} Hz was "
            f"meant, that is {as_hz:.5g} rad/s (omega_s = 2 pi f / p, p = {pole_pairs})")


def sliding_direction(omega: float) -> float:
    """+1 or -1 while a rotor turns forward or backward relative to the trough [rad/s], 0 at standstill."""
    return 1.0 if omega > 0.0 else (-1.0 if omega < 0.0 else 0.0)


def load_torque(load: float, direction: float) -> float:
    """Generalized force [N m] of the load ``load`` on a rotor turning in ``direction`` (not at standstill).

    A resisting load (> 0) opposes the motion with its full magnitude; an aiding one (<= 0) pushes forward.
    """
    return -load * direction if load > 0.0 else -load


def is_held(load: float, direction: float) -> bool:
    """A resisting load on a rotor at standstill: it holds the rotor (``hold_torques``) up to its magnitude."""
    return load > 0.0 and direction == 0.0


def hold_torques(free1: float, free2: float, g11: float, g12: float, g21: float, g22: float,
                 limit1: float, limit2: float, held1: bool, held2: bool) -> tuple[float, float, bool, bool]:
    """Torques of resisting loads that hold rotors at standstill: (lambda1, lambda2, holds1, holds2) [N m].

    free_i: rotor i's acceleration without them [rad/s^2]; g_ij: rotor i's acceleration per N m on
    rotor j. A held rotor gets the torque that keeps its acceleration at 0, within +-limit_i (the
    load's magnitude); where that is not enough it gets +-limit_i (it breaks away, holds_i False)
    and the other held rotor's torque is found again with that one fixed.
    """
    lambda1 = lambda2 = 0.0
    holds1, holds2 = held1, held2
    for _ in range(2):
        if holds1 and holds2:
            det = g11 * g22 - g12 * g21
            lambda1 = (-free1 * g22 + free2 * g12) / det
            lambda2 = (-free2 * g11 + free1 * g21) / det
        elif holds1:
            lambda1 = -(free1 + g12 * lambda2) / g11
        elif holds2:
            lambda2 = -(free2 + g21 * lambda1) / g22
        if holds1 and abs(lambda1) > limit1:
            lambda1, holds1 = math.copysign(limit1, lambda1), False
        elif holds2 and abs(lambda2) > limit2:
            lambda2, holds2 = math.copysign(limit2, lambda2), False
        else:
            break
    return lambda1, lambda2, holds1, holds2


@register_jitable  # also called by integrator.stop_fraction and stand_still, which fast.py compiles
def stop_fraction(load: float, direction: float, start_speed: float, end_speed: float) -> float:
    """Fraction of a step at which a resisting load stops a rotor sliding in ``direction``, or 2.0 if it does not.

    The stop is where the speed, linear from the step's start to its end [rad/s], reaches 0.
    """
    if load > 0.0 and direction != 0.0 and direction * end_speed <= 0.0:
        return start_speed / (start_speed - end_speed)
    return 2.0
