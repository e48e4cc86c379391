"""Exact 3D kinematics: the model against rigid bodies built independently of it.

Independent here means: positions from scipy's rotation (intrinsic z-y'-x'', i.e. eq 2.2 in body
axes) and eq 2.1 written again, velocities and accelerations by finite differences of those
positions, and a Newton-Euler model of the trough and both vibrators that integrates the rotation
matrix itself. The paper's small-angle shortcuts (eq 2.4 without m_w Theta x (d rho_i/d phi_i) phi_i',
eq 2.7 with omega_eta = Psi' + phi theta') fail every test here.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from vibsync_ros.model import drive
from vibsync_ros.model import equations as eq
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.simulation import ConveyorSimulation

SIGNS = (1.0, -1.0)  # rotor 2 counter-rotates
ANGLES = slice(3, 6)  # (Psi, theta, phi) in q


def _rotation(angles):
    """R of (Psi, theta, phi): rotations about z, then the new y, then the new x (eq 2.2 in body axes)."""
    return Rotation.from_euler("ZYX", angles).as_matrix()


def _spin(angle):
    return Rotation.from_euler("z", angle).as_matrix()


def _axis_points(inertia, mass, arm):
    """Point masses (offsets, masses) with the diagonal inertia ``inertia`` and total ``mass`` about their centre."""
    jx, jy, jz = inertia
    along = np.array([jy + jz - jx, jx + jz - jy, jx + jy - jz]) / (4.0 * arm ** 2)  # masses at +-arm on x, y, z
    assert np.all(along >= 0.0) and 2.0 * along.sum() <= mass
    offsets = [np.zeros(3)] + [s * arm * np.eye(3)[k] for k in range(3) for s in (1.0, -1.0)]
    return np.array(offsets), np.array([mass - 2.0 * along.sum()] + [m for m in along for _ in (1, 2)])


def _point_masses(parameters):
    """The trough and both vibrators as point masses: f(q) -> world positions (n x 3), and the masses (n).

    Vibrator i: mass m_w x its unbalance factor, centred at its mass centre (eq 2.1), with the inertia
    diag(J_xy, J_xy, J_w) about it in its own axes, which turn with phi_i.
    """
    c = parameters.conveyor
    body, body_masses = _axis_points((c.J_zeta, c.J_xi, c.J_eta), c.m_k, 1.0)
    rotors = [_axis_points((c.J_xy, c.J_xy, c.J_w), c.m_w * factor, 0.1)
              for factor in parameters.faults.unbalance_factor]
    rotor_offsets = rotors[0][0]  # the same for both: only the masses differ

    def positions(q):
        R = _rotation(q[ANGLES])
        points = [q[:3] + body @ R.T]
        for j, sign in zip(eq.ROTOR_INDEX, SIGNS):
            centre = np.array([sign * c.zeta10 + c.e * math.cos(q[j]), c.xi10 + sign * c.e * math.sin(q[j]), c.eta10])
            points.append(q[:3] + (centre + rotor_offsets @ _spin(sign * q[j]).T) @ R.T)  # eq 2.1, turning with phi_i
        return np.vstack(points)

    return positions, np.concatenate([body_masses, rotors[0][1], rotors[1][1]])


def _derivatives(f, h):
    """First and second derivative at 0 of f(t) by 4th-order central differences."""
    values = {k: f(k * h) for k in (-2, -1, 0, 1, 2)}
    first = (values[-2] - 8 * values[-1] + 8 * values[1] - values[2]) / (12 * h)
    second = (-values[-2] + 16 * values[-1] - 30 * values[0] + 16 * values[1] - values[2]) / (12 * h ** 2)
    return first, second


def _offset_plane_parameters():
    """Fig. 9 D with distinct rotor inertias and unequal vibrators (faults.unbalance_factor)."""
    return (load_preset("fig9_d").replace("conveyor", J_w=0.013, J_xy=0.007)
            .replace("faults", unbalance_factor=(1.2, 0.8)))


def _large_angle_state(rng):
    """A state with body rotations of tenths of a radian: every nonlinear term of the rotation counts."""
    q = np.concatenate((rng.normal(scale=0.01, size=3), rng.uniform(-0.4, 0.4, 3), rng.uniform(-np.pi, np.pi, 2)))
    u = np.concatenate((rng.normal(scale=0.3, size=3), rng.normal(scale=2.0, size=3), rng.uniform(50, 160, 2)))
    return q, u


def test_kinetic_energy_is_that_of_the_exact_rigid_body_positions():
    """1/2 u^T M(q) u against sum 1/2 m |r'|^2 of point masses placed by the exact rotation, differenced in time."""
    parameters = _offset_plane_parameters()
    positions, masses = _point_masses(parameters)
    p = eq.pack(parameters)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, u = _large_angle_state(rng)
        velocities, _ = _derivatives(lambda t: positions(q + u * t), 1e-5)
        exact = 0.5 * np.sum(masses * np.sum(velocities ** 2, axis=1))
        assert 0.5 * u @ eq.mass_matrix(q, p) @ u == pytest.approx(exact, rel=1e-9)


@pytest.mark.parametrize("path", ["fast", "reference"])
def test_point_p_and_its_imu_follow_the_exact_rotation(path):
    """Position, velocity, acceleration of P, the IMU's specific force, angular velocity and orientation."""
    parameters = _offset_plane_parameters()
    r, gravity = np.array([0.3, -0.5, 0.12]), np.array([0.1, -0.2, -9.80665])
    sim = ConveyorSimulation(parameters, point_p=r, gravity=gravity, path=path)
    rng = np.random.default_rng(8)
    for _ in range(3):
        q, u = _large_angle_state(rng)
        sim.y = np.concatenate((q, u))
        sample = sim.sample()
        body_acceleration = sample.body_acceleration
        curve = lambda t: q[:6] + u[:6] * t + 0.5 * body_acceleration * t ** 2  # noqa: E731  q(t) with q'' of the model
        point = lambda t: curve(t)[:3] + _rotation(curve(t)[3:6]) @ r  # noqa: E731
        velocity, acceleration = _derivatives(point, 1e-4)
        R = _rotation(q[ANGLES])
        np.testing.assert_allclose(sample.point_position, point(0.0), rtol=0, atol=1e-14)
        np.testing.assert_allclose(sample.point_velocity, velocity, rtol=0, atol=1e-9 * np.abs(velocity).max())
        np.testing.assert_allclose(sample.point_acceleration, acceleration, rtol=0,
                                   atol=1e-6 * np.abs(acceleration).max())
        np.testing.assert_allclose(sample.imu_specific_force, R.T @ (acceleration - gravity), rtol=0, atol=1e-5)
        rate, _ = _derivatives(lambda t: _rotation(curve(t)[3:6]), 1e-4)
        spin = R.T @ rate  # [omega]x in body axes
        np.testing.assert_allclose(sample.imu_angular_velocity, (spin[2, 1], spin[0, 2], spin[1, 0]), atol=1e-9)
        quaternion = Rotation.from_euler("ZYX", q[ANGLES]).as_quat()  # (x, y, z, w)
        np.testing.assert_allclose(sample.imu_orientation * np.sign(sample.imu_orientation[3]), quaternion, atol=1e-15)


def test_imu_at_rest_reads_minus_gravity_in_body_axes():
    sim = ConveyorSimulation(load_preset("table1_5b_7c"), point_p=(0.2, 0.0, 0.1))
    sample = sim.sample()
    np.testing.assert_allclose(sample.imu_specific_force, (0.0, 0.0, 9.80665), atol=1e-12)
    np.testing.assert_allclose(sample.imu_orientation, (0.0, 0.0, 0.0, 1.0))


class NewtonEuler:
    """The trough and both vibrators as three rigid bodies, Newton-Euler in world axes, R itself integrated.

    State: r_C, r_C' (world), R (9), omega (body axes), phi_i, phi_i'. Vibrator i: mass m_w at R rho_i
    (eq 2.1), inertia diag(J_xy, J_xy, J_w) in its own axes R Rz(+-phi_i), joined to the trough on its
    axis; the motor torque and the bearing loss act about that axis. The suspension's generalized
    forces -k q - b q' (eqs 2.5, 2.10, q the Euler angles of R) become a moment with the same virtual
    work through the Euler angles' rotation axes.
    """

    def __init__(self, parameters, omega_s, rotor_loads):
        self.c, self.motor = parameters.conveyor, parameters.motor
        self.slip_speed = parameters.motor.breakdown_slip * parameters.omega_base
        self.omega_base = parameters.omega_base
        self.omega_s, self.rotor_loads = omega_s, rotor_loads
        self.k, self.b = np.array(self.c.stiffness()), np.array(self.c.damping())

    @staticmethod
    def state_of(y):
        """The Newton-Euler state of a model state y = (q, u)."""
        q, u = y[:8], y[8:]
        R = _rotation(q[ANGLES])
        omega = _euler_axes(q[ANGLES]) @ u[ANGLES]
        return np.concatenate((q[:3], u[:3], R.ravel(), omega, q[6:], u[6:]))

    @staticmethod
    def angles_of(state):
        return Rotation.from_matrix(state[6:15].reshape(3, 3)).as_euler("ZYX")

    def rhs(self, t, state):
        c = self.c
        r_c, v_c, R, omega_b = state[:3], state[3:6], state[6:15].reshape(3, 3), state[15:18]
        phi, rate = state[18:20], state[20:22]
        angles = self.angles_of(state)
        axes = _euler_axes(angles)
        angle_rates = np.linalg.solve(axes, omega_b)
        force = -self.k[:3] * r_c - self.b[:3] * v_c
        moment = R @ np.linalg.solve(axes.T, -self.k[3:] * angles - self.b[3:] * angle_rates)  # world axes
        omega = R @ omega_b
        axis = R[:, 2]
        body_inertia = R @ np.diag([c.J_zeta, c.J_xi, c.J_eta]) @ R.T
        A, rhs = np.zeros((8, 8)), np.zeros(8)  # unknowns: r_C'' (world), omega' (world), phi_i''
        A[:3, :3] = c.m_k * np.eye(3)
        A[3:6, 3:6] = body_inertia
        rhs[:3], rhs[3:6] = force, moment - np.cross(omega, body_inertia @ omega)
        for i, sign in enumerate(SIGNS):
            mount = np.array([sign * c.zeta10, c.xi10, c.eta10])
            arm = np.array([c.e * math.cos(phi[i]), sign * c.e * math.sin(phi[i]), 0.0])
            d_arm = np.array([-c.e * math.sin(phi[i]), sign * c.e * math.cos(phi[i]), 0.0])
            lever, centre, tangent = R @ arm, R @ (mount + arm), R @ d_arm
            # mass centre: a_i = r_C'' - [centre]x omega' + tangent phi_i'' + bias
            bias = (np.cross(omega, np.cross(omega, centre)) + 2 * np.cross(omega, tangent) * rate[i]
                    - lever * rate[i] ** 2)
            spin = omega + sign * rate[i] * axis
            inertia = R @ _spin(sign * phi[i]) @ np.diag([c.J_xy, c.J_xy, c.J_w]) @ _spin(sign * phi[i]).T @ R.T
            spin_bias = sign * rate[i] * inertia @ np.cross(omega, axis) + np.cross(spin, inertia @ spin)
            acceleration_rows = np.zeros((3, 8))
            acceleration_rows[:, :3] = np.eye(3)
            acceleration_rows[:, 3:6] = -_skew(centre)
            acceleration_rows[:, 6 + i] = tangent
            spin_rows = np.zeros((3, 8))
            spin_rows[:, 3:6] = np.eye(3)
            spin_rows[:, 6 + i] = sign * axis
            A[:3] += c.m_w * acceleration_rows
            rhs[:3] -= c.m_w * bias
            A[3:6] += c.m_w * _skew(centre) @ acceleration_rows + inertia @ spin_rows
            rhs[3:6] -= c.m_w * np.cross(centre, bias) + spin_bias
            torque = (drive.kloss_torque(rate[i], self.omega_s, self.motor.breakdown_torque, self.slip_speed,
                                         self.omega_base) - self.rotor_loads[i] - self.motor.friction * rate[i])
            A[6 + i] = axis @ (c.m_w * _skew(lever) @ acceleration_rows + inertia @ spin_rows)
            rhs[6 + i] = sign * torque - axis @ (c.m_w * np.cross(lever, bias) + spin_bias)
        x = np.linalg.solve(A, rhs)
        R_dot = R @ _skew(omega_b)
        omega_b_dot = R.T @ x[3:6]
        return np.concatenate((v_c, x[:3], R_dot.ravel(), omega_b_dot, rate, x[6:]))


def _euler_axes(angles):
    """Columns: the body-axis components of the rotation axes of Psi, theta, phi (omega = columns . rates)."""
    _, theta, phi = angles
    x = Rotation.from_euler("x", phi).as_matrix()
    y = Rotation.from_euler("y", theta).as_matrix()
    return np.column_stack((x.T @ y.T @ [0.0, 0.0, 1.0], x.T @ [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]))


def _skew(r):
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _dc_and_second_harmonic(times, values, omega):
    return values.mean(axis=-1), 2 * np.abs(np.mean(values * np.exp(-2j * omega * times), axis=-1))


@pytest.mark.slow
def test_a_3d_steady_state_matches_newton_euler():
    """Fig. 9 D at dM = 1.2 N m: static tilt and 2-omega content of z, Psi, theta, phi as a Newton-Euler model's.

    From a state near the steady state (6 s up to 50 Hz, 6 s with the load), 1 s of the model (RK4,
    dt = 0.1 ms) and of NewtonEuler (DOP853) from the same state: the trajectories agree (3e-9 of
    each coordinate's range), and so do the mean and the second harmonic of each out-of-plane
    coordinate over that second (the small-angle model of eqs 2.4, 2.7 settles to theta_DC ~ 0.16 mrad
    here, Newton-Euler to ~ 0.01).
    """
    parameters = load_preset("fig9_d")
    sim = ConveyorSimulation(parameters)
    sim.y[eq.PHI2] = math.pi
    sim.step(6000)
    sim.set_loads(1.2)
    sim.step(6000)
    start, omega_s = sim.y.copy(), sim.omega_s
    assert omega_s == sim.setpoint  # the inverter holds 50 Hz
    newton_euler = NewtonEuler(parameters, omega_s, sim.rotor_loads)
    times = np.linspace(0.0, 1.0, 2001)
    solution = solve_ivp(newton_euler.rhs, (0.0, 1.0), NewtonEuler.state_of(start), method="DOP853", rtol=1e-10,
                         atol=1e-12, t_eval=times)
    reference = np.array([np.concatenate((s[:3], NewtonEuler.angles_of(s))) for s in solution.y.T]).T
    fine = ConveyorSimulation(parameters, dt=1e-4)
    fine.y, fine.omega_s, fine.setpoint, fine.rotor_loads = start.copy(), omega_s, omega_s, sim.rotor_loads
    model = [fine.y[:6].copy()]
    for _ in times[1:]:
        fine.step(5)
        model.append(fine.y[:6].copy())
    model = np.array(model).T
    omega = start[8 + eq.PHI1]
    out_of_plane = [eq.Z, eq.PSI, eq.THETA, eq.PHI]
    scale = np.abs(reference).max(axis=1)
    assert np.all(np.abs(model - reference).max(axis=1) < 1e-7 * scale), np.abs(model - reference).max(axis=1) / scale
    dc, second = _dc_and_second_harmonic(times, model[out_of_plane], omega)
    dc_ne, second_ne = _dc_and_second_harmonic(times, reference[out_of_plane], omega)
    np.testing.assert_allclose(second, second_ne, rtol=1e-5)
    np.testing.assert_allclose(dc, dc_ne, rtol=1e-5)
    assert np.all(second_ne > 0) and abs(dc_ne[2]) < 0.05e-3  # theta's static tilt stays far below 0.16 mrad
