"""The trough's kinematics: eqs 2.2 and 2.6 exactly, one parametrization from position to angular velocity.

Body axes (x, y, z) = (zeta, xi, eta) of the paper (docs/model.md). Eq 2.2 with its columns in these
axes is R = Rz(Psi) Ry(theta) Rx(phi): the world coordinates of a body point r are r_C + R r.
Eq 2.6 is the body-axis angular velocity of that R (R^T R' = [omega]x, proved symbolically by
tools/lagrangian.py):

    omega = E(theta, phi) (Psi', theta', phi'),   E = [[-s_theta, 0, 1],
                                                       [s_phi c_theta, c_phi, 0],
                                                       [c_phi c_theta, -s_phi, 0]]

(the small-angle forms 2.3 and 2.7 are not used anywhere). The parametrization is singular only
at theta = +-pi/2, far outside a suspension's milliradians. ``body_point`` gives a body point P
(the virtual IMU) from it: its world position, velocity and acceleration, and what an IMU there reads.

Plain functions of floats, tuples and small arrays (no matrix products: numba would need BLAS for them):
the reference path calls them as they are and fast.py compiles them (``register_jitable``: plain
Python when called from Python, compiled inline when called from compiled code).
"""
from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from .jit import numba


@register_jitable
def rotation_matrix(psi: float, theta: float, phi: float) -> np.ndarray:
    """R = Rz(Psi) Ry(theta) Rx(phi) (eq 2.2 in body axes): world components of body-axis vectors."""
    s_psi, c_psi = math.sin(psi), math.cos(psi)
    s_theta, c_theta = math.sin(theta), math.cos(theta)
    s_phi, c_phi = math.sin(phi), math.cos(phi)
    R = np.empty((3, 3))
    R[0, 0] = c_psi * c_theta
    R[0, 1] = c_psi * s_theta * s_phi - s_psi * c_phi
    R[0, 2] = c_psi * s_theta * c_phi + s_psi * s_phi
    R[1, 0] = s_psi * c_theta
    R[1, 1] = s_psi * s_theta * s_phi + c_psi * c_phi
    R[1, 2] = s_psi * s_theta * c_phi - c_psi * s_phi
    R[2, 0], R[2, 1], R[2, 2] = -s_theta, c_theta * s_phi, c_theta * c_phi
    return R


def rotation_matrix_partials(psi: float, theta: float, phi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dR/dPsi, dR/dtheta, dR/dphi of R = Rz(Psi) Ry(theta) Rx(phi) (reference path only)."""
    z, y, x = _axis_rotation(psi, 2), _axis_rotation(theta, 1), _axis_rotation(phi, 0)
    dz, dy = _axis_rotation_derivative(psi, 2), _axis_rotation_derivative(theta, 1)
    dx = _axis_rotation_derivative(phi, 0)
    return dz @ y @ x, z @ dy @ x, z @ y @ dx


def _axis_rotation(angle: float, axis: int) -> np.ndarray:
    """Rotation by ``angle`` about body axis 0, 1 or 2."""
    i, j = (axis + 1) % 3, (axis + 2) % 3
    m = np.zeros((3, 3))
    m[axis, axis] = 1.0
    m[i, i] = m[j, j] = math.cos(angle)
    m[j, i], m[i, j] = math.sin(angle), -math.sin(angle)
    return m


def _axis_rotation_derivative(angle: float, axis: int) -> np.ndarray:
    i, j = (axis + 1) % 3, (axis + 2) % 3
    m = np.zeros((3, 3))
    m[i, i] = m[j, j] = -math.sin(angle)
    m[j, i], m[i, j] = math.cos(angle), -math.cos(angle)
    return m


@register_jitable
def rate_matrix(theta: float, phi: float) -> np.ndarray:
    """E of eq 2.6: body-axis angular velocity omega = E (Psi', theta', phi')."""
    s_theta, c_theta = math.sin(theta), math.cos(theta)
    s_phi, c_phi = math.sin(phi), math.cos(phi)
    E = np.zeros((3, 3))
    E[0, 0], E[0, 2] = -s_theta, 1.0
    E[1, 0], E[1, 1] = s_phi * c_theta, c_phi
    E[2, 0], E[2, 1] = c_phi * c_theta, -s_phi
    return E


@register_jitable
def rate_matrix_partials(theta: float, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """dE/dtheta and dE/dphi."""
    s_theta, c_theta = math.sin(theta), math.cos(theta)
    s_phi, c_phi = math.sin(phi), math.cos(phi)
    d_theta, d_phi = np.zeros((3, 3)), np.zeros((3, 3))
    d_theta[0, 0], d_theta[1, 0], d_theta[2, 0] = -c_theta, -s_phi * s_theta, -c_phi * s_theta
    d_phi[1, 0], d_phi[1, 1] = c_phi * c_theta, -s_phi
    d_phi[2, 0], d_phi[2, 1] = -s_phi * c_theta, -c_phi
    return d_theta, d_phi


@register_jitable
def _apply(m: np.ndarray, v: tuple) -> tuple:
    """m v for a 3x3 m."""
    return (m[0, 0] * v[0] + m[0, 1] * v[1] + m[0, 2] * v[2], m[1, 0] * v[0] + m[1, 1] * v[1] + m[1, 2] * v[2],
            m[2, 0] * v[0] + m[2, 1] * v[1] + m[2, 2] * v[2])


@register_jitable
def _cross(a: tuple, b: tuple) -> tuple:
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


@register_jitable
def _add(a: tuple, b: tuple) -> tuple:
    return a[0] + b[0], a[1] + b[1], a[2] + b[2]


@register_jitable
def _scale(a: tuple, factor: float) -> tuple:
    return a[0] * factor, a[1] * factor, a[2] * factor


def body_point(r: np.ndarray, gravity: np.ndarray, body: np.ndarray, body_rate: np.ndarray,
               body_acceleration: np.ndarray, out: np.ndarray) -> None:
    """A body point P at r (body axes, relative to C) and an IMU fixed there (REP-145), into out (19 values).

    body, body_rate, body_acceleration: (x_C, y_C, z_C, Psi, theta, phi) and their first two time
    derivatives. out = position r_C + R r (3), velocity r_C' + R (omega x r) (3), acceleration
    r_C'' + R (omega' x r + omega x (omega x r)) (3), all world axes [m, m/s, m/s^2]; then the IMU's
    specific force R^T (r_P'' - g) in body axes (3) [m/s^2], its angular velocity omega in body axes (3)
    [rad/s] and the orientation quaternion (x, y, z, w) of the body axes (4).
    (3-vectors as tuples: compiled, they need no allocation.)
    """
    psi, theta, phi = body[3], body[4], body[5]
    R, E = rotation_matrix(psi, theta, phi), rate_matrix(theta, phi)
    d_theta, d_phi = rate_matrix_partials(theta, phi)
    rates = (body_rate[3], body_rate[4], body_rate[5])
    r_body = (r[0], r[1], r[2])
    omega = _apply(E, rates)
    E_dot_rates = _add(_scale(_apply(d_theta, rates), rates[1]), _scale(_apply(d_phi, rates), rates[2]))
    omega_dot = _add(_apply(E, (body_acceleration[3], body_acceleration[4], body_acceleration[5])), E_dot_rates)
    offset, turned = _apply(R, r_body), _apply(R, _cross(omega, r_body))
    centre = _apply(R, _add(_cross(omega_dot, r_body), _cross(omega, _cross(omega, r_body))))
    for i in range(3):
        out[i] = body[i] + offset[i]
        out[3 + i] = body_rate[i] + turned[i]
        out[6 + i] = body_acceleration[i] + centre[i]
    specific = (out[6] - gravity[0], out[7] - gravity[1], out[8] - gravity[2])
    for i in range(3):
        out[9 + i] = R[0, i] * specific[0] + R[1, i] * specific[1] + R[2, i] * specific[2]
        out[12 + i] = omega[i]
    out[15:19] = quaternion(psi, theta, phi)


@register_jitable
def quaternion(psi: float, theta: float, phi: float) -> np.ndarray:
    """(x, y, z, w) of R = Rz(Psi) Ry(theta) Rx(phi): the orientation of the body axes in the world frame."""
    s_psi, c_psi = math.sin(0.5 * psi), math.cos(0.5 * psi)
    s_theta, c_theta = math.sin(0.5 * theta), math.cos(0.5 * theta)
    s_phi, c_phi = math.sin(0.5 * phi), math.cos(0.5 * phi)
    q = np.empty(4)
    q[0] = s_phi * c_theta * c_psi - c_phi * s_theta * s_psi
    q[1] = c_phi * s_theta * c_psi + s_phi * c_theta * s_psi
    q[2] = c_phi * c_theta * s_psi - s_phi * s_theta * c_psi
    q[3] = c_phi * c_theta * c_psi + s_phi * s_theta * s_psi
    return q


def body_point_positions(r: np.ndarray, body: np.ndarray) -> np.ndarray:
    """World positions r_C + R r (eq 2.2) of the body point r (body axes, relative to C) for many poses [m].

    body: one row (x_C, y_C, z_C, Psi, theta, phi) per pose; the result has one row (x, y, z) each,
    what ``body_point`` gives as its first three values.
    """
    out = np.empty((len(body), 3))
    _positions(np.asarray(r, dtype=float), np.ascontiguousarray(body, dtype=float), out)
    return out


@numba.njit(cache=True, nogil=True)
def _positions(r, body, out):
    for k in range(body.shape[0]):
        R = rotation_matrix(body[k, 3], body[k, 4], body[k, 5])
        for i in range(3):
            out[k, i] = body[k, i] + R[i, 0] * r[0] + R[i, 1] * r[1] + R[i, 2] * r[2]
