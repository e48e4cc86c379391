"""The paper's analysis (eqs 2.15, 3.3, 4.2-4.4) against independent derivations and the full model."""
import functools
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from vibsync_ros.model import analysis as an
from vibsync_ros.model import equations as eq
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.simulation import ConveyorSimulation

ROWS = ("table1_4", "table1_5a_7b_7d", "table1_5b_7c", "table1_7a_7e")
NOMINAL = 157.08  # [rad/s] 50 Hz, p = 2


def _soft(parameters, factor=1e-8):
    """The same conveyor on a suspension ``factor`` times as stiff."""
    c = parameters.conveyor
    return parameters.replace("conveyor", k_x=c.k_x * factor, k_y=c.k_y * factor, k_psi=c.k_psi * factor)


def _scaled(parameters, mass=1.0, length=1.0, time=1.0):
    """The conveyor in other units (kg -> mass, m -> length, s -> time); speeds are divided by ``time``."""
    c = parameters.conveyor
    force = mass * length / time ** 2
    return parameters.replace("conveyor", m_k=c.m_k * mass, m_w=c.m_w * mass, J_eta=c.J_eta * mass * length ** 2,
                              e=c.e * length, L=c.L * length, k_x=c.k_x * force / length,
                              k_y=c.k_y * force / length, k_psi=c.k_psi * force * length)


# --- eq 2.15 -----------------------------------------------------------------------------------

@pytest.mark.parametrize("preset", ROWS)
def test_printed_2_15_equals_the_solve_of_2_14(preset):
    parameters = load_preset(preset)
    omega = np.array([[5.0], [40.0], [99.0], [157.08], [180.0]])
    alpha = np.array([0.0, 0.7, math.pi, -2.44])
    solved = an.steady_state_amplitudes(parameters, omega, alpha)
    printed = an.printed_amplitudes(parameters, omega, alpha)
    assert solved.shape == (5, 4, 3)
    np.testing.assert_allclose(printed, 1j * solved, rtol=1e-12, atol=1e-12 * np.abs(solved).max())


def test_2_15_modes_of_the_two_states():
    """alpha = pi: straight motion along y in antiphase to the force; alpha = 0: x and Psi only (text after 2.16)."""
    parameters = load_preset("table1_7a_7e")
    c = parameters.conveyor
    desired = an.steady_state_amplitudes(parameters, NOMINAL, math.pi)
    undesired = an.steady_state_amplitudes(parameters, NOMINAL, 0.0)
    assert abs(desired[an.X_C]) < 1e-15 and abs(desired[an.PSI]) < 1e-15 and abs(undesired[an.Y_C]) < 1e-15
    # y(t) = Re[A e^{i phi1}] against the force m_w e w^2 (sin phi1 - sin phi2) = 2 m_w e w^2 sin(phi1): 1.99 mm
    expected = 2 * c.m_w * c.e * NOMINAL ** 2 / (c.m_k_star * NOMINAL ** 2 - c.k_y)
    assert desired[an.Y_C] == pytest.approx(-2j * c.m_w * c.e * NOMINAL ** 2 / (c.k_y - c.m_k_star * NOMINAL ** 2))
    assert abs(desired[an.Y_C]) == pytest.approx(expected) and expected == pytest.approx(1.986e-3, rel=1e-3)


def test_damped_amplitude_at_the_y_resonance_is_force_over_damper():
    parameters = load_preset("table1_5b_7c")
    c = parameters.conveyor
    omega = math.sqrt(c.k_y / c.m_k_star)
    b_y = c.damping()[1]
    amplitude = an.steady_state_amplitudes(parameters, omega, math.pi, damping=True)[an.Y_C]
    assert amplitude == pytest.approx(-2j * c.m_w * c.e * omega ** 2 / (1j * omega * b_y), rel=1e-9)
    assert abs(amplitude) == pytest.approx(c.m_w * c.e / (c.m_k_star * c.damping_ratio_y), rel=1e-9)  # 49 mm


def test_2_15_against_the_full_model_at_fig4():
    """Quick check: the full model settled at Fig. 4 (dM = 0.5 N m) moves y_C with the damped eq 2.15 amplitude."""
    parameters = load_preset("table1_4").replace("loads", delta_m_load=0.5)
    sim = _settled_simulation(parameters, NOMINAL, -2.44, seconds=3.0)
    samples = []
    for _ in range(200):  # 0.2 s, ~5 revolutions
        sim.step(1)
        samples.append(sim.sample())
    omega = np.mean([s.omega.mean() for s in samples])
    alpha = math.atan2(np.mean([math.sin(s.alpha) for s in samples]), np.mean([math.cos(s.alpha) for s in samples]))
    y = np.array([s.body[1] for s in samples])
    predicted = abs(an.steady_state_amplitudes(parameters, omega, alpha, damping=True)[an.Y_C])
    assert 0.5 * (y.max() - y.min()) == pytest.approx(predicted, rel=0.03)


# --- eq 3.3 ------------------------------------------------------------------------------------

def _time_averaged_lagrangian(parameters, omega, alpha, points=720):
    """<T - V> of the plane model on its steady solution, sampled over one period (eqs 2.4, 2.5)."""
    c = parameters.conveyor
    phase = np.linspace(0.0, 2 * math.pi, points, endpoint=False)
    a = an.steady_state_amplitudes(parameters, omega, alpha)
    rotate = np.exp(1j * phase)[:, None]
    q, v = np.real(a * rotate), np.real(1j * omega * a * rotate)
    x_dot, y_dot, psi_dot = v.T
    kinetic = 0.5 * c.m_k * (x_dot ** 2 + y_dot ** 2) + 0.5 * c.J_eta * psi_dot ** 2
    for phi, sign in ((phase, 1.0), (phase + alpha, -1.0)):
        rx, ry = sign * c.zeta10 + c.e * np.cos(phi), c.xi10 + sign * c.e * np.sin(phi)
        drx, dry = -c.e * omega * np.sin(phi), sign * c.e * omega * np.cos(phi)
        kinetic += 0.5 * c.m_w * ((x_dot - psi_dot * ry + drx) ** 2 + (y_dot + psi_dot * rx + dry) ** 2)
    potential = 0.5 * (c.k_x * q[:, 0] ** 2 + c.k_y * q[:, 1] ** 2 + c.k_psi * q[:, 2] ** 2)
    return np.mean(kinetic - potential)


@pytest.mark.parametrize("preset", ROWS)
def test_corrected_G_is_the_time_averaged_lagrangian(preset):
    """D = <T - V> = const - (G/2) cos(alpha): G is rebuilt from a direct average over one period."""
    parameters = load_preset(preset)
    for omega in (10.0, 50.0, 100.0, 131.0, 157.08):
        from_average = (_time_averaged_lagrangian(parameters, omega, math.pi)
                        - _time_averaged_lagrangian(parameters, omega, 0.0))
        assert float(an.synchronization_function(parameters, omega)) == pytest.approx(from_average, rel=1e-9)
        assert an.mean_lagrangian(parameters, omega, math.pi) - an.mean_lagrangian(parameters, omega, 0.0) \
            == pytest.approx(from_average, rel=1e-9)


def test_corrected_G_is_an_energy_and_the_printed_is_not():
    """Dimension check: in units kg*2, m*3, s*5 an energy scales by 2*9/25; the printed eq 3.3 does not."""
    parameters = load_preset("table1_5b_7c")
    scaled = _scaled(parameters, mass=2.0, length=3.0, time=5.0)
    omega = np.array([60.0, 120.0, 157.08])
    energy_unit = 2.0 * 9.0 / 25.0
    np.testing.assert_allclose(an.synchronization_function(scaled, omega / 5.0),
                               energy_unit * an.synchronization_function(parameters, omega), rtol=1e-10)
    ratio = an.printed_synchronization_function(scaled, omega / 5.0) / an.printed_synchronization_function(
        parameters, omega)
    assert np.all(np.abs(ratio / energy_unit - 1.0) > 0.05)


# Transition speeds [rad/s]: the plane model's resonances (sqrt(k_y/m_k*) and the two x-Psi modes)
# and the zero of G between the x-Psi modes.
TRANSITIONS = {"table1_5b_7c": (26.954, 99.126, 128.102, 137.709),
               "table1_5a_7b_7d": (26.954, 44.335, 58.066, 63.678)}


@pytest.mark.parametrize("preset", sorted(TRANSITIONS))
def test_transition_speeds(preset):
    parameters = load_preset(preset)
    speeds = an.transition_speeds(parameters)
    np.testing.assert_allclose(speeds, TRANSITIONS[preset], atol=1e-3)
    resonances = an.natural_frequencies(parameters)
    np.testing.assert_allclose(np.delete(speeds, 2), resonances, rtol=1e-9)
    # the brief's method: sign changes of G on a grid, refined with brentq
    grid = np.linspace(1.0, parameters.omega_max, 100_001)
    sign = np.sign(an.synchronization_function(parameters, grid))
    brackets = np.nonzero(sign[1:] != sign[:-1])[0]
    g = lambda w: float(an.synchronization_function(parameters, w))
    np.testing.assert_allclose([brentq(g, grid[i], grid[i + 1], xtol=1e-10) for i in brackets], speeds, atol=1e-6)


def test_sign_map_over_a_million_speeds_equals_sign_of_G():
    parameters = load_preset("table1_5b_7c")
    omega = np.linspace(0.01, 188.5, 1_000_000)
    assert np.array_equal(an.desired_is_stable(parameters, omega), an.synchronization_function(parameters, omega) > 0)


def test_predicted_states_of_fig7():
    """5b row: desired at 50 Hz, undesired 128.1-137.7, desired 99.1-128.1, undesired below (Fig. 7 text)."""
    parameters = load_preset("table1_5b_7c")
    omega = np.array([157.08, 135.0, 120.0, 90.0, 20.0])
    assert list(an.predicted_state(parameters, omega)) == ["desired", "undesired", "desired", "undesired", "desired"]
    assert an.predicted_state(parameters, 157.08) == "desired"
    for preset in ROWS:
        assert an.predicted_state(load_preset(preset), NOMINAL) == "desired"


def test_printed_G_with_the_fig5_legend_disagrees_with_the_full_model_speeds():
    """Printed eq 3.3 read with the Fig. 5 legend (-1 desirable) calls 135 rad/s desired and 120 undesired;
    the full model (test below) settles the other way round, as the corrected G says."""
    parameters = load_preset("table1_5b_7c")
    assert np.array_equal(np.sign(an.printed_synchronization_function(parameters, np.array([135.0, 120.0]))),
                          [-1.0, 1.0])
    assert np.array_equal(np.sign(an.synchronization_function(parameters, np.array([135.0, 120.0]))), [-1.0, 1.0])


def _settled_simulation(parameters, omega, alpha0, seconds):
    """Full model started on the damped plane steady state of (omega, alpha0), inverter held at omega."""
    sim = ConveyorSimulation(parameters)
    sim.set_speed_setpoint(omega)
    a = an.steady_state_amplitudes(parameters, omega, alpha0, damping=True)
    sim.y[eq.PHI2] = alpha0
    sim.y[8 + eq.PHI1] = sim.y[8 + eq.PHI2] = omega
    sim.y[[eq.X, eq.Y, eq.PSI]] = a.real
    sim.y[[8 + eq.X, 8 + eq.Y, 8 + eq.PSI]] = (1j * omega * a).real
    sim.omega_s = omega
    sim.step(round(seconds / sim.dt))
    return sim


@pytest.mark.parametrize("omega, alpha0, state", [(120.0, 0.5, "desired"), (120.0, -1.6, "desired"),
                                                  (135.0, 2.6, "undesired"), (135.0, -1.6, "undesired")])
def test_sign_convention_from_the_full_model(omega, alpha0, state):
    """Where the corrected G and the printed one disagree (5b row), the full model settles as G > 0 <=> desired.

    The drive is made stiff (M_n = 20 N m, M_k = 200 N m, s_n = 0.05) so that the rotors keep the
    speed and only the phase is free: a 2.5 N m drive is pulled down into the 99 rad/s resonance.
    """
    parameters = load_preset("table1_5b_7c").replace("motor", rated_torque=20.0, breakdown_torque_ratio=10.0,
                                                       rated_slip=0.05)
    sim = _settled_simulation(parameters, omega, alpha0, seconds=6.0)
    sample = sim.sample()
    assert abs(sample.omega.mean() - omega) < 3.0
    settled = "desired" if abs(sample.alpha) > 2.5 else "undesired" if abs(sample.alpha) < 0.6 else "neither"
    assert settled == state == an.predicted_state(parameters, omega)


# --- eqs 4.2-4.4 -------------------------------------------------------------------------------

def test_eq_4_3_case_a_number():
    """Fig. 9 case A at 50 Hz: corrected 4.3 gives 0.550 N m (paper: 0.54), the printed one 0.606 N m."""
    parameters = load_preset("fig9_a")
    assert float(an.sync_moment_max_simplified(parameters, NOMINAL)) == pytest.approx(0.5496, abs=5e-4)
    assert float(an.printed_sync_moment_max_simplified(parameters, NOMINAL)) == pytest.approx(0.6064, abs=5e-4)
    # the paper's 0.54 N m is the corrected value at a rotor speed 1 % under synchronous
    assert float(an.sync_moment_max_simplified(parameters, 155.7)) == pytest.approx(0.54, abs=1e-3)


def test_eq_4_3_is_a_moment():
    parameters = load_preset("fig9_a")
    scaled = _scaled(parameters, mass=2.0, length=3.0, time=5.0)
    assert float(an.sync_moment_max_simplified(scaled, NOMINAL / 5.0)) == pytest.approx(
        2.0 * 9.0 / 25.0 * float(an.sync_moment_max_simplified(parameters, NOMINAL)), rel=1e-12)
    assert float(an.sync_moment_max(scaled, NOMINAL / 5.0)) == pytest.approx(
        2.0 * 9.0 / 25.0 * float(an.sync_moment_max(parameters, NOMINAL)), rel=1e-10)


@pytest.mark.parametrize("preset", ROWS)
def test_full_form_tends_to_eq_4_3_on_a_soft_suspension(preset):
    soft = _soft(load_preset(preset))
    omega = np.array([50.0, 157.08])
    np.testing.assert_allclose(an.sync_moment_max(soft, omega), an.sync_moment_max_simplified(soft, omega), rtol=1e-5)
    np.testing.assert_allclose(an.sync_moment_max(soft, omega, damping=True),
                               an.sync_moment_max_simplified(soft, omega), rtol=1e-3)


def test_full_form_is_a_sine_of_the_phase_lag():
    parameters = load_preset("table1_5a_7b_7d")
    delta = np.linspace(-math.pi, math.pi, 13)
    for damping in (False, True):
        m = an.sync_moment(parameters, NOMINAL, math.pi + delta, damping)
        amplitude = float(an.sync_moment_amplitude(parameters, NOMINAL, damping))
        np.testing.assert_allclose(m, amplitude * np.sin(delta), atol=1e-12)


@pytest.mark.parametrize("preset, expected", [("table1_4", 0.7831), ("table1_5a_7b_7d", 0.7660),
                                              ("table1_5b_7c", 3.4895), ("table1_7a_7e", 0.5952)])
def test_full_form_at_50_hz(preset, expected):
    assert float(an.sync_moment_max(load_preset(preset), NOMINAL)) == pytest.approx(expected, abs=5e-4)


def test_full_form_sign_is_the_stability_of_the_desired_state():
    """sgn M_s = sgn G (Blekhman: the vibration moment is the phase derivative of <L>)."""
    parameters = load_preset("table1_5b_7c")
    omega = np.linspace(1.0, 188.0, 3001)
    g = an.synchronization_function(parameters, omega)
    keep = np.abs(g) > 1e-9 * np.abs(g).max()
    assert np.array_equal(np.sign(an.sync_moment_amplitude(parameters, omega))[keep], np.sign(g)[keep])


def _run_at_50_hz(parameters, alpha0: float, seconds: float, body_amplitudes=None):
    """Rotors started at 50 Hz with alpha = alpha0 (the body at rest or on ``body_amplitudes`` of
    eq 2.15), run for ``seconds``: (circular mean of alpha, mean rotor speed) over the last 2 s, the simulation."""
    sim = ConveyorSimulation(parameters)
    sim.set_speed_setpoint(NOMINAL)
    if body_amplitudes is not None:
        sim.y[:6], sim.y[8:14] = body_amplitudes.real, (1j * NOMINAL * body_amplitudes).real
    sim.y[eq.PHI2], sim.y[8 + eq.PHI1], sim.y[8 + eq.PHI2], sim.omega_s = alpha0, NOMINAL, NOMINAL, NOMINAL
    sim.step(round((seconds - 2.0) / sim.dt))
    phases, speeds = [], []
    for _ in range(200):
        sim.step(10)
        sample = sim.sample()
        phases.append(np.exp(1j * sample.alpha))
        speeds.append(sample.omega.mean())
    return float(np.angle(np.mean(phases))), float(np.mean(speeds)), sim


def _case_a_under_load(load_factor: float, duration: float):
    """Fig. 9 case A at 50 Hz, started in the desired state, with dM = load_factor * M_sync,max (eq 4.2).

    Returns (dM, M_sync,max at the settled speed, circular mean of alpha over the last 2 s, 2 pi slips).
    """
    parameters = load_preset("fig9_a")
    delta_m = load_factor * float(an.general_sync_moment_amplitude(parameters, NOMINAL, True))
    alpha0 = math.pi + 1.0
    alpha, speed, sim = _run_at_50_hz(parameters.replace("loads", delta_m_load=delta_m), alpha0, duration)
    slips = int(abs(sim.y[eq.PHI2] - sim.y[eq.PHI1] - alpha0) // (2 * math.pi))
    return delta_m, float(an.general_sync_moment_amplitude(parameters, speed, True)), alpha, slips


def test_full_model_carries_m_sync_max_and_no_more():
    """Eq 4.2 against the full model (Fig. 9 case A, soft suspension, 0.59 N m at 50 Hz): at 0.9 M_sync,max
    the phase settles where dM = M_sync sin(delta) with the full model's own M_sync within 1.5 % of
    eq 4.2; at 1.05 M_sync,max there is no synchronous state and the phase slips."""
    delta_m, m_sync_max, alpha, slips = _case_a_under_load(0.9, 60.0)
    lag = math.remainder(alpha - math.pi, 2 * math.pi)
    print(f"case A at dM = {delta_m:.4f} N m: delta = {lag:.4f} rad, full-model M_sync,max = "
          f"{delta_m / math.sin(lag):.4f} N m, eq 4.2: {m_sync_max:.4f} N m")
    assert slips == 0 and 0.0 < lag < 0.5 * math.pi
    assert delta_m / math.sin(lag) == pytest.approx(m_sync_max, rel=0.015)
    assert _case_a_under_load(1.05, 60.0)[3] >= 1


def test_fig4_phase_difference():
    """Fig. 4 (Table 1 row 4, dM = 0.5 N m): the paper's full model settles at alpha = -2.44 rad."""
    parameters = load_preset("table1_4")
    assert an.settled_alpha(parameters, NOMINAL, 0.5, damping=True) == pytest.approx(-2.44, abs=0.015)
    m = float(an.sync_moment_max(parameters, NOMINAL))
    assert an.phase_lag(m, 0.5) == pytest.approx(math.asin(0.5 / 0.7831), abs=1e-3)   # 0.693 rad
    assert an.phase_lag(m, -0.5) == pytest.approx(-math.asin(0.5 / 0.7831), abs=1e-3)
    assert math.isnan(an.phase_lag(m, 0.8)) and math.isnan(an.phase_lag(0.0, 0.1))
    # the simplified 4.3 would give alpha = -2.00 rad: the suspension matters at Fig. 4
    assert math.pi + an.phase_lag(float(an.sync_moment_max_simplified(parameters, NOMINAL)), 0.5) - 2 * math.pi \
        == pytest.approx(-2.00, abs=0.01)


def test_undesired_branch_lag():
    """In the undesired state the load moves alpha away from 0 with the same sign (5b row, 135 rad/s)."""
    parameters = load_preset("table1_5b_7c")
    m = float(an.sync_moment_amplitude(parameters, 135.0))
    assert m < 0
    assert an.settled_alpha(parameters, 135.0, 0.5) == pytest.approx(math.asin(0.5 / -m), rel=1e-12)


@pytest.mark.parametrize("c, classes, best", [(0.4, (), "none"), (0.5, ("conveyor",), "conveyor"),
                                              (1.2, ("conveyor", "feeder"), "feeder"),
                                              (1.6, ("conveyor", "feeder", "sifter"), "sifter")])
def test_table2_classes(c, classes, best):
    assert an.satisfied_classes(c) == classes
    assert an.machine_class(c) == best


def test_c_factor_of_case_a():
    parameters = load_preset("fig9_a")
    c = float(an.c_factor(an.sync_moment_max(parameters, NOMINAL), parameters.motor.rated_torque))
    assert c == pytest.approx(0.595, abs=1e-3) and an.machine_class(c) == "conveyor"


# --- general motion (the linearized full model) -------------------------------------------------

@pytest.mark.parametrize("preset", ROWS)
def test_general_form_is_the_plane_form_when_eta10_is_zero(preset):
    """Same physics: with the rotors held at a constant speed (eq 2.13) and without their spin inertia J_w
    the linearized full model is eq 2.14 exactly; with it, it is eq 2.14 with J_eta* + 2 J_w."""
    parameters = load_preset(preset)
    c = parameters.conveyor
    omega = np.array([60.0, 120.0, 157.08])
    for general, plane in ((parameters.replace("conveyor", J_w=0.0),) * 2,
                           (parameters, parameters.replace("conveyor", J_eta=c.J_eta + 2 * c.J_w, J_w=0.0))):
        a_general = an.general_steady_state(general, omega, 2.0, damping=True, constant_speed=True)
        # the damping b_Psi of the plane model is referred to J_eta*: compare undamped, and M_s damped-free
        np.testing.assert_allclose(an.general_steady_state(general, omega, 2.0, constant_speed=True)[:, [eq.X, eq.Y,
                                                                                                         eq.PSI]],
                                   an.steady_state_amplitudes(plane, omega, 2.0), rtol=1e-9)
        assert np.abs(a_general[:, [eq.Z, eq.THETA, eq.PHI]]).max() < 1e-12
        np.testing.assert_allclose(an.general_sync_moment_amplitude(general, omega, constant_speed=True),
                                   an.sync_moment_amplitude(plane, omega), rtol=1e-9)
        np.testing.assert_allclose(an.general_sync_stiffness(general, omega, constant_speed=True),
                                   an.sync_moment_amplitude(plane, omega), rtol=1e-9)
        np.testing.assert_allclose(an.general_transition_speeds(general, constant_speed=True),
                                   an.transition_speeds(plane), rtol=1e-8)


def test_sync_moment_is_a_short_fourier_series_in_alpha():
    """M_sync(alpha) with the drive's second-order terms is a trigonometric polynomial of degree <= 2:
    its 8-sample series reproduces it at any phase, and it is odd about both states (mirror symmetry)."""
    parameters = load_preset("fig9_d")
    omega = np.array([[40.0], [99.0], [157.08]])
    alpha = np.array([0.3, 1.9, 2.8, 4.4, 6.0])
    direct = an.general_sync_moment(parameters, omega, alpha, damping=True)
    series = an._series_at(an._sync_moment_series(an.synchronous_orbit(parameters, omega[:, 0], True, False)), alpha)
    np.testing.assert_allclose(series, direct, atol=1e-12 * np.abs(direct).max())
    np.testing.assert_allclose(an.general_sync_moment(parameters, omega, -alpha, damping=True), -direct,
                               atol=1e-12 * np.abs(direct).max())


# --- the general form against the full model: amplitudes and M_sync,max to 0.2 % ----------------

def _first_harmonics(parameters, omega_s, alpha0, seconds=14.0, window=3.0):
    """Full model held at the inverter speed omega_s, started on the general steady state of alpha0:
    (first-harmonic amplitudes A of the six body coordinates in time, q = Re[A e^{i theta}] with theta the
    rotor 1 angle's linear fit; circular mean of alpha; mean rotor speed) over the last ``window`` seconds."""
    omega = omega_s - parameters.motor.friction * omega_s / float(an.drive_slopes(parameters, omega_s)[0])
    sim = ConveyorSimulation(parameters)
    sim.set_speed_setpoint(omega_s)
    a = an.general_steady_state(parameters, omega, alpha0, damping=True)
    sim.y[:6], sim.y[8:14] = a.real, (1j * omega * a).real
    sim.y[eq.PHI2], sim.y[8 + eq.PHI1], sim.y[8 + eq.PHI2], sim.omega_s = alpha0, omega, omega, omega_s
    sim.step(round((seconds - window) / sim.dt))
    states = np.empty((round(window / sim.dt), 16))
    for k in range(len(states)):
        sim.step(1)
        states[k] = sim.y
    t = np.arange(len(states)) * sim.dt
    theta = np.polyval(np.polyfit(t, states[:, eq.PHI1], 1), t)
    whole = theta >= theta[-1] - 2 * math.pi * math.floor((theta[-1] - theta[0]) / (2 * math.pi))
    harmonics = 2.0 * np.mean(states[whole, :6] * np.exp(-1j * theta[whole])[:, None], axis=0)
    alpha = float(np.angle(np.mean(np.exp(1j * (states[:, eq.PHI2] - states[:, eq.PHI1])))))
    return harmonics, alpha, float(np.mean(states[:, 8 + eq.PHI1:]))


SHIPPED = ROWS + ("fig9_d", "fig9_e")  # the Table 1 rows (stiff drive) and the 3D cases (Fig. 9's soft drive)


@functools.lru_cache(maxsize=None)
def _held(preset: str, load_factor: float):
    """``_first_harmonics`` of a shipped preset at 50 Hz under dM = load_factor * M_sync,max (eq 4.2, general)."""
    parameters = load_preset(preset)
    m_sync_max = float(an.general_sync_moment_branches(parameters, NOMINAL, True).desired_max)
    loaded = parameters.replace("loads", delta_m_load=load_factor * m_sync_max)
    return (loaded,) + _first_harmonics(loaded, NOMINAL, math.pi + math.asin(load_factor))


@pytest.mark.parametrize("preset", SHIPPED)
def test_general_amplitudes_against_the_full_model(preset):
    """Issue 11: the analysis agrees with the full model to <= 0.2 % in every first harmonic (the old one, with
    the rotors' 2 J_w always turning with Psi, was 0.6 % off in A_Psi; docs/analysis.md)."""
    parameters, simulated, alpha, omega = _held(preset, 0.6)
    predicted = an.general_steady_state(parameters, omega, alpha, damping=True)
    moving = np.abs(predicted) > 1e-3 * np.abs(predicted).max()
    error = np.abs(simulated[moving]) / np.abs(predicted[moving]) - 1.0
    print(f"{preset}: |A| full model / analysis - 1 = {np.array2string(100 * error, precision=3)} %")
    assert np.all(np.abs(error) <= 0.002)


def _arcsin_fit(loads, lags) -> float:
    """M of the least-squares fit dM = M sin(delta) [N m]."""
    sines = np.sin(lags)
    return float(np.dot(loads, sines) / np.dot(sines, sines))


@pytest.mark.parametrize("preset", SHIPPED)
def test_general_m_sync_against_the_held_phase_lags(preset):
    """Issue 11: at 0.3, 0.6 and 0.85 M_sync,max the full model holds the phase lag at which eq 4.2 (general
    form, with the drive) carries the applied dM, to <= 0.2 % of M_sync,max, and an arcsin fit of the held lags
    gives the M_sync,max that the same fit of eq 4.2's lags gives, to <= 0.2 % (the old form: 0.35-2 %)."""
    m_sync_max = float(an.general_sync_moment_branches(load_preset(preset), NOMINAL, True).desired_max)
    held, predicted, loads = [], [], []
    for factor in (0.3, 0.6, 0.85):
        parameters, _, alpha, omega = _held(preset, factor)
        delta_m = parameters.loads.delta_m_load
        carried = float(an.general_sync_moment(parameters, omega, alpha, damping=True))
        print(f"{preset} at {factor} M_sync,max: dM = {delta_m:.5f} N m, eq 4.2 at the held lag {carried:.5f} N m")
        assert carried == pytest.approx(delta_m, abs=0.002 * m_sync_max)
        held.append(math.remainder(alpha - math.pi, 2 * math.pi))
        predicted.append(math.remainder(an.general_settled_alpha(parameters, omega, delta_m) - math.pi, 2 * math.pi))
        loads.append(delta_m)
    fitted, expected = _arcsin_fit(loads, held), _arcsin_fit(loads, predicted)
    print(f"{preset}: arcsin fit of the held lags {fitted:.5f} N m, of eq 4.2's {expected:.5f} N m "
          f"(eq 4.2's largest M_sync {m_sync_max:.5f} N m)")
    assert fitted == pytest.approx(expected, rel=0.002)


@pytest.mark.parametrize("preset, delta_m", [("fig9_d", 1.0), ("fig9_e", 0.9)])
def test_general_form_against_the_full_model_below_c(preset, delta_m):
    """Cases D, E: the full model settles where the general form says (the plane form has no state at this dM)."""
    parameters = load_preset(preset).replace("loads", delta_m_load=delta_m)
    m = float(an.general_sync_moment_amplitude(parameters, NOMINAL, True))
    assert m > 1.2 and math.isnan(an.settled_alpha(parameters, NOMINAL, delta_m, True))
    body = an.general_steady_state(parameters, NOMINAL, -2.3, damping=True)
    alpha, speed, _ = _run_at_50_hz(parameters, -2.3, 7.0, body)
    m = float(an.general_sync_moment_amplitude(parameters, speed, True))
    assert alpha == pytest.approx(math.remainder(math.pi + an.phase_lag(m, delta_m), 2 * math.pi), abs=0.02)


# --- issue 10 §2: no documented input crashes the analysis --------------------------------------

STIFFNESS = ("k_x", "k_y", "k_z", "k_psi", "k_theta", "k_phi")
EDGE_CASES = ([{k: 0.0} for k in STIFFNESS] + [{k: 0.0 for k in STIFFNESS}, {k: 1e10 for k in STIFFNESS},
              {**{k: 0.0 for k in STIFFNESS}, "eta10": -0.1}, {"L": 0.0}, {"beta": 0.0}, {"beta": math.pi / 2},
              {"eta10": 10.0}, {"eta10": -10.0}, {"J_w": 0.0, "J_xy": 0.0}, {"m_k": 1e6}, {"m_k": 1e-9},
              {"m_w": 1e4}, {"e": 1.0}]
              + [{f"damping_ratio_{axis}": 0.0 for axis in ("x", "y", "z", "psi", "theta", "phi")}])


def _analyse_everything(parameters):
    """Every analysis entry point the twin uses, on a few speeds (0 included); returns the numbers it gave."""
    from vibsync_ros.model import estimator, stability
    omega = np.array([0.0, 12.0, 99.0, 157.08])
    tables = estimator.analysis_tables(parameters)
    sync = estimator.SynchronizationEstimator(parameters, 1e-3)
    sync.set_tables(tables)
    status = sync.update(type("S", (), dict(t=0.0, phi=(0.0, math.pi), omega=(157.0, 157.0), delta_m_load=0.1))())
    stability_map = stability.stability_map(parameters, omega)
    branches = an.general_sync_moment_branches(parameters, omega, True)
    numbers = [tables.m_sync_max, tables.desired_margin, tables.undesired_margin, tables.transitions,
               an.general_steady_state(parameters, omega, 2.0, True), branches.stiffness, branches.desired_max,
               branches.undesired_max, an.general_sync_moment(parameters, omega, 2.0, True),
               stability_map.desired.growth_rate, stability_map.undesired.phase_frequency,
               an.steady_state_amplitudes(parameters, omega, 2.0, True), an.sync_moment_amplitude(parameters, omega),
               an.transition_speeds(parameters), [status.m_sync_max, status.margin, status.dynamic_margin]]
    assert len(tables.predicted_states) == len(tables.transitions) + 1
    assert list(tables.transitions) == sorted(tables.transitions) and all(map(math.isfinite, tables.transitions))
    assert set(stability_map.predicted_state) <= {"desired", "undesired", "unsynchronized"}
    assert an.desired_is_stable(parameters, omega).shape == omega.shape
    return [np.asarray(x, complex).ravel() for x in numbers]


@pytest.mark.parametrize("changes", EDGE_CASES, ids=lambda c: ",".join(f"{k}={v:g}" for k, v in c.items())[:40])
def test_the_analysis_runs_on_every_documented_edge(changes):
    """Issue 10: a stiffness of 0 (a free body along an axis) crashed the estimator with LinAlgError. Every value in
    the documented ranges gives numbers that are finite, or nan where they cannot be computed; never inf."""
    parameters = load_preset("table1_5b_7c").replace("conveyor", **changes)
    with np.errstate(all="raise"):
        numbers = _analyse_everything(parameters)
    assert not any(np.isinf(x).any() for x in numbers)
    if set(changes) == set(STIFFNESS) and not changes["k_x"]:
        # a free body is eq 4.3's limit (vanishing stiffness), also with the drive and the speed ripple
        m = float(an.general_sync_moment_branches(parameters, NOMINAL, True).desired_max)
        assert m == pytest.approx(float(an.sync_moment_max_simplified(parameters, NOMINAL)), rel=0.01)


def test_the_analysis_runs_on_random_documented_parameters():
    """Fuzz: 15 parameter sets with values drawn over the documented ranges (parameters.py metadata: bounds,
    log-uniform in between), sections conveyor, motor and loads: no exception, no inf."""
    import dataclasses

    from vibsync_ros.model.parameters import SECTIONS, ParameterError, from_dict, to_dict
    rng = np.random.default_rng(11)
    base = to_dict(load_preset("table1_5b_7c"))

    def draw(meta):
        low, high = meta["low"], meta["high"]
        if meta["integer"]:
            return int(rng.integers(low, high + 1))
        pick = rng.random()
        if pick < 0.2:
            return low + (1e-9 * high if meta["low_open"] else 0.0)
        if pick < 0.35:
            return high
        if low >= 0.0:
            return float(np.exp(rng.uniform(math.log(max(low, 1e-12 * high)), math.log(high))))
        return float(rng.uniform(low, high))

    tried = 0
    while tried < 15:
        data = {section: dict(values) for section, values in base.items()}
        for section in ("conveyor", "motor", "loads"):
            for f in dataclasses.fields(SECTIONS[section]):
                if rng.random() < 0.3:
                    data[section][f.name] = draw(dict(f.metadata))
        try:
            parameters = from_dict(data)
        except ParameterError:
            continue
        tried += 1
        numbers = _analyse_everything(parameters)
        assert not any(np.isinf(x).any() for x in numbers), data


# --- issue 14: vibrational maintenance of a vibrator whose motor lost its supply -------------------

def _in_the_desired_state_at_50_hz(parameters, dt):
    """A simulation on 50 Hz started on the desired state's steady vibration (eq 2.15, general form) at 156.5 rad/s."""
    sim = ConveyorSimulation(parameters, dt=dt)
    sim.set_speed_setpoint(NOMINAL)
    omega = 156.5
    a = an.general_steady_state(parameters, omega, math.pi, damping=True)
    sim.y[:6], sim.y[8:14] = a.real, (1j * omega * a).real
    sim.y[eq.PHI2], sim.y[8 + eq.PHI1], sim.y[8 + eq.PHI2], sim.omega_s = math.pi, omega, omega, NOMINAL
    return sim


def _motor_2_tripped(parameters, extra_load, seconds, ramp=0.0, dt=5e-4):
    """Fig. 9 A's conveyor at 50 Hz in the desired state; then motor 2 loses its supply (faults.motor_supply)
    and rotor 2 carries ``extra_load`` [N m] more, reached over ``ramp`` seconds. Returns (rotor speeds and lag
    delta over the last 2 s, whether rotor 2 stayed in step: no slip of alpha and equal speeds)."""
    sim = _in_the_desired_state_at_50_hz(parameters, dt)
    sim.step(round(3.0 / dt))
    sim.set_parameters(parameters.replace("faults", motor_supply=(True, False)))
    steps, rows = round(seconds / dt), []
    for k in range(steps):
        sim.set_rotor_loads(0.0, extra_load * min(1.0, k * dt / ramp) if ramp else extra_load)
        sim.step(1)
        if k >= steps - round(2.0 / dt):
            rows.append((sim.y[8 + eq.PHI1], sim.y[8 + eq.PHI2], sim.y[eq.PHI2] - sim.y[eq.PHI1] - math.pi))
    speed1, speed2, lag = np.array(rows).T
    in_step = abs(lag[-1]) < math.pi and abs(speed1.mean() - speed2.mean()) < 0.05
    return speed1.mean(), math.remainder(lag.mean(), 2 * math.pi), in_step


@pytest.mark.parametrize("extra_load, ramp", [(0.10, 0.0), (0.25, 0.0), (0.19, 10.0), (0.21, 10.0)])
def test_maintenance_margin_against_a_tripped_motor(extra_load, ramp):
    """Issue 14: with motor 2's supply lost at 50 Hz its vibrator stays in step, driven through the trough, while
    the maintenance margin is > 0, and runs down where it is < 0: a sudden trip well inside and outside the
    boundary (extra load 0.10 and 0.25 N m on rotor 2), a slow one just inside and outside (0.19, 0.21 N m; the
    boundary is at 0.207 N m). A held state carries what eq 4.2 says: 2 R + P_s/omega."""
    parameters = load_preset("fig9_a")
    speed, lag, in_step = _motor_2_tripped(parameters, extra_load, 30.0, ramp)
    # a rotor that ran down has no held speed to judge at: take the one held just inside (0.19 N m, slower
    # than any held speed above it; lower speeds carry less, so this errs towards "in step")
    judged = speed if in_step else 154.39
    resistance = parameters.motor.friction * judged + extra_load
    margin = float(an.maintenance_margin(parameters, judged, resistance))
    print(f"extra load {extra_load} N m: rotor 1 at {speed:.2f} rad/s, lag {lag:.3f} rad, in step {in_step}; "
          f"maintenance margin {margin:+.4f} N m")
    assert in_step == (margin > 0.0)
    if in_step:   # the held lag carries the tripped rotor's need: eq 4.2 with unequal motor torques
        orbit = an.synchronous_orbit(parameters, np.array(speed), True, False)
        z = np.exp(1j * (math.pi + lag))
        amplitudes = orbit.amplitudes[0] + z * orbit.amplitudes[1]
        losses = 0.5 * speed ** 2 * np.sum(np.diag(orbit.model.damping) * np.abs(amplitudes) ** 2)
        carried = -float(an._sync_moment(orbit, np.array([z]))[0])
        assert carried == pytest.approx(2 * resistance + losses / speed, rel=0.01)


def test_maintenance_margin_is_half_the_sync_moment_less_the_tripped_rotors_needs():
    """Without suspension losses the margin is M_sync,max / 2 - R (eq 4.2: the trough hands one rotor half of it)."""
    parameters = load_preset("table1_7a_7e")
    m = float(an.general_sync_moment_branches(parameters, NOMINAL, damping=False).desired_max)
    assert float(an.maintenance_margin(parameters, NOMINAL, 0.1, damping=False)) == pytest.approx(m / 2 - 0.1,
                                                                                                   rel=1e-3)
    assert float(an.maintenance_margin(parameters, NOMINAL, 0.1)) < float(an.maintenance_margin(parameters, NOMINAL,
                                                                                                 0.1, damping=False))
    with pytest.raises(ValueError, match="rotor"):
        an.maintenance_margin(parameters, NOMINAL, 0.1, rotor=3)


def _held_lag(parameters, rotor_loads, seconds=20.0, dt=5e-4):
    """The pair of ``parameters`` held at 50 Hz near the desired state with ``rotor_loads``: (mean speed, lag delta)."""
    sim = _in_the_desired_state_at_50_hz(parameters, dt)
    sim.set_rotor_loads(*rotor_loads)
    sim.step(round(seconds / dt))
    rows = []
    for _ in range(round(2.0 / dt)):
        sim.step(1)
        rows.append((sim.y[8 + eq.PHI1], sim.y[8 + eq.PHI2], sim.y[eq.PHI2] - sim.y[eq.PHI1] - math.pi))
    speed1, speed2, lag = np.array(rows).T
    return 0.5 * (speed1.mean() + speed2.mean()), math.remainder(lag.mean(), 2 * math.pi)


@pytest.mark.parametrize("preset, faults, rotor_loads", [
    ("fig9_a", {"bearing_loss": (0.0, 0.001)}, (0.0, 0.0)),
    ("fig9_a", {"rated_torque_factor": (1.0, 0.8), "rated_slip_factor": (1.0, 1.2)}, (0.1, 0.1)),
    ("table1_5b_7c", {"rated_torque_factor": (1.0, 0.8), "rated_slip_factor": (1.0, 1.2)}, (0.3, 0.3)),
], ids=["bearing loss", "weaker motor, soft drive", "weaker motor, stiff drive"])
def test_synchronization_need_is_what_the_held_lag_carries(preset, faults, rotor_loads):
    """Issue 14: eq 4.2 with unequal rotors, M_sync = (R1 - R2) - (M_el1 - M_el2): the full model's locked lag
    carries it (a bearing loss acts as a differential load b omega; a motor with less torque and more slip takes
    less of the common load: 0.07 and 0.15 N m here)."""
    parameters = load_preset(preset).replace("faults", **faults)
    speed, lag = _held_lag(parameters, rotor_loads)
    carried = float(an._sync_moment(an.synchronous_orbit(parameters, np.array(speed), True, False),
                                    np.array([np.exp(1j * (math.pi + lag))]))[0])
    need = an.synchronization_need(parameters, speed, rotor_loads)
    assert abs(need) > 0.05
    assert carried == pytest.approx(need, rel=0.03)   # the Kloss curve is linear to ~2 % at these slips
    kind, margin = an.fault_margin(parameters, speed, rotor_loads)
    m_sync_max = float(an.general_sync_moment_branches(parameters, speed, damping=True).desired_max)
    assert (kind, margin) == ("synchronization", pytest.approx(m_sync_max - abs(need)))


def test_fault_margin_of_a_tripped_motor_is_the_maintenance_margin_with_its_resistance():
    """With motor 2 off the need is -2 R_2 (motor 1 supplies both) and fault_margin is maintenance_margin."""
    parameters = load_preset("table1_5b_7c").replace("faults", motor_supply=(True, False), bearing_loss=(0.0, 0.002))
    resistance = (parameters.motor.friction + 0.002) * NOMINAL + 0.3
    np.testing.assert_allclose(an.rotor_resistance(parameters, NOMINAL, (0.1, 0.3)),
                               (parameters.motor.friction * NOMINAL + 0.1, resistance))
    assert an.synchronization_need(parameters, NOMINAL, (0.1, 0.3)) == pytest.approx(-2 * resistance)
    assert an.fault_margin(parameters, NOMINAL, (0.1, 0.3)) == (
        "maintenance", pytest.approx(float(an.maintenance_margin(parameters, NOMINAL, resistance))))
    off = parameters.replace("faults", motor_supply=(False, False))
    kind, margin = an.fault_margin(off, NOMINAL, (0.0, 0.0))
    assert kind == "none" and math.isnan(margin)


@pytest.mark.parametrize("tripped", [1, 2])
def test_the_twins_maintenance_table_is_fault_margin_at_the_running_rotors_speed(tripped):
    """MaintenanceTable (the twin's diagnostics) interpolates maintenance_margin: within 1e-4 N m of fault_margin
    at the speed of the rotor whose motor runs; nan with both motors supplied or both off."""
    supply = (tripped != 1, tripped != 2)
    parameters = load_preset("table1_5b_7c").replace("faults", motor_supply=supply, bearing_loss=(0.001, 0.002))
    table, loads = an.MaintenanceTable(), (0.1, 0.3)
    for running in (150.0, NOMINAL, 160.3):
        speeds = (running, 120.0) if tripped == 2 else (120.0, running)
        kind, exact = an.fault_margin(parameters, running, loads)
        assert kind == "maintenance"
        assert table.margin(parameters, speeds, loads) == pytest.approx(exact, abs=1e-4)
    for healthy_or_off in ((True, True), (False, False)):
        assert math.isnan(table.margin(parameters.replace("faults", motor_supply=healthy_or_off), (NOMINAL,) * 2,
                                       loads))
