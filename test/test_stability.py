"""Dynamic stability of the synchronous motion (stability.py, issue 11 §3) against the full model."""
import functools
import math

import numpy as np
import pytest
from scipy.optimize import curve_fit

from vibsync_ros.model import analysis as an
from vibsync_ros.model import drivability, estimator
from vibsync_ros.model import equations as eq
from vibsync_ros.model import stability as st
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.simulation import ConveyorSimulation

SOFT = {"rated_slip": 0.05}
"""The drive study's soft drive on the Table 1 rows (docs/drive.md): s_n = 5 %, J_w = 0.02 kg m^2."""
DRIVES = {"stiff": {}, "soft": SOFT}


def conveyor(row: str, drive: str):
    return load_preset(row).replace("motor", **DRIVES[drive]) if DRIVES[drive] else load_preset(row)


def phase_deviation(parameters, omega, state, seconds, kick=0.02, interval=0.005):
    """Full model at the inverter speed that holds the rotors at ``omega``, started on the synchronous orbit of
    ``state`` with the phase kicked by ``kick``: (t, alpha - alpha_state wrapped, mean rotor speed)."""
    alpha = st.STATES[state]
    slope = float(an.drive_slopes(parameters, omega)[0])
    friction = parameters.motor.friction
    omega_s = omega + friction * omega / (slope - friction)
    sim = ConveyorSimulation(parameters)
    sim.set_speed_setpoint(omega_s)
    a = an.general_steady_state(parameters, omega, alpha, damping=True)
    sim.y[:6], sim.y[8:14] = a.real, (1j * omega * a).real
    sim.y[eq.PHI2], sim.y[8 + eq.PHI1], sim.y[8 + eq.PHI2], sim.omega_s = alpha + kick, omega, omega, omega_s
    steps = round(interval / sim.dt)
    rows = []
    for _ in range(round(seconds / interval)):
        sim.step(steps)
        rows.append((sim.t, math.remainder(sim.y[eq.PHI2] - sim.y[eq.PHI1] - alpha, 2 * math.pi),
                     0.5 * (sim.y[8 + eq.PHI1] + sim.y[8 + eq.PHI2])))
    return np.array(rows).T


# --- the averaged model's roots are the full model's Floquet exponents ----------------------------

def measured_exponent(t, deviation, start, end, oscillating):
    """Growth rate [1/s] and angular frequency [rad/s] of the phase deviation between ``start`` and ``end``:
    least-squares fit of a exp(g t) cos(w t + p) + c (of a exp(g t) + c if it does not oscillate)."""
    window = (t >= start) & (t < end)
    x, y = t[window] - start, deviation[window]
    if oscillating:
        guess = [np.max(np.abs(y)), 0.0, oscillating, 0.0, 0.0]
        fitted = curve_fit(lambda t, a, g, w, p, c: a * np.exp(g * t) * np.cos(w * t + p) + c, x, y, p0=guess)[0]
        return fitted[1], abs(fitted[2])
    fitted = curve_fit(lambda t, a, g, c: a * np.exp(g * t) + c, x, y, p0=[y[0], 0.0, 0.0])[0]
    return fitted[1], 0.0


@pytest.mark.parametrize("row, drive, omega, window", [
    ("table1_5b_7c", "soft", 155.0, (0.5, 3.0)),     # the drive study's case: G > 0, oscillatory-unstable
    ("table1_5b_7c", "stiff", 141.0, (2.0, 18.0)),   # slowly growing just above the Psi resonance
    ("table1_5b_7c", "stiff", 155.0, (0.3, 1.5)),    # the working point: overdamped phase mode
    ("table1_5b_7c", "stiff", 110.0, (1.0, 5.0)),    # lost towards the 99 rad/s resonance
    ("fig9_a", "stiff", 157.0, (0.3, 4.0)),          # case A on the Fig. 9 drive: damped phase oscillation
])
def test_phase_mode_exponent_against_the_full_model(row, drive, omega, window):
    """The phase mode of the averaged model (a Floquet exponent of the full model's orbit) against the full
    model's phase transient after a kick: growth (or decay) rate within 15 % (or 0.02 1/s), frequency 5 %."""
    parameters = conveyor(row, drive)
    stability = st.state_stability(parameters, omega, "desired")
    predicted = complex(float(stability.phase_growth_rate), float(stability.phase_frequency))
    t, deviation, _ = phase_deviation(parameters, omega, "desired", window[1] + 0.5, kick=0.01)
    growth, frequency = measured_exponent(t, deviation, *window, oscillating=predicted.imag if predicted.imag > 0.5
                                          else 0.0)
    print(f"{row} {drive} at {omega} rad/s: averaged model {predicted:.3f}, full model {growth:.3f} "
          f"+ {frequency:.3f} i")
    assert growth == pytest.approx(predicted.real, rel=0.15, abs=0.02)
    assert frequency == pytest.approx(predicted.imag, rel=0.05, abs=0.3)


# --- prediction against settle runs: two drives, two rows, ten speeds, both states ---------------

SETTLE_SPEEDS = {"table1_5b_7c": (90.0, 105.0, 112.0, 120.0, 126.0, 133.0, 138.5, 141.0, 150.0, 155.0),
                 "table1_5a_7b_7d": (40.0, 50.0, 57.0, 61.0, 66.0, 80.0, 100.0, 120.0, 140.0, 157.0)}
SETTLE_SECONDS = 20.0
KICK = 0.05  # [rad]


@functools.lru_cache(maxsize=None)
def settle_outcome(row, drive, omega, state) -> bool:
    """Whether the full model keeps ``state`` after a KICK: the phase deviation is smaller over the last second
    than over the second one (it decays, and stays within 0.5 rad) and the rotors kept their speed (within 5 %:
    no capture)."""
    t, deviation, speed = phase_deviation(conveyor(row, drive), omega, state, SETTLE_SECONDS, kick=KICK)
    last, early = t >= t[-1] - 1.0, (t >= 1.0) & (t < 2.0)
    decays = np.max(np.abs(deviation[last])) < min(np.max(np.abs(deviation[early])), 0.5)
    return bool(decays and abs(speed[last].mean() - omega) < 0.05 * omega)


def test_prediction_agrees_with_settle_runs():
    """Issue 11 §3: stiff and soft drive x 10 speeds x rows 5b and 5a x both states: the prediction (static sign
    and dynamic stability) and a 20 s settle run agree in >= 95 % of the 80 cases, the soft-drive 155 rad/s
    case (G > 0, desired lost) among them; the static criterion alone agrees less often."""
    agree, static_agree, cases = 0, 0, 0
    for row, speeds in SETTLE_SPEEDS.items():
        for drive in DRIVES:
            parameters = conveyor(row, drive)
            grid = np.array(speeds)
            stability = st.stability_map(parameters, grid)
            for state, sign, dynamic in (("desired", 1, stability.desired), ("undesired", -1, stability.undesired)):
                for k, omega in enumerate(speeds):
                    predicted = bool(stability.static_sign[k] == sign and dynamic.stable[k])
                    held = settle_outcome(row, drive, omega, state)
                    cases += 1
                    agree += predicted == held
                    static_agree += (stability.static_sign[k] == sign) == held
                    if predicted != held:
                        print(f"disagree: {row} {drive} {state} at {omega}: predicted {predicted}, held {held} "
                              f"(growth {dynamic.growth_rate[k]:.3f} 1/s)")
    print(f"prediction agrees with the settle runs in {agree}/{cases}, the static criterion alone in "
          f"{static_agree}/{cases}")
    assert agree >= 0.95 * cases and agree > static_agree
    soft = st.stability_map(conveyor("table1_5b_7c", "soft"), np.array([155.0]))
    assert soft.static_sign[0] > 0 and not soft.desired.stable[0]
    assert not settle_outcome("table1_5b_7c", "soft", 155.0, "desired")


# --- the estimator's tables against the full map ------------------------------------------------

@pytest.mark.parametrize("preset", ["table1_5b_7c", "fig9_a", "fig9_c", "fig9_d"])
def test_tables_predict_what_the_map_predicts(preset):
    """The estimator's coarse stability table predicts the map's state (all roots, 400 speeds) at >= 94 % of
    the speeds, the rest within two steps of its grid from a change of the map's prediction."""
    parameters = load_preset(preset)
    tables = estimator.analysis_tables(parameters)
    omega = np.linspace(1.0, parameters.omega_max, 400)
    expected = st.stability_map(parameters, omega).predicted_state
    sync = estimator.SynchronizationEstimator(parameters, 1e-3)
    sync.set_tables(tables)
    found = np.array([sync._predicted(w) for w in omega])
    print(f"{preset}: tables agree with the map at {np.mean(found == expected):.3f} of the speeds")
    assert np.mean(found == expected) >= 0.94
    wrong = omega[found != expected]
    changes = omega[1:][expected[1:] != expected[:-1]]
    assert all(np.min(np.abs(changes - w)) < 2 * tables.stability_step for w in wrong)


def test_stability_map_api():
    """Per speed: static sign, dynamic stability, growth rate and frequency of the phase mode, the prediction."""
    parameters = conveyor("table1_5b_7c", "soft")
    result = st.stability_map(parameters, np.array([125.0, 135.0, 155.0]))
    assert list(result.static_sign) == [1.0, -1.0, 1.0]
    # 135 rad/s: the undesired state is stable there, but its orbit near the Psi resonance needs more torque than
    # the motors' breakdown torque (issue 18 §1): not predicted
    assert list(result.undesired.stable[:2]) == [False, True] and not result.drivable["undesired"][1]
    assert result.holding_torque["undesired"][1] > drivability.breakdown_torque(parameters, 135.0)
    assert list(result.predicted_state) == ["desired", "unsynchronized", "unsynchronized"]
    assert result.desired.phase_growth_rate[2] == pytest.approx(1.41, abs=0.02)
    assert result.desired.phase_frequency[2] == pytest.approx(15.1, abs=0.1)
    assert result.desired.margin[2] == pytest.approx(-result.desired.growth_rate[2])
    roots, phase = st.synchronous_roots(parameters, 155.0)
    assert roots.shape == (st.envelope_matrix_shape(parameters)[0] - 1,)
    assert np.all(np.diff(roots.real) <= 1e-12) and abs(roots[phase]) == pytest.approx(abs(1.41 + 15.1j), abs=0.03)
    eigenvalues = st.synchronous_eigenvalues(parameters, 155.0)
    np.testing.assert_allclose(np.sort_complex(eigenvalues), np.sort_complex(roots), atol=1e-8)


def test_orbit_draws_the_suspension_dissipation():
    """Desired state: the torque the orbit draws from each motor is, to first order, half the
    suspension's damping power over omega, 1/2 omega^2 sum b_k |A_k|^2 / (2 omega) (eqs 2.10, 4.1); the
    undesired state near row 5b's x resonance draws more than a motor's breakdown torque (issue 18 §1)."""
    parameters = load_preset("table1_5b_7c")
    omega = np.array([98.0, 133.0, 150.0])
    amplitudes = an.general_steady_state(parameters, omega, math.pi, damping=True)
    dissipated = 0.5 * omega ** 2 * np.sum(eq.pack(parameters)[eq.P_B] * np.abs(amplitudes) ** 2, axis=-1)
    drawn = drivability.holding_torque(parameters, omega, "desired") - parameters.motor.friction * omega
    # first order exactly the dissipation; the rotors' 2 omega ripple (second order) adds 9-15 % here
    np.testing.assert_allclose(drawn, dissipated / (2.0 * omega), rtol=0.2)
    assert np.all(drawn >= dissipated / (2.0 * omega))
    assert drivability.holding_torque(parameters, 98.0, "undesired") > 5.0 * parameters.motor.breakdown_torque
    assert not drivability.drivable(parameters, 98.0, "undesired") and drivability.drivable(parameters, 90.0,
                                                                                             "undesired")


def test_floquet_finds_the_combination_resonance_of_fig9_d():
    """fig9_d: away from combination speeds the Floquet exponent of the full model's orbit equals the averaged
    model's growth rate; at 61.7 rad/s (theta + z/phi modes: 29.5 + 34.3 ~ omega) the undesired state, stable
    in the averaged model, has a growing multiplier (the simulation oscillates there, issue 18)."""
    parameters = load_preset("fig9_d")
    for omega, state in ((80.0, "desired"), (75.0, "undesired"), (58.0, "desired")):
        averaged = st.state_stability(parameters, np.array([omega]), state).growth_rate[0]
        assert st.floquet_growth(parameters, omega, state) == pytest.approx(averaged, abs=0.01)
    assert st.state_stability(parameters, np.array([61.67]), "undesired").stable[0]
    assert st.floquet_growth(parameters, 61.67, "undesired") > 1.0
    assert np.any(np.abs(st.combination_speeds(parameters) - 61.67) < 1.0)
    grid = np.linspace(55.0, 66.0, 23)
    table = st.floquet_growth_table(parameters, grid, "undesired")
    unstable = grid[table > 0.0]
    assert unstable.min() == pytest.approx(59.5, abs=1.0) and unstable.max() == pytest.approx(63.0, abs=1.0)
