"""Symbolic derivation of the conveyor's equations of motion from the paper (sympy), exact in the rotations.

Written straight from the printed formulas, independently of vibsync_ros/model/equations.py:

* eq 2.2  the body's rotation matrix R(Psi, theta, phi), exact (not its small-angle form 2.3); with
          its columns in the body axes (x, y, z) = (zeta, xi, eta) of docs/model.md it is
          R = Rz(Psi) Ry(theta) Rx(phi)
* eq 2.6  the body's angular velocity in body axes, exact (not its small-angle form 2.7):
          omega_x = phi' - sin(theta) Psi', omega_y = cos(phi) theta' + sin(phi) cos(theta) Psi',
          omega_z = cos(phi) cos(theta) Psi' - sin(phi) theta'.  ``rotation_is_consistent`` proves
          R^T R' = [omega]x: one parametrization from position to angular velocity.
* eq 2.1  vibrator mass centres rho_i in body axes: (+-zeta10 + e cos(phi_i), xi10 +- e sin(phi_i), eta10);
          absolute positions r_C + R rho_i, their velocities by exact time differentiation (eq 2.4
          without its small-angle shortcuts).
* eq 2.5  the Lagrangian (with 1/2 m_k: the scan dropped the 1/2; eq 2.14's m_k + 2 m_w confirms it),
          rotor spins omega_eta1 = phi1' + omega_z, omega_eta2 = -phi2' + omega_z; vibrator i has its
          own mass m_w_i (the unbalance factor of a fault scales it).
* eq 2.8  Lagrange's equations with the dissipation function N of eq 2.10 and a viscous bearing
          loss b_w_i per rotor
* eq 2.9  generalized forces Q_phi_i = M_el_i - M_load_i only: the rotor angles are measured
          relative to the trough, so the motor reaction on the trough is already in the kinematics;
          eq 2.9's Q_Psi on top would count it twice.

``equations()`` returns (M, f, T, V) with M(q) u' = f(q, u), Lagrange's equations in the coordinates
of eq 2.8 (test/test_derivation.py holds the reference path to them). ``body_frame_equations()``
writes the same kinetic energy in body-axis velocities and forms Kirchhoff's equations, the compact
form that tools/derive_eom.py generates the compiled fast path from.
Run this file to check the rotation and print the mass matrix at rest.
"""
from __future__ import annotations

from functools import lru_cache

import sympy as sp

COORDINATES = "x y z psi theta phi phi1 phi2"
PARAMETERS = ("m_k m_w1 m_w2 J_xi J_eta J_zeta J_w J_xy e xi10 zeta10 eta10 "
              "k_x k_y k_z k_psi k_theta k_phi b_x b_y b_z b_psi b_theta b_phi b_w1 b_w2 M_1 M_2")
ROTOR_SIGNS = (1, -1)  # rotor 2 counter-rotates (eq 2.1's lower signs)


def symbols():
    """(t, q(t) functions, parameter symbols by name)."""
    t = sp.Symbol("t")
    q = [sp.Function(name)(t) for name in COORDINATES.split()]
    par = {name: sp.Symbol(name) for name in PARAMETERS.split()}
    return t, q, par


def rotation(psi, theta, phi) -> sp.Matrix:
    """Eq 2.2 exactly, its columns (xi, eta, zeta) reordered to the body axes (x, y, z) = (zeta, xi, eta)."""
    s, c = sp.sin, sp.cos
    printed = sp.Matrix([
        [c(psi) * s(phi) * s(theta) - s(psi) * c(phi), c(psi) * c(phi) * s(theta) + s(psi) * s(phi), c(psi) * c(theta)],
        [s(psi) * s(phi) * s(theta) + c(psi) * c(phi), s(psi) * c(phi) * s(theta) - c(psi) * s(phi), s(psi) * c(theta)],
        [s(phi) * c(theta), c(phi) * c(theta), -s(theta)]])
    return printed[:, [2, 0, 1]]


def body_rates(theta, phi, dpsi, dtheta, dphi) -> sp.Matrix:
    """Eq 2.6 exactly, in body axes (x, y, z) = (zeta, xi, eta)."""
    s, c = sp.sin, sp.cos
    omega_xi = s(phi) * c(theta) * dpsi + c(phi) * dtheta
    omega_eta = c(phi) * c(theta) * dpsi - s(phi) * dtheta
    omega_zeta = -s(theta) * dpsi + dphi
    return sp.Matrix([omega_zeta, omega_xi, omega_eta])


def vibrator_centre(phi_i, sign, s) -> sp.Matrix:
    """Eq 2.1 in body axes: (+-zeta10 + e cos(phi_i), xi10 +- e sin(phi_i), eta10)."""
    return sp.Matrix([sign * s["zeta10"] + s["e"] * sp.cos(phi_i), s["xi10"] + sign * s["e"] * sp.sin(phi_i),
                      s["eta10"]])


def _vee(skew: sp.Matrix) -> sp.Matrix:
    return sp.Matrix([skew[2, 1], skew[0, 2], skew[1, 0]])


def rotation_is_consistent() -> bool:
    """R^T R' is skew and equals [omega]x with omega of eq 2.6: eq 2.2 and eq 2.6 are one parametrization."""
    t, q, _ = symbols()
    psi, theta, phi = q[3:6]
    R = rotation(psi, theta, phi)
    spin = sp.simplify(R.T * sp.diff(R, t))
    omega = body_rates(theta, phi, *(sp.diff(a, t) for a in (psi, theta, phi)))
    return sp.simplify(spin + spin.T) == sp.zeros(3) and sp.simplify(_vee(spin) - omega) == sp.zeros(3, 1)


def _kinetic_energy(v, omega, rotor_angles, rotor_rates, s):
    """T of eq 2.5 from the body-axis velocity v of C, the body rates omega and the rotor angles and rates.

    Vibrator i's mass centre moves at R (v + omega x rho_i + d rho_i/dt) (the body-axis form of the
    time derivative of r_C + R rho_i, since R^T R' = [omega]x); it spins at omega_z +- phi_i' about
    its own axis and turns with the body about the transverse axes (J_xy).
    """
    T = sp.Rational(1, 2) * s["m_k"] * v.dot(v)
    T += sp.Rational(1, 2) * (s["J_zeta"] * omega[0] ** 2 + s["J_xi"] * omega[1] ** 2 + s["J_eta"] * omega[2] ** 2)
    for phi_i, rate, sign, m_w, in zip(rotor_angles, rotor_rates, ROTOR_SIGNS, (s["m_w1"], s["m_w2"])):
        rho = vibrator_centre(phi_i, sign, s)
        w = v + omega.cross(rho) + sp.diff(rho, phi_i) * rate
        T += sp.Rational(1, 2) * m_w * w.dot(w)
        T += sp.Rational(1, 2) * (s["J_w"] * (omega[2] + sign * rate) ** 2
                                  + s["J_xy"] * (omega[0] ** 2 + omega[1] ** 2))
    return T


def lagrangian_terms():
    """T, V, N and the generalized forces Q in the coordinates of eq 2.8, written from eqs 2.1-2.10."""
    t, q, s = symbols()
    x, y, z, psi, theta, phi, phi1, phi2 = q
    d = lambda f: sp.diff(f, t)  # noqa: E731  time derivative
    R = rotation(psi, theta, phi)
    omega = body_rates(theta, phi, d(psi), d(theta), d(phi))
    v = R.T * sp.Matrix([d(x), d(y), d(z)])  # |v| = |r_C'|: R is orthogonal
    T = _kinetic_energy(v, omega, (phi1, phi2), (d(phi1), d(phi2)), s)
    body = (x, y, z, psi, theta, phi)
    stiffness = [s[n] for n in ("k_x", "k_y", "k_z", "k_psi", "k_theta", "k_phi")]
    damping = [s[n] for n in ("b_x", "b_y", "b_z", "b_psi", "b_theta", "b_phi")]
    V = sp.Rational(1, 2) * sum(k * c ** 2 for k, c in zip(stiffness, body))
    N = sum(b * d(c) ** 2 for b, c in zip(damping, body)) + s["b_w1"] * d(phi1) ** 2 + s["b_w2"] * d(phi2) ** 2
    Q = [0, 0, 0, 0, 0, 0, s["M_1"], s["M_2"]]  # eq 2.9 without Q_Psi (see module docstring)
    return t, q, T, V, N, Q


@lru_cache(maxsize=1)
def equations():
    """(M, f, T, V, q, u): eq 2.8 as M(q) u' = f(q, u) in plain symbols q_i, u_i (u = q').

    d/dt dL/du = M u' + (d^2 T/du dq) u, so Lagrange's equation reads
    M u' = Q - dV/dq - 1/2 dN/du + dT/dq - (d^2 T/du dq) u with M = d^2 T/du^2.
    """
    t, q, T, V, N, Q = lagrangian_terms()
    qs = sp.symbols("q0:8")
    us = sp.symbols("u0:8")
    plain = {sp.diff(qi, t): u for qi, u in zip(q, us)}
    T, V, N = (expr.subs(plain).subs(dict(zip(q, qs))) for expr in (T, V, N))
    momentum = sp.Matrix([sp.diff(T, u) for u in us])
    M = momentum.jacobian(us)
    f = (sp.Matrix(Q) - sp.Matrix([sp.diff(V, c) - sp.diff(T, c) + sp.diff(N, u) / 2 for c, u in zip(qs, us)])
         - momentum.jacobian(qs) * sp.Matrix(us))
    return M, f, T, V, qs, us


BODY_FRAME_SYMBOLS = dict(
    angles="phi1 phi2", rates="omega_x omega_y omega_z dphi1 dphi2",
    accelerations="acc_x acc_y acc_z domega_x domega_y domega_z ddphi1 ddphi2",
    forces="F_x F_y F_z M_x M_y M_z")


@lru_cache(maxsize=1)
def body_frame_equations():
    """Kirchhoff's equations of the same kinetic energy in body-axis velocities: (N, b, symbols).

    T~(phi_i; v, omega, phi_i') is ``_kinetic_energy`` with v = R^T r_C' and omega of eq 2.6. Lagrange's
    equations in these quasi-velocities are Kirchhoff's (P = dT~/dv, H = dT~/domega):

        P' + omega x P = F,   H' + omega x H + v x P = M,   d/dt dT~/dphi_i' - dT~/dphi_i = M_i - b_w_i phi_i'

    with F = R^T Q_r and M = E^-T Q_a the suspension's generalized forces (eqs 2.5, 2.10) as a force
    and a moment in body axes (E: eq 2.6 written omega = E (Psi', theta', phi')). Written with the
    acceleration of C in body axes, a = R^T r_C'' = v' + omega x v, v drops out (asserted). The
    unknowns X = (a, omega', phi1'', phi2'') solve N X = b; N depends on phi1 and phi2 alone.
    """
    t = sp.Symbol("t")
    s = symbols()[2]
    sym = {key: sp.symbols(names) for key, names in BODY_FRAME_SYMBOLS.items()}
    angles = [sp.Function(n)(t) for n in ("phi1", "phi2")]
    v = sp.Matrix([sp.Function(f"v_{a}")(t) for a in "xyz"])
    omega = sp.Matrix([sp.Function(f"omega_{a}")(t) for a in "xyz"])
    rates = [sp.diff(a, t) for a in angles]
    T = _kinetic_energy(v, omega, angles, rates, s)
    P = sp.Matrix([sp.diff(T, c) for c in v])
    H = sp.Matrix([sp.diff(T, c) for c in omega])
    force, moment = sp.Matrix(sym["forces"][:3]), sp.Matrix(sym["forces"][3:])
    residuals = list(sp.diff(P, t) + omega.cross(P) - force)
    residuals += list(sp.diff(H, t) + omega.cross(H) + v.cross(P) - moment)
    for angle, rate, torque, loss in zip(angles, rates, (s["M_1"], s["M_2"]), (s["b_w1"], s["b_w2"])):
        residuals.append(sp.diff(sp.diff(T, rate), t) - sp.diff(T, angle) - torque + loss * rate)
    acc = sym["accelerations"]
    v_dot, v_plain = sp.symbols("dv_x dv_y dv_z"), sp.Matrix(sp.symbols("v_x v_y v_z"))
    derivatives = {sp.diff(c, t): d for c, d in zip(v, v_dot)}
    derivatives.update({sp.diff(c, t): a for c, a in zip(omega, acc[3:6])})
    derivatives.update({sp.diff(a, t, 2): d for a, d in zip(angles, acc[6:])})
    derivatives.update({r: plain for r, plain in zip(rates, sym["rates"][3:])})
    functions = dict(zip(omega, sym["rates"][:3]))
    functions.update(zip(v, v_plain))
    functions.update(zip(angles, sym["angles"]))
    v_dot_of_a = sp.Matrix(acc[:3]) - sp.Matrix(sym["rates"][:3]).cross(v_plain)
    residuals = [sp.expand(r.subs(derivatives).subs(functions).subs(dict(zip(v_dot, v_dot_of_a))))
                 for r in residuals]
    if any(r.free_symbols & set(v_plain) for r in residuals):
        raise AssertionError("the velocity of C did not drop out of Kirchhoff's equations")
    N = sp.Matrix([[sp.diff(r, a) for a in acc] for r in residuals])
    b = sp.Matrix([-r.subs({a: 0 for a in acc}) for r in residuals])
    return N, b, sym


if __name__ == "__main__":
    print("eq 2.2 and eq 2.6 are one parametrization:", rotation_is_consistent())
    M, f, T, V, qs, us = equations()
    sp.pprint(sp.simplify(M.subs({q: 0 for q in qs[:6]})))
