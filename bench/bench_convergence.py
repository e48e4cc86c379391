"""Convergence of the RK4 stepper against a tight DOP853 solution of the same equations: decides the default dt.

    PYTHONPATH=. python bench/bench_convergence.py

Three driven runs, errors over t = 2-3 s:
  * Fig. 4 preset (Table 1 row "4", dM = 0.5 N m), start-up from rest, the inverter ramping at
    31.4 rad/s^2 (omega_s = 63-94 rad/s in the window);
  * the same at working speed: from the state reached after 10 s of start-up, omega_s held at
    157.08 rad/s;
  * the default preset (row "5b, 7c", the stiffest suspension: a body mode at 138 rad/s, close to
    the working speed) at working speed, from the state after 10 s of start-up.
The truth is solve_ivp DOP853 (rtol 1e-12, atol 1e-15) on the plain numpy right-hand side
integrator.derivative; its own error is estimated against rtol 1e-11. The stepper is the fast path
(ConveyorSimulation, the same RK4 as the reference path). Errors are the maximum over samples
every 4 ms in the window: |d alpha| [rad], |d x_C| and |d y_C| [m] and relative to the window's
largest |x_C|, |y_C|.
"""
from __future__ import annotations

import math
import time

import benchlib
import numpy as np
from scipy.integrate import solve_ivp

from vibsync_ros.model.parameters import DEFAULT_PRESET, Parameters, load_preset
from vibsync_ros.model.simulation import ConveyorSimulation, wrap_angle

DTS = (0.25e-3, 0.5e-3, 1e-3, 2e-3, 4e-3)  # [s]
WINDOW = (2.0, 3.0)                        # [s]
SAMPLE = 4e-3                              # [s], a multiple of every dt
TIMES = np.round(np.arange(WINDOW[0], WINDOW[1] + SAMPLE / 2, SAMPLE), 9)


def settled_start(parameters: Parameters):
    """(y, omega_s) after 10 s of start-up from rest at dt = 0.25 ms."""
    sim = ConveyorSimulation(parameters, dt=0.25e-3)
    sim.step(40000)
    return sim.y.copy(), sim.omega_s


def truth(parameters: Parameters, y0, omega_s_of_t, rtol):
    """DOP853 solution at TIMES (rows: samples, columns: state)."""
    sim = ConveyorSimulation(parameters, path="reference")
    rhs = benchlib.plain_rhs(parameters, sim.packed, sim.rotor_loads, omega_s_of_t)
    solution = solve_ivp(rhs, (0.0, WINDOW[1]), y0, method="DOP853", rtol=rtol, atol=1e-15, t_eval=TIMES)
    if not solution.success:
        raise RuntimeError(solution.message)
    return solution.y.T


def rk4(parameters: Parameters, y0, omega_s0, dt):
    """Fast-path RK4 at dt sampled at TIMES (rows: samples, columns: state)."""
    sim = ConveyorSimulation(parameters, dt=dt)
    sim.y, sim.omega_s = y0.copy(), omega_s0
    sim.step(round(WINDOW[0] / dt))
    rows = [sim.y.copy()]
    for _ in TIMES[1:]:
        sim.step(round(SAMPLE / dt))
        rows.append(sim.y.copy())
    return np.array(rows)


def errors(states, reference):
    """max |d alpha|, |d x_C|, |d y_C| and the last two relative to the largest |x_C|, |y_C|."""
    alpha = lambda s: s[:, 7] - s[:, 6]  # noqa: E731
    d_alpha = max(abs(wrap_angle(a)) for a in alpha(states) - alpha(reference))
    d_x, d_y = (np.abs(states[:, i] - reference[:, i]).max() for i in (0, 1))
    return d_alpha, d_x, d_y, d_x / np.abs(reference[:, 0]).max(), d_y / np.abs(reference[:, 1]).max()


def study(name, parameters, y0, omega_s0, omega_s_of_t):
    start = time.perf_counter()
    reference = truth(parameters, y0, omega_s_of_t, 1e-12)
    floor = errors(truth(parameters, y0, omega_s_of_t, 1e-11), reference)
    print(f"\n{name}: DOP853 rtol 1e-12 in {time.perf_counter() - start:.1f} s (both tolerances); its error "
          f"(rtol 1e-11 vs 1e-12): d alpha {floor[0]:.1e} rad, d x_C {floor[1]:.1e} m, d y_C {floor[2]:.1e} m")
    print(f"largest |x_C| = {np.abs(reference[:, 0]).max():.3e} m, |y_C| = {np.abs(reference[:, 1]).max():.3e} m "
          f"in t = {WINDOW[0]:g}-{WINDOW[1]:g} s\n")
    print("| dt [ms] | max abs d alpha [rad] | order | max abs d x_C [m] | rel. | max abs d y_C [m] | rel. |")
    print("|---|---|---|---|---|---|---|")
    previous = None
    for dt in DTS:
        states = rk4(parameters, y0, omega_s0, dt)
        e = errors(states, reference)
        order = f"{math.log2(e[0] / previous):.2f}" if previous and e[0] > 0 and previous > 0 else ""
        print(f"| {dt * 1e3:g} | {e[0]:.2e} | {order} | {e[1]:.2e} | {e[3]:.1e} | {e[2]:.2e} | {e[4]:.1e} |")
        previous = e[0]


def main() -> None:
    print(f"machine: {benchlib.machine()}; load average {benchlib.load_average()}")
    benchlib.require_fast_matches_reference()
    fig4 = benchlib.fig4_parameters()
    study("Fig. 4 preset, start-up from rest (inverter ramp)", fig4, np.zeros(16), 0.0,
          benchlib.inverter_schedule(fig4))
    presets = (("Fig. 4 preset", fig4), (f"default preset {DEFAULT_PRESET}", load_preset(DEFAULT_PRESET)))
    for name, parameters in presets:
        y0, omega_s0 = settled_start(parameters)
        study(f"{name}, working speed (omega_s = {omega_s0:.2f} rad/s, from the state after 10 s)", parameters, y0,
              omega_s0, lambda t, w=omega_s0: w)


if __name__ == "__main__":
    main()
