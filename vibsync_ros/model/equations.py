"""Equations of motion of the conveyor in general motion: the readable reference path.

Generalized coordinates (eq 2.8): q = (x_C, y_C, z_C, Psi, theta, phi, phi1, phi2).

The kinetic energy of eq 2.5 (with the 1/2 on m_k that the scan lost), with the exact rotation of
eqs 2.2 and 2.6 (kinematics.py: R = Rz(Psi) Ry(theta) Rx(phi), omega = E(theta, phi) (Psi', theta', phi')),
is a sum of weighted squares of "channel" velocities, each linear in the generalized velocities u:

    T = 1/2 sum_k w_k (A_k(q) . u)^2,     M(q) = A^T W A

    channel                         weight w_k               velocity
    body translation x, y, z        m_k                      r_C' (world axes)
    body rotation about x, y, z     J_zeta+2J_xy, J_xi+2J_xy, J_eta
                                    (the rotors' transverse inertia J_xy turns with the body)
                                                             omega = E (Psi', theta', phi')   (eq 2.6)
    per rotor: mass velocity        m_w_i (x3)               R^T r_C' + omega x rho_i + (d rho_i/d phi_i) phi_i'
                                                             (body axes; the time derivative of r_C + R rho_i)
    per rotor: spin about its axis  J_w                      omega_z +- phi_i'                (eq 2.5)

with rho_i the mass centre of eq 2.1 in body axes. No small-angle shortcut (eqs 2.3, 2.4, 2.7):
test/test_equations.py checks T against finite differences of exact point positions. Rotor angles
are relative to the trough, so the motor torque is the generalized force of phi_i alone and its
reaction on the trough comes from the kinematics (no Q_Psi of eq 2.9 on top). Vibrator i has its
own mass m_w_i, bearing loss and motor data in the packed vector (faults, ``pack``).

Lagrange's equation (2.8) with this T reads

    M u' = Q - K q - B u - Adot^T W c - A^T W Adot u + [c^T W (dA/dq_j) u]_j,   c = A u,

where A depends on Psi, theta, phi (through R and E) and on phi1, phi2.
tools/lagrangian.py derives the same equations symbolically from eqs 2.1, 2.2, 2.5, 2.6;
test/test_derivation.py holds this code to them.

All functions take the packed parameter vector of ``pack`` so that the step is free of
Python objects.
"""
from __future__ import annotations

import numpy as np

from . import kinematics
from .parameters import Parameters

# Coordinate indices.
X, Y, Z, PSI, THETA, PHI, PHI1, PHI2 = range(8)
N_DOF = 8
ROTOR_INDEX = (PHI1, PHI2)
ROTOR_SIGN = (1.0, -1.0)  # rotor 2 counter-rotates (docs/model.md)
ANGLES = slice(PSI, PHI + 1)  # (Psi, theta, phi), the arguments of kinematics.py

# Packed parameter vector layout; per-rotor values as slices (rotor 1, rotor 2).
P_M_K = 0
P_M_W = slice(1, 3)              # vibrator masses m_w_i [kg]
(P_J_X, P_J_Y, P_J_Z, P_J_W, P_E, P_XI10, P_ZETA10, P_ETA10) = range(3, 11)
P_K = slice(11, 17)              # stiffness of x, y, z, Psi, theta, phi
P_B = slice(17, 23)              # damping coefficients b of eq 2.10
P_FRICTION = slice(23, 25)       # rotor bearing loss [N m s/rad]
P_BREAKDOWN_TORQUE = slice(25, 27)      # M_k of each motor [N m]; 0 while it has no supply
P_BREAKDOWN_SLIP_SPEED = slice(27, 29)  # s_k omega_base of each motor [rad/s]
(P_OMEGA_BASE, P_RAMP_UP, P_RAMP_DOWN) = range(29, 32)
N_PACKED = 32
N_CHANNELS = 14


def pack(parameters: Parameters) -> np.ndarray:
    """The flat float64 parameter vector used by the equations and the stepper, faults included.

    Per rotor i (parameters.FaultParameters): m_w_i = unbalance factor x m_w; bearing loss
    motor.friction + bearing_loss_i; breakdown torque M_k x rated-torque factor (0 without supply);
    breakdown slip speed s_k x rated-slip factor x omega_base (s_k is proportional to s_n).
    """
    c, m, inv, faults = parameters.conveyor, parameters.motor, parameters.inverter, parameters.faults
    p = np.zeros(N_PACKED)
    p[P_M_K] = c.m_k
    p[P_M_W] = np.multiply(c.m_w, faults.unbalance_factor)
    p[P_J_X:P_ETA10 + 1] = (c.J_zeta + 2 * c.J_xy, c.J_xi + 2 * c.J_xy, c.J_eta, c.J_w, c.e, c.xi10, c.zeta10, c.eta10)
    p[P_K] = c.stiffness()
    p[P_B] = c.damping()
    p[P_FRICTION] = np.add(m.friction, faults.bearing_loss)
    p[P_BREAKDOWN_TORQUE] = np.multiply(m.breakdown_torque, faults.rated_torque_factor) * faults.motor_supply
    p[P_BREAKDOWN_SLIP_SPEED] = np.multiply(m.breakdown_slip * parameters.omega_base, faults.rated_slip_factor)
    p[P_OMEGA_BASE] = parameters.omega_base
    p[P_RAMP_UP] = inv.ramp_up
    p[P_RAMP_DOWN] = inv.ramp_down
    return p


def channel_weights(p: np.ndarray) -> np.ndarray:
    """w_k of the 14 channels."""
    m_w1, m_w2 = p[P_M_W]
    j_w = p[P_J_W]
    return np.array([p[P_M_K]] * 3 + [p[P_J_X], p[P_J_Y], p[P_J_Z]] + [m_w1, m_w1, m_w1, j_w, m_w2, m_w2, m_w2, j_w])


def vibrator_position(phi_i: float, sign: float, p: np.ndarray) -> np.ndarray:
    """Vibrator mass centre rho_i in body axes (eq 2.1): (+-zeta10 + e cos, xi10 +- e sin, eta10)."""
    e = p[P_E]
    return np.array([sign * p[P_ZETA10] + e * np.cos(phi_i), p[P_XI10] + sign * e * np.sin(phi_i), p[P_ETA10]])


def _skew(r: np.ndarray) -> np.ndarray:
    """[r]x: [r]x v = r x v."""
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def channel_jacobian(q: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A(q) (14 x 8) and its partial derivatives dA/dq_j (8 x 14 x 8)."""
    A = np.zeros((N_CHANNELS, N_DOF))
    dA = np.zeros((N_DOF, N_CHANNELS, N_DOF))
    psi, theta, phi = q[ANGLES]
    R = kinematics.rotation_matrix(psi, theta, phi)
    dR = dict(zip((PSI, THETA, PHI), kinematics.rotation_matrix_partials(psi, theta, phi)))
    E = kinematics.rate_matrix(theta, phi)
    dE = dict(zip((THETA, PHI), kinematics.rate_matrix_partials(theta, phi)))
    e = p[P_E]
    A[0:3, X:Z + 1] = np.eye(3)
    A[3:6, ANGLES] = E
    for j, d in dE.items():
        dA[j, 3:6, ANGLES] = d
    for rotor, (j, sign) in enumerate(zip(ROTOR_INDEX, ROTOR_SIGN)):
        mass, spin = slice(6 + 4 * rotor, 9 + 4 * rotor), 9 + 4 * rotor
        rho = vibrator_position(q[j], sign, p)
        d_rho = np.array([-e * np.sin(q[j]), sign * e * np.cos(q[j]), 0.0])    # d rho / d phi_i
        dd_rho = np.array([-e * np.cos(q[j]), -sign * e * np.sin(q[j]), 0.0])  # d^2 rho / d phi_i^2
        # mass velocity R^T r_C' + omega x rho + d_rho phi_i' = R^T r_C' - [rho]x E angles' + d_rho phi_i'
        A[mass, X:Z + 1] = R.T
        A[mass, ANGLES] = -_skew(rho) @ E
        A[mass, j] = d_rho
        for k, d in dR.items():
            dA[k, mass, X:Z + 1] = d.T
        for k, d in dE.items():
            dA[k, mass, ANGLES] = -_skew(rho) @ d
        dA[j, mass, ANGLES] = -_skew(d_rho) @ E
        dA[j, mass, j] = dd_rho
        # spin about the rotor axis: omega_z + sign phi_i'
        A[spin, ANGLES] = E[2]
        A[spin, j] = sign
        for k, d in dE.items():
            dA[k, spin, ANGLES] = d[2]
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
    f[PHI1] -= p[P_FRICTION][0] * u[PHI1]
    f[PHI2] -= p[P_FRICTION][1] * u[PHI2]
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
