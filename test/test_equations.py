"""Physics of the full model: energy, the plane reduction (eq 2.14) and the stepper's order."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vibsync_ros.model import analysis
from vibsync_ros.model import equations as eq
from vibsync_ros.model.integrator import derivative, inverter_speed
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.simulation import ConveyorSimulation


def _conservative(preset="fig9_d"):
    """No damping, no bearing loss, no motor torque, no load: a closed mechanical system."""
    parameters = load_preset(preset)
    ratios = {f"damping_ratio_{c}": 0.0 for c in ("x", "y", "z", "psi", "theta", "phi")}
    return parameters.replace("conveyor", **ratios).replace("motor", friction=0.0, breakdown_torque_ratio=1.0 + 1e-12,
                                                             rated_torque=1e-12)


def _spinning(parameters, dt=1e-3):
    sim = ConveyorSimulation(parameters, dt=dt)
    sim.setpoint = 0.0
    sim.y[:8] = (2e-3, -1e-3, 1.5e-3, 4e-3, -3e-3, 2e-3, 0.4, 2.1)
    sim.y[8 + eq.PHI1], sim.y[8 + eq.PHI2] = 150.0, 149.0
    return sim


def _energy(sim):
    return eq.energy(sim.y[:8], sim.y[8:], sim.packed)


def _worst_energy_drift(dt, duration=10.0, parameters=None):
    sim = _spinning(parameters or _conservative(), dt)
    e0, worst = _energy(sim), 0.0
    for _ in range(100):
        sim.step(round(duration / dt / 100))
        worst = max(worst, abs(_energy(sim) - e0) / e0)
    return worst, sim


def test_energy_is_conserved_without_damping_drive_or_load():
    """10 s of the full 8-DOF model with the plane moved off C (eta10 != 0: all couplings active).

    The only drift left is RK4's truncation: it is tiny and falls as dt^4.
    """
    drift, sim = _worst_energy_drift(1e-3)
    assert drift < 1e-5
    assert abs(sim.y[8 + eq.THETA]) > 1e-4  # the off-centre rotors did excite theta
    finer, _ = _worst_energy_drift(5e-4)
    assert finer < drift / 10


def test_energy_is_conserved_with_unequal_unbalance():
    """Vibrator 1 with 30 % more mass at radius e, vibrator 2 with 20 % less (faults.unbalance_factor)."""
    parameters = _conservative().replace("faults", unbalance_factor=(1.3, 0.8))
    drift, _ = _worst_energy_drift(1e-3, parameters=parameters)
    assert drift < 1e-5


def test_energy_only_decreases_with_damping():
    parameters = _conservative().replace("conveyor", damping_ratio_x=0.05, damping_ratio_psi=0.05,
                                         damping_ratio_theta=0.05).replace("motor", friction=1e-3)
    sim = _spinning(parameters)
    energies = [_energy(sim)]
    for _ in range(200):
        sim.step(10)
        energies.append(_energy(sim))
    assert np.all(np.diff(energies) < 0.0)
    assert energies[-1] < 0.99 * energies[0]


def test_plane_through_c_leaves_z_theta_phi_at_rest():
    """eta10 = 0: z, theta, phi are neither excited nor coupled (the reduction to eq 2.14)."""
    sim = ConveyorSimulation(load_preset("table1_5b_7c"), dt=1e-3)
    sim.y[eq.PHI2] = 1.0
    sim.step(2000)
    assert np.all(sim.y[[eq.Z, eq.THETA, eq.PHI, 8 + eq.Z, 8 + eq.THETA, 8 + eq.PHI]] == 0.0)
    assert abs(sim.y[eq.X]) > 1e-5 and abs(sim.y[eq.PSI]) > 1e-5


def _body_rhs_rotors_held(omega, phase, p):
    """Body equations with the rotors driven at constant speed, phi_i = omega t + phi_i0 (eq 2.13)."""
    def rhs(t, y):
        q = np.concatenate((y[:6], omega * t + phase))
        u = np.concatenate((y[6:], (omega, omega)))
        f = eq.passive_forces(q, u, p)
        return np.concatenate((y[6:], np.linalg.solve(eq.mass_matrix(q, p)[:6, :6], f[:6])))
    return rhs


def _eq_2_14_residual(times, full, omega, phase, parameters):
    """Eq 2.14 (m_k*, J_eta* of docs/model.md plus the rotors' spin inertia 2 J_w, undamped): LHS - RHS along a
    trajectory."""
    c = parameters.conveyor
    x, y, psi = full[eq.X], full[eq.Y], full[eq.PSI]
    ax, ay, apsi = full[6 + eq.X], full[6 + eq.Y], full[6 + eq.PSI]  # accelerations of x, y, Psi
    p1, p2 = omega * times + phase[0], omega * times + phase[1]
    F = c.m_w * c.e * omega ** 2
    return np.array([
        ax * c.m_k_star - 2 * c.m_w * c.xi10 * apsi - F * (np.cos(p1) + np.cos(p2)) + c.k_x * x,
        ay * c.m_k_star - F * (np.sin(p1) - np.sin(p2)) + c.k_y * y,
        -2 * c.m_w * c.xi10 * ax + (c.J_eta_star + 2 * c.J_w) * apsi
        - F * ((np.sin(p2) + np.sin(p1)) * c.zeta10 - (np.cos(p2) + np.cos(p1)) * c.xi10) + c.k_psi * psi,
    ])


@pytest.mark.parametrize("alpha", [0.0, 2.0, np.pi])
def test_rotors_at_constant_speed_satisfy_eq_2_14(alpha):
    """Full model, rotors held at 157 rad/s: its x_C, y_C, Psi satisfy eq 2.14 to 2 % of the exciting force.

    What is left over are the parametric terms that eq 2.14 drops (e.g. m_w e (cos phi1 + cos phi2) Psi''
    in the y row: 0.7 % at alpha = 0; its twin in the Psi row: 1.4 % at alpha = 2). A wrong coupling term
    (2 m_w xi10 Psi'' is 6 % of the force) would fail this.
    """
    parameters = _conservative("table1_4")
    omega, phase = 157.08, np.array([0.3, 0.3 + alpha])
    rhs = _body_rhs_rotors_held(omega, phase, eq.pack(parameters))
    times = np.linspace(0.0, 1.0, 801)
    states = solve_ivp(rhs, (0, 1), np.zeros(12), method="DOP853", rtol=1e-10, atol=1e-13, t_eval=times).y
    full = np.vstack((states[:6], np.array([rhs(t, y)[6:] for t, y in zip(times, states.T)]).T))
    residual = _eq_2_14_residual(times, full, omega, phase, parameters)
    force = 2 * parameters.conveyor.m_w * parameters.conveyor.e * omega ** 2
    scale = np.array([force, force, force * parameters.conveyor.L])
    assert np.all(np.abs(residual).max(axis=1) < 2e-2 * scale)
    assert np.abs(states[[eq.X, eq.Y]]).max() > 1e-4  # it did move


def _start_up_error(dt, reference):
    """Relative error of the body coordinates after 0.5 s of start-up at step dt."""
    sim = ConveyorSimulation(load_preset("table1_5b_7c"), dt=dt)
    sim.y[eq.PHI2] = 0.5
    sim.step(round(0.5 / dt))
    return np.abs(sim.y[:6] - reference[:6]).max() / np.abs(reference[:6]).max()


def test_rk4_converges_at_fourth_order_to_a_dop853_solution():
    """Start-up on the inverter ramp (0.5 s) against DOP853 at rtol 1e-12: order 4, and 4e-7 at 1 ms."""
    parameters = load_preset("table1_5b_7c")
    p = eq.pack(parameters)
    setpoint, loads = parameters.inverter.omega_setpoint, np.zeros(2)
    y0 = np.zeros(16)
    y0[eq.PHI2] = 0.5
    reference = solve_ivp(lambda t, y: derivative(y, inverter_speed(0.0, setpoint, p, t), loads, p), (0.0, 0.5), y0,
                          method="DOP853", rtol=1e-12, atol=1e-15).y[:, -1]
    errors = np.array([_start_up_error(dt, reference) for dt in (2e-3, 1e-3, 5e-4)])
    orders = np.log2(errors[:-1] / errors[1:])
    assert np.all(np.abs(orders - 4.0) < 0.25), (errors, orders)
    assert errors[1] < 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("J_w", [0.0, None])
def test_steady_state_at_constant_rotor_speed_matches_eq_2_15(J_w):
    """Rotors held at 157.08 rad/s with alpha = -2.44 (Fig. 4): |A_x|, |A_y|, |A_Psi| within 0.5 % of eq 2.15.

    Eq 2.15's J_eta* (docs/model.md) has no rotor spin inertia; the full model's Psi inertia has 2 J_w more
    (eq 2.5: omega_eta_i = +-phi_i' + omega_eta). With J_w = 0 the full model must meet eq 2.15 as
    printed; with the presets' J_w (0.55 % of J_eta*, which alone moves |A_Psi| by 0.6 %) it must
    meet eq 2.15 with J_eta* + 2 J_w. Damped (relative damping 0.1, so the start transient dies
    out), started from rest, amplitudes from the last 50 periods by Fourier projection.
    """
    ratios = {f"damping_ratio_{c}": 0.1 for c in ("x", "y", "z", "psi", "theta", "phi")}
    parameters = load_preset("table1_4").replace("conveyor", **ratios)
    if J_w is not None:
        parameters = parameters.replace("conveyor", J_w=J_w)
    c = parameters.conveyor
    omega, alpha = 157.08, -2.44
    period = 2 * np.pi / omega
    end = 150 * period
    times = np.linspace(end - 50 * period, end, 50 * 64, endpoint=False)
    states = solve_ivp(_body_rhs_rotors_held(omega, np.array([0.0, alpha]), eq.pack(parameters)), (0.0, end),
                       np.zeros(12), method="DOP853", rtol=1e-9, atol=1e-12, t_eval=times).y
    harmonic = 2.0 * np.mean(states[[eq.X, eq.Y, eq.PSI]] * np.exp(-1j * omega * times), axis=1)
    plane = parameters.replace("conveyor", J_eta=c.J_eta + 2 * c.J_w)
    expected = analysis.steady_state_amplitudes(plane, omega, alpha, damping=True)
    np.testing.assert_allclose(np.abs(harmonic), np.abs(expected), rtol=5e-3)
