"""Equations of motion of the conveyor in general motion: the readable reference path.

Generalized coordinates (eq 2.8): q = (x_C, y_C, z_C, Psi, theta, phi, phi1, phi2).

The kinetic energy of eq 2.5 (with the 1/2 on m_k that the scan lost) is a sum of
weighted squares of "channel" velocities, each linear in the generalized velocities u:

    T = 1/2 sum_k w_k (A_k(q) . u)^2,     M(q) = A^T W A

    channel                         weight w_k               source
    body translation x, y, z        m_k                      eq 2.5
    body rotation about x, y, z     J_zeta+2J_xy, J_xi+2J_xy, J_eta
                                    (the rotors' transverse inertia J_xy turns with the body)
                                                             eqs 2.5, 2.7
    per rotor: mass velocity        m_w (x3)                 eq 2.4
    per rotor: spin about its axis  J_w                      eq 2.5, omega_eta1,2 = +-phi_i' + omega_eta

with the small-rotation kinematics of eqs 2.4 and 2.7. Rotor angles are relative to the
trough, so the motor torque is the generalized force of phi_i alone and its reaction on
the trough comes from the kinematics (no Q_Psi of eq 2.9 on top).

Lagrange's equation (2.8) with this T reads

    M u' = Q - K q - B u - Adot^T W c - A^T W Adot u + [c^T W (dA/dq_j) u]_j,   c = A u,

where A depends on theta, phi (through eq 2.7) and on phi1, phi2 only.
docs/derivation.md and tools/derive_eom.py derive the same equations symbolically;
test/test_derivation.py holds this code to them.

All functions take the packed parameter vector of ``pack`` so that the step is free of
Python objects.
"""
from __future__ import annotations

import numpy as np

from .parameters import Parameters

# Coordinate indices.
X, Y, Z, PSI, THETA, PHI, PHI1, PHI2 = range(8)
N_DOF = 8
ROTOR_INDEX = (PHI1, PHI2)
ROTOR_SIGN = (1.0, -1.0)  # rotor 2 counter-rotates (NOTES.md)

# Packed parameter vector layout.
(P_M_K, P_M_W, P_J_X, P_J_Y, P_J_Z, P_J_W, P_E, P_XI10, P_ZETA10, P_ETA10) = range(10)
P_K = slice(10, 16)        # stiffness of x, y, z, Psi, theta, phi
P_B = slice(16, 22)        # damping coefficients b of eq 2.10
P_FRICTION = 22            # rotor bearing loss [N m s/rad]
(P_BREAKDOWN_TORQUE, P_BREAKDOWN_SLIP_SPEED, P_OMEGA_BASE, P_RAMP_UP, P_RAMP_DOWN) = range(23, 28)
N_PACKED = 28
N_CHANNELS = 14


def pack(parameters: Parameters) -> np.ndarray:
    """The flat float64 parameter vector used by the equations and the stepper."""
    c, m, inv = parameters.conveyor, parameters.motor, parameters.inverter
    p = np.zeros(N_PACKED)
    p[:10] = (c.m_k, c.m_w, c.J_zeta + 2 * c.J_xy, c.J_xi + 2 * c.J_xy, c.J_eta, c.J_w, c.e,
              c.xi10, c.zeta10, c.eta10)
    p[P_K] = c.stiffness()
    p[P_B] = c.damping()
    p[P_FRICTION] = m.friction
    p[P_BREAKDOWN_TORQUE] = m.breakdown_torque
    p[P_BREAKDOWN_SLIP_SPEED] = m.breakdown_slip * parameters.omega_base
    p[P_OMEGA_BASE] = parameters.omega_base
    p[P_RAMP_UP] = inv.ramp_up
    p[P_RAMP_DOWN] = inv.ramp_down
    return p


def channel_weights(p: np.ndarray) -> np.ndarray:
    """w_k of the 14 channels."""
    m_w, j_w = p[P_M_W], p[P_J_W]
    return np.array([p[P_M_K]] * 3 + [p[P_J_X], p[P_J_Y], p[P_J_Z]] + [m_w, m_w, m_w, j_w] * 2)


def vibrator_position(phi_i: float, sign: float, p: np.ndarray) -> np.ndarray:
    """Vibrator mass centre in body axes (eq 2.1): (+-zeta10 + e cos, xi10 +- e sin, eta10)."""
    e = p[P_E]
    return np.array([sign * p[P_ZETA10] + e * np.cos(phi_i), p[P_XI10] + sign * e * np.sin(phi_i), p[P_ETA10]])


def channel_jacobian(q: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A(q) (14 x 8) and its partial derivatives dA/dq_j (8 x 14 x 8)."""
    A = np.zeros((N_CHANNELS, N_DOF))
    dA = np.zeros((N_DOF, N_CHANNELS, N_DOF))
    theta, phi, e = q[THETA], q[PHI], p[P_E]
    A[0, X] = A[1, Y] = A[2, Z] = 1.0
    # eq 2.7: omega_x = phi' - theta Psi', omega_y = theta' + phi Psi', omega_z = Psi' + phi theta'
    A[3, PHI], A[3, PSI], dA[THETA, 3, PSI] = 1.0, -theta, -1.0
    A[4, THETA], A[4, PSI], dA[PHI, 4, PSI] = 1.0, phi, 1.0
    A[5, PSI], A[5, THETA], dA[PHI, 5, THETA] = 1.0, phi, 1.0
    for rotor, (j, sign) in enumerate(zip(ROTOR_INDEX, ROTOR_SIGN)):
        row = 6 + 4 * rotor
        r = vibrator_position(q[j], sign, p)
        d = np.array([-e * np.sin(q[j]), sign * e * np.cos(q[j]), 0.0])   # dr/dphi_i
        dd = np.array([-e * np.cos(q[j]), -sign * e * np.sin(q[j]), 0.0])  # d2r/dphi_i2
        for r_, d_, target in ((r, d, A), (d, dd, dA[j])):
            # eq 2.4: v = r_C' + (phi', theta', Psi') x r + r_phi phi_i'
            target[row + 0, THETA], target[row + 0, PSI] = r_[2], -r_[1]
            target[row + 1, PSI], target[row + 1, PHI] = r_[0], -r_[2]
            target[row + 2, PHI], target[row + 2, THETA] = r_[1], -r_[0]
            target[row + 0, j], target[row + 1, j] = d_[0], d_[1]
        A[row + 0, X] = A[row + 1, Y] = A[row + 2, Z] = 1.0
        # spin about the rotor axis: omega_eta_i = sign phi_i' + omega_z
        A[row + 3, j], A[row + 3, PSI], A[row + 3, THETA], dA[PHI, row + 3, THETA] = sign, 1.0, phi, 1.0
    return A, dA


def mass_matrix(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """M(q) = A^T W A, the generalized mass matrix of eq 2.5."""
    A, _ = channel_jacobian(q, p)
    return A.T @ (channel_weights(p)[:, None] * A)


def passive_forces(q: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Right-hand side without the drive: velocity terms of eq 2.8, springs, dampers (eq 2.10), bearing loss."""
    A, dA = channel_jacobian(q, p)
    w = channel_weights(p)
    wc = w * (A @ u)
    A_dot = np.tensordot(u, dA, axes=1)
    f = -(A_dot.T @ wc) - A.T @ (w * (A_dot @ u)) + np.einsum("k,jkl,l->j", wc, dA, u)
    f[:6] -= p[P_K] * q[:6] + p[P_B] * u[:6]
    f[PHI1] -= p[P_FRICTION] * u[PHI1]
    f[PHI2] -= p[P_FRICTION] * u[PHI2]
    return f


def accelerations(q: np.ndarray, u: np.ndarray, rotor_torques: np.ndarray, p: np.ndarray) -> np.ndarray:
    """u' from M u' = f + Q, with Q_phi_i = M_el_i - M_load_i (eq 2.9) given as ``rotor_torques``."""
    f = passive_forces(q, u, p)
    f[PHI1] += rotor_torques[0]
    f[PHI2] += rotor_torques[1]
    return np.linalg.solve(mass_matrix(q, p), f)


def energy(q: np.ndarray, u: np.ndarray, p: np.ndarray) -> float:
    """Total mechanical energy T + V (eq 2.5) [J]."""
    return 0.5 * u @ mass_matrix(q, p) @ u + 0.5 * np.sum(p[P_K] * q[:6] ** 2)


def _cross(a, b) -> np.ndarray:
    """a x b for 3-vectors (np.cross costs ~30x more on such small arrays)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def point_kinematics(r_body: np.ndarray, q: np.ndarray, u: np.ndarray, u_dot: np.ndarray):
    """Position, velocity, acceleration of a body point P (body coordinates r_body relative to C).

    Small rotations as in eq 2.3: r_P = r_C + r_body + (phi, theta, Psi) x r_body.
    """
    rotation = (q[PHI], q[THETA], q[PSI])
    rate = (u[PHI], u[THETA], u[PSI])
    rate_dot = (u_dot[PHI], u_dot[THETA], u_dot[PSI])
    position = q[:3] + r_body + _cross(rotation, r_body)
    velocity = u[:3] + _cross(rate, r_body)
    acceleration = u_dot[:3] + _cross(rate_dot, r_body)
    return position, velocity, acceleration
